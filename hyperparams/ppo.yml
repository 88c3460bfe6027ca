# PPO hyperparameters (RL Zoo style): `default`, then per-scenario overrides.
default:
  n_timesteps: 500000
  policy: MlpPolicy
  learning_rate: 3.0e-4
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [256, 256]
    log_std_init: -2.0
  residual_scale: 0.5
  observe_base: false
  normalize: true
  warmup_steps: 0
  warmup_noise: 0.0
saturated:
  residual_scale: 1.0
