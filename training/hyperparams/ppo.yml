# PPO hyperparameters keyed by env id (rl-baselines3-zoo layout); `default:` applies to
# every env, an env's entry overrides it key by key. Plain YAML only: no Python strings.
default:
  n_timesteps: 100000
  n_envs: 1
  policy: MlpPolicy
  n_steps: 1024
  batch_size: 64
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0

vsgym/PinholeServo-v0:
  env_kwargs:
    control: kinematic

vsgym/ZoomServo-v0:
  env_kwargs:
    control: kinematic

vsgym/FisheyeServo-v0:
  env_kwargs:
    control: kinematic

# the zoom agent shipped in vsgym/envs/models/ (README: "Learned zoom control")
vsgym/ZoomControl-v0:
  n_timesteps: 100000
  n_envs: 2
  env_kwargs:
    detection: fast
  n_steps: 1024
  batch_size: 128
  gamma: 0.99
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -0.5

# residual RL on the points controller, errors wide enough to leave its stability domain
# (the shipped models: training/models/*.json record the runs)
vsgym/ResidualServo-v0:
  n_timesteps: 300000
  n_envs: 2
  n_steps: 1024
  batch_size: 128
  learning_rate: 1.0e-3
  env_kwargs:
    base: points
    failure_penalty: 40.0
    error_gain: 50.0
  policy_kwargs:
    net_arch: {pi: [], vf: [64, 64]}
    activation_fn: tanh
    log_std_init: -1.5
