# TD3 hyperparameters for robotino_gym, in rl-baselines3-zoo's layout (one key per env id); see
# ppo.yml for the rl_zoo3 command and the residual / twist set-ups.
#
# Budget: as sac.yml; TD3 runs at about 580 steps/s on a 2-core CPU, 3e5 steps in about 9
# minutes. Not tuned: a starting point.
robotino_gym/SplineTracking-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs:
    action: residual
  noise_type: normal
  noise_std: 0.1
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 1e-3
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: "dict(net_arch=[64, 64])"

robotino_gym/PathFollowing-v0:
  n_envs: 2
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs:
    action: residual
  noise_type: normal
  noise_std: 0.1
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 1e-3
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: "dict(net_arch=[64, 64])"
