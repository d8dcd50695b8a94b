"""Hydra configs of the example scripts: ``train_dicurl.yaml`` (mazes), ``train_fetch.yaml``
(Fetch), and the config groups ``env/``, ``agent/``, ``curriculum/`` that hold each task's
differences as data. The schema and defaults are :class:`~torchrl_dicurl.trainers.TrainConfig`."""
