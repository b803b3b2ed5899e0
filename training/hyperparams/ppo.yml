# PPO hyperparameters keyed by env id (rl-baselines3-zoo layout): `default:` applies to an
# env without an entry; an entry starts from it (`<<: *default`, a YAML merge key) and
# overrides it key by key, so every entry is complete for rl-zoo3 too. Hyperparameters
# only: no env settings (env_kwargs), which are the env id's. Plain YAML: no Python
# strings; activation_fn stays at SB3's default (tanh for PPO).
default: &default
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
    log_std_init: -1.0

# the feature servo envs: a recipe for the batched env (vsgym train --vec batched),
# 64 sub-envs x 128 steps per update (README: "Training")
vsgym/PinholeServo-v0: &servo
  <<: *default
  n_timesteps: 1000000
  n_envs: 64
  n_steps: 128
  batch_size: 1024
  n_epochs: 5
  normalize: {epsilon: 1.0e-4}  # constant inputs (reference pixels) scaled 100x at most
  policy_kwargs:
    net_arch: [128, 128]
    log_std_init: -1.0

vsgym/ZoomServo-v0:
  <<: *servo

vsgym/FisheyeServo-v0:
  <<: *servo

vsgym/PinholeServoHard-v0:
  <<: *servo

# the shipped pinhole model's env: half the tolerance, 1.5M steps
vsgym/PinholeServoPrecise-v0:
  <<: *servo
  n_timesteps: 1500000

# the pixel-based agent: NatureCNN on 84x84 images, 8 PyBullet envs (rendering); images
# are not normalized (SB3 scales them to [0, 1]), rewards are
vsgym/PinholeServoPixels-v0:
  <<: *default
  n_timesteps: 100000
  n_envs: 8
  policy: CnnPolicy
  n_steps: 128
  batch_size: 256
  n_epochs: 3
  learning_rate: 2.5e-4
  normalize: {norm_obs: false, norm_reward: true}
  policy_kwargs:
    net_arch: [64]
    log_std_init: -1.0

# the zoom agent shipped in vsgym/envs/models/ (README: "Learned zoom control"), trained
# on the fast detection path
vsgym/ZoomControlFast-v0: &zoom
  <<: *default
  n_timesteps: 100000
  n_envs: 2
  n_steps: 1024
  batch_size: 128
  gamma: 0.99
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -0.5

vsgym/ZoomControl-v0:
  <<: *zoom

# the moving-target zoom task (blurred raster images): the same recipe, a 30-minute budget
vsgym/ZoomTrack-v0:
  <<: *zoom
  n_timesteps: 150000

# the residual zoom agent on the best tuned rule (zero action = the rule): ZoomTrack's recipe,
# but the policy starts with std exp(-1.5) = 0.22 instead of exp(-0.5) = 0.61, so that
# early exploration stays near the rule (a correction of +-0.6 x residual_scale on every
# step would blur or lose the target and bury the rule's 87 % under noise)
vsgym/ZoomTrackResidual-v0:
  <<: *zoom
  n_timesteps: 150000
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5

# residual RL on the points controller, errors wide enough to leave its stability domain
# (the shipped model: training/models/residual-points-ppo.json records the run)
vsgym/ResidualServoErrorGain-v0: &residual
  <<: *default
  n_timesteps: 300000
  n_envs: 2
  n_steps: 1024
  batch_size: 128
  learning_rate: 1.0e-3
  policy_kwargs:
    net_arch: {pi: [], vf: [64, 64]}
    log_std_init: -1.5

vsgym/ResidualServo-v0:
  <<: *residual

# the varying-plant residual envs: the plant changes per episode, so the correction must
# depend on what the policy observes (an MLP policy, not the linear map above)
vsgym/ResidualServoTahri6-v0: &residual_plant
  <<: *residual
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5

vsgym/ResidualServoMalis7-v0:
  <<: *residual_plant

# the residual on malis7's broyden law (training/models/residual-malis7-broyden-ppo.json):
# SB3's learning rate and a KL limit, which kept these runs' updates stable
vsgym/ResidualServoMalis7Broyden-v0:
  <<: *residual_plant
  learning_rate: 3.0e-4
  target_kl: 0.02

# pure RL on the residual env (training/models/rl-ppo.json)
vsgym/ResidualServoNoBase-v0:
  <<: *default
  n_timesteps: 250000
  n_envs: 1
  n_steps: 2048
  batch_size: 128
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5
