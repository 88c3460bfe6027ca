# TD3 hyperparameters (RL Zoo style): `default`, then per-scenario overrides.
default:
  n_timesteps: 100000
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  learning_starts: 1000
  action_noise_std: 0.1
  policy_kwargs:
    net_arch: [256, 256]
  residual_scale: 0.5
  observe_base: false
  normalize: false
  warmup_steps: 5000
  warmup_noise: 0.1
saturated:
  residual_scale: 1.0
