# rl-zoo3 hyperparameters of td3 on the eha-gym envs.
# Generated from baselines.rl.default_hyperparameters by baselines.rl.zoo.write_zoo_files(); do not edit.
EHA-v0:
  n_timesteps: 300000
  normalize:
    norm_obs: true
    norm_reward: false
  n_envs: 1
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.97
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.ReLU)
EHA-Random-v0:
  n_timesteps: 300000
  normalize:
    norm_obs: true
    norm_reward: false
  n_envs: 1
  policy: MlpPolicy
  learning_rate: 0.001
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.97
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: dict(net_arch=[64, 64], activation_fn=nn.ReLU)
