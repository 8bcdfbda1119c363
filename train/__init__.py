"""Training and comparison scripts for robotino_gym agents (stable-baselines3).

* ``python -m train.train``: train PPO, SAC or TD3 with the hyperparameters of
  ``train/configs/{algo}.yml`` (rl-baselines3-zoo layout) into a self-contained run folder.
* ``python -m train.compare``: score the classical baseline and trained runs on the same tracks,
  seeds and disturbances; JSON, Markdown and plots.
* ``python -m train.card``, ``python -m train.heldout``: agent cards, held-out task files.

Beside the scripts: :mod:`train.zoo` (the zoo's hyperparameter files), :mod:`train.run_folder`
(the run folder, its configuration and checkpoints), :mod:`train.vec_env` (the training envs)
and :mod:`train.callbacks` (checkpoints, evaluations, episode metrics).
"""
