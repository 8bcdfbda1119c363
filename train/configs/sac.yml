# SAC hyperparameters for robotino_gym, in rl-baselines3-zoo's layout (one key per env id); see
# ppo.yml for the rl_zoo3 command and the residual / twist set-ups.
#
# Budget: small networks and 8 gradient steps per 16 transitions (2 workers x 8 steps) run at
# about 350 steps/s on a 2-core CPU (measured with realistic disturbances); 3e5 steps take about
# 15 minutes. Not tuned: a starting point.
robotino_gym/SplineTracking-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs:
    action: residual
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.01
  learning_rate: lin_7.3e-4
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"

robotino_gym/PathFollowing-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs:
    action: residual
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.01
  learning_rate: lin_7.3e-4
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"
