"""The multi-bulldozer suite: its scenarios, learners, cells and protocol (:mod:`.cells`),
the runner (:mod:`.benchmark`, ``ffire benchmark``), a cell's compact result
(:mod:`.results`), BenchMARL's learners (:mod:`.benchmarl_cell`), the report
(:mod:`.report`) and figures (:mod:`.figures`)."""
