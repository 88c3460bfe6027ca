# SAC hyperparameters (RL Zoo style): `default`, then per-scenario overrides.
# Every key may be overridden on the command line: python train.py --hyperparams learning_rate=1e-4 ...
# Keys that are not SB3 arguments: n_timesteps, n_envs, vec, residual_scale, observe_base, residual_cost, normalize,
# warmup_steps, warmup_noise, action_noise_std, reward_scale, eval_freq, eval_episodes, checkpoint_freq.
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
  ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]
  residual_scale: 0.5
  observe_base: false
  normalize: false
  warmup_steps: 5000      # base-policy transitions put in the replay buffer before learning (residual runs)
  warmup_noise: 0.1       # std of the residual exploration noise while warming up
saturated:
  residual_scale: 1.0
track-saturated:
  residual_scale: 1.0
