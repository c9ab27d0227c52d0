"""Baselines for ffire_marl: the clockwise scripted agent, demonstrations and the four
value-based learners of Hammond et al. (Q-network, SARSA, Dueling Q and Dueling-SARSA),
and the experiment grid that reproduces their paper.

Layers, each importing only the ones below it (``tests/test_layers.py`` checks it):

* :mod:`baselines.cli` -- the ``ffire`` command, one module per subcommand;
* :mod:`baselines.experiments` -- the two suites (the paper's grid, the multi-bulldozer
  benchmark), their skeleton, statistics, reports and figures;
* :mod:`baselines.runs` -- a training run on disk: folder, checkpoints, worker processes,
  and the job runner of the suites;
* :mod:`baselines.learning` -- networks, Adam, replay, the learner and the trainer;
* :mod:`baselines.agents` -- the scripted and greedy policies, episodes, demonstrations;
* :mod:`baselines.formats` -- the header (format, version) of every file they write;
* :mod:`ffire_marl` -- the simulator.
"""
