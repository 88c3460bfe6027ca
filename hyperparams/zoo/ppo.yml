# RL Zoo format: the recipe of edt_lab/training/hyperparams/ppo.yml (`default`) for rl_zoo3 (optional, not a dependency):
#   python -m rl_zoo3.train --algo ppo --env EDTDoublePendulum-v0 --gym-packages edt_gym -conf hyperparams/zoo/ppo.yml
# env_kwargs takes plain values only (max_current, dt, observation_noise, task, ...); scenarios built from
# RandomRanges/EDTParams objects (e.g. `saturated`) and base-controller warm-up are train.py's.
# tests/lab/test_zoo.py keeps this file in step with edt_lab/training/hyperparams/ppo.yml.
EDTDoublePendulum-v0:
  n_timesteps: 6000000
  policy: MlpPolicy
  n_envs: 256
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_kwargs: {}
  env_wrapper:
    - edt_lab.training.envs.training_env_wrapper:
        residual: decoupling
        residual_scale: 0.5
        observe_base: false
        reward_scale: 0.01
  learning_rate: !!float 3e-4
  n_steps: 32
  batch_size: 2048
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-2.5)"
