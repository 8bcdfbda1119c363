# PPO hyperparameters for robotino_gym, in rl-baselines3-zoo's layout (one key per env id), so
# `python -m rl_zoo3.train --algo ppo --env robotino_gym/SplineTracking-v0 --gym-packages
# robotino_gym -conf train/configs/ppo.yml --eval-env-kwargs action:"'residual'"` reads them too.
# Checked with rl_zoo3 2.9.2 (stable-baselines3 and sb3_contrib 2.9.2, gymnasium 1.4.0): every
# entry of ppo.yml, sac.yml and td3.yml loads and trains, and `normalize`, `policy_kwargs` and the
# `lin_*` schedules parse. `env_kwargs` in the file needs rl_zoo3 >= 2.8.0 (PR #504) and reaches
# the training envs only, hence `--eval-env-kwargs` (without it rl_zoo3's evaluation env is in
# twist mode: SplineTracking is evaluated with the wrong action, PathFollowing fails on the
# observation shape). A command-line `--env-kwargs` replaces the file's `env_kwargs` instead of
# merging, so repeat `action:"'residual'"` in it. Older rl_zoo3: drop the key and pass
# `--env-kwargs action:"'residual'"`.
#
# Starting point: the residual set-up (the agent adds a bounded correction to the cascade
# controller, so the zero action is the classical baseline). Plain twist control is the other:
#   python -m train.train --algo ppo --env SplineTracking-v0 --env-kwargs '{"action": "twist"}'
#
# Budget: chosen for a 2-core CPU. With train.train's default native batch env, 8 robots cost
# little more than one: about 3000 steps/s including the PPO updates (DummyVecEnv with 2 workers:
# about 500), so 2e6 steps take about 12 minutes. The action head starts near zero (orthogonal
# init, gain 0.01) and log_std_init=-2 keeps exploration small, so early residual episodes are
# close to the baseline.
robotino_gym/SplineTracking-v0:
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    action: residual
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# PathFollowing: the reference clock may run from standstill to twice the planned speed
# (time_warp 1.0; the env's default 0.5 allows 1.5x). Training seed 0, on the 6 example and
# thesis tracks: with 0.5 the agent arrived 12.3 % sooner after 3e6 steps, with 1.0 27.6 % sooner
# after 2e6 (README, training results).
robotino_gym/PathFollowing-v0:
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=True)"
  env_kwargs:
    action: residual
    time_warp: 1.0
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# v1 (the bounded reward): plain twist control, no baseline inside. 256 robots in the native
# batch env: the step costs little more per robot than at 8, and a rollout of 256 x 64 steps
# gives four minibatches of 4096 for five epochs, so most of the time goes to stepping rather
# than to the Python overhead of many small updates. norm_obs is off: the env already scales
# every observation channel by a physical scale, while VecNormalize's running variance of
# channels that are nearly constant under good driving amplifies small deviations.
robotino_gym/SplineTracking-v1:
  n_envs: 256
  n_timesteps: !!float 1.2e7
  policy: MlpPolicy
  normalize: "dict(norm_obs=False, norm_reward=True)"
  env_kwargs:
    action: twist
  n_steps: 64
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_5e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"

# PathFollowing v1, plain twist control: the same set-up as SplineTracking-v1, with the episode
# failing beyond 5 cm from the path (the target band is 20 mm). The observation's position
# errors are scaled by max_deviation, so they are five times finer than at the default 0.25 m,
# and the tracking term's slope five times steeper. Seed 0, 12 M steps: at 0.25 m the agent
# ended at 4.5 mm RMS and 19.6 mm maximum deviation in training (37 mm on a comparison track),
# at 0.05 m at 0.45 mm and 1.5 mm.
robotino_gym/PathFollowing-v1:
  n_envs: 256
  n_timesteps: !!float 1.2e7
  policy: MlpPolicy
  normalize: "dict(norm_obs=False, norm_reward=True)"
  env_kwargs:
    action: twist
    max_deviation: 0.05
  n_steps: 64
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_5e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
