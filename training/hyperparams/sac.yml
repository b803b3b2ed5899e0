# SAC hyperparameters keyed by env id (rl-baselines3-zoo layout); `default:` applies to
# every env, an env's entry overrides it key by key. Plain YAML only: no Python strings.
default:
  n_timesteps: 100000
  n_envs: 1
  policy: MlpPolicy
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]
    activation_fn: relu

vsgym/PinholeServo-v0:
  env_kwargs:
    control: kinematic

vsgym/ZoomServo-v0:
  env_kwargs:
    control: kinematic

vsgym/FisheyeServo-v0:
  env_kwargs:
    control: kinematic

vsgym/ZoomControl-v0:
  n_timesteps: 100000
  env_kwargs:
    detection: fast
  learning_starts: 2000
  policy_kwargs:
    net_arch: [64, 64]

# residual RL on the points controller (tried, not shipped: 71 steps/s on the 2-core machine)
vsgym/ResidualServo-v0:
  n_timesteps: 300000
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.98
  ent_coef: auto_0.1
  env_kwargs:
    base: points
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: relu
