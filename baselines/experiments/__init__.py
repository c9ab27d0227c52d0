"""The two suites of experiments, each in its own package over a shared part.

* :mod:`baselines.experiments.paper`: the paper's grid (``ffire reproduce``), its
  published numbers, report and figures;
* :mod:`baselines.experiments.multi`: the multi-bulldozer benchmark (``ffire benchmark``),
  its cells, report and figures;
* shared: the suite skeleton (:mod:`~baselines.experiments.suite`), the reader of a
  run's episodes (:mod:`~baselines.experiments.summaries`), statistics over seeds,
  greedy evaluation of trained runs, plotting. The jobs run on
  :mod:`baselines.runs.jobs`.
"""
