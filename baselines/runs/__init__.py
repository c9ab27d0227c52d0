"""A training run on disk: its folder and ``config.json``, atomic checkpoints, the worker
processes that train its seeds, and how signals stop them without losing work."""
