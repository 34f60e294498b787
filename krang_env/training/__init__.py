"""Training learned balancers: the Stable-Baselines3 recipe behind ``baselines/train_sb3.py``
(:mod:`~krang_env.training.sb3`), the zoo hyperparameter files it reads
(:mod:`~krang_env.training.hyperparams`), and the honest selection of checkpoints on
validation seeds of their own (:mod:`~krang_env.training.selection`).

A layer above evaluation (a checkpoint is validated with the evaluation harness); it needs
the ``sb3`` extra, and importing this package imports none of it.
"""
