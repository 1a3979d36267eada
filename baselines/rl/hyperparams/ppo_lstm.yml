# rl-zoo3 hyperparameters of ppo_lstm on the eha-gym envs.
# Generated from baselines.rl.default_hyperparameters by baselines.rl.zoo.write_zoo_files(); do not edit.
EHA-v0:
  n_timesteps: 300000
  normalize:
    norm_obs: true
    norm_reward: false
  n_envs: 8
  policy: MlpLstmPolicy
  learning_rate: 0.001
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: dict(activation_fn=nn.Tanh, log_std_init=-1.0, net_arch=[64], lstm_hidden_size=32,
    n_lstm_layers=1, enable_critic_lstm=True)
EHA-Random-v0:
  n_timesteps: 300000
  normalize:
    norm_obs: true
    norm_reward: false
  n_envs: 8
  policy: MlpLstmPolicy
  learning_rate: 0.001
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: dict(activation_fn=nn.Tanh, log_std_init=-1.0, net_arch=[64], lstm_hidden_size=32,
    n_lstm_layers=1, enable_critic_lstm=True)
