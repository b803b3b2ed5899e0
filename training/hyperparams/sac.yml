# SAC hyperparameters keyed by env id (rl-baselines3-zoo layout): `default:` applies to an
# env without an entry; an entry starts from it (`<<: *default`, a YAML merge key) and
# overrides it key by key, so every entry is complete for rl-zoo3 too. Hyperparameters
# only: no env settings (env_kwargs), which are the env id's. Plain YAML: no Python
# strings; activation_fn stays at SB3's default (ReLU for SAC).
default: &default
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

vsgym/PinholeServo-v0:
  <<: *default

vsgym/ZoomServo-v0:
  <<: *default

vsgym/FisheyeServo-v0:
  <<: *default

vsgym/ZoomControlFast-v0: &zoom
  <<: *default
  n_timesteps: 100000
  learning_starts: 2000
  policy_kwargs:
    net_arch: [64, 64]

vsgym/ZoomControl-v0:
  <<: *zoom

# the moving target: rendered steps (~60 steps/s with SAC's updates) bound it to 30 min
vsgym/ZoomTrack-v0:
  <<: *zoom
  n_timesteps: 60000

# residual RL on the points controller (tried, not shipped: 71 steps/s on the 2-core machine)
vsgym/ResidualServoErrorGain-v0: &residual
  <<: *default
  n_timesteps: 300000
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 128
  gamma: 0.98
  ent_coef: auto_0.1
  policy_kwargs:
    net_arch: [128, 128]

vsgym/ResidualServo-v0:
  <<: *residual

# the varying-plant residual ids (issue 13): the residual recipe; 60k steps fit 30 min at
# the 40-70 steps/s of 2 shared cores (benchmarks/residual_plant.sh stopped one at 40k)
vsgym/ResidualServoTahri6-v0: &residual_plant
  <<: *residual
  n_timesteps: 60000

vsgym/ResidualServoMalis7-v0:
  <<: *residual_plant

# the pixel env: a CNN on 84x84x3 images; a smaller buffer (50k transitions, about
# 2 GB with the next observations)
vsgym/PinholeServoPixels-v0:
  <<: *default
  policy: CnnPolicy
  buffer_size: 50000
