# TQC (sb3-contrib) hyperparameters keyed by env id (rl-baselines3-zoo layout): `default:`
# applies to an env without an entry; an entry starts from it (`<<: *default`, a YAML
# merge key) and overrides it key by key, so every entry is complete for rl-zoo3 too.
# Hyperparameters only: no env settings (env_kwargs), which are the env id's. Plain YAML:
# no Python strings; activation_fn stays at SB3's default (ReLU). The default is SAC's
# with TQC's own critics (5 critics of 25 quantiles, the 2 top ones of each dropped).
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
  top_quantiles_to_drop_per_net: 2
  policy_kwargs:
    net_arch: [256, 256]
    n_critics: 5
    n_quantiles: 25

vsgym/PinholeServo-v0:
  <<: *default

vsgym/ZoomServo-v0:
  <<: *default

vsgym/FisheyeServo-v0:
  <<: *default

# the pixel env: a CNN on 84x84x3 images; a smaller buffer (50k transitions, about
# 2 GB with the next observations)
vsgym/PinholeServoPixels-v0:
  <<: *default
  policy: CnnPolicy
  buffer_size: 50000
