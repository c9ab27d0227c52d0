"""The paper's suite: its published numbers (:mod:`.published`), settings and options
(:mod:`.protocol`), the grid runner (:mod:`.grid`, ``ffire reproduce``), the report
(:mod:`.report`) and figures (:mod:`.figures`), and early learning beside the authors'
logs (:mod:`.early`)."""
