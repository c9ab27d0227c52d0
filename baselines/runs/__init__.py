"""A training run on disk: its folder (:mod:`.folder`) and typed ``config.json``
(:mod:`.config`), atomic checkpoints, the worker processes that train its seeds and how
signals stop them without losing work; and the job runner that the suites of
:mod:`baselines.experiments` run their settings and cells on (:mod:`.jobs`)."""
