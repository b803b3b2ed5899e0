#!/usr/bin/env bash
# The RL baselines of docs/training.md ("Results"), as run on 15 Dec 2026 (2 shared cores):
# PPO from scratch on the batched env, 3 training seeds per feature servo env; SAC and TQC,
# one seed on the pinhole env; IBVS on points tuned on training seeds 0-49 (gain x
# saturation grid); every policy evaluated on the same held-out seeds 20000-20099 of the
# PyBullet env (velocity control). Then the table: benchmarks/rl_results.py.
#
#   bash benchmarks/rl_baselines.sh        (from the repository root, with make .venv/.dev)
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin
mkdir -p runs/rl runs/analytic runs/tune runs/detected

for env in PinholeServo FisheyeServo ZoomServo; do
  for seed in 0 1 2; do
    $V/vsgym train --env vsgym/$env-v0 --algo ppo --vec batched --seed $seed --log-folder runs/rl \
      --eval-freq 100000 --eval-episodes 20 --save-freq 250000 --no-progress
  done
done
# the hard variant under the reward contract (25 Dec 2026; 8-10 min a seed beside other
# jobs), its best seed shipped as training/models/hard-ppo.zip
for seed in 0 1 2; do
  $V/vsgym train --env vsgym/PinholeServoHard-v0 --algo ppo --vec batched --seed $seed \
    --timesteps 2000000 --log-folder runs/rl-hard --eval-freq 100000 --eval-episodes 20 \
    --save-freq 250000 --no-progress
done
$V/python benchmarks/ship_model.py runs/rl-hard/ppo/vsgym-PinholeServoHard-v0_{1,2,3} --name hard-ppo
# off-policy: 16 batched sub-envs, 4 gradient steps per 16 transitions
for algo in sac tqc; do
  $V/vsgym train --env vsgym/PinholeServo-v0 --algo $algo --vec batched --n-envs 16 --seed 0 \
    --timesteps 150000 --log-folder runs/rl --eval-freq 50000 --eval-episodes 20 \
    --save-freq 50000 --no-progress --set normalize=true --set gradient_steps=4
done

# the analytic baseline tuned on training seeds: gain x {clip, scale} saturation, 50 episodes
for env in PinholeServo FisheyeServo ZoomServo PinholeServoHard; do
  for g in 1 2 3 5 8 12; do
    $V/vsgym evaluate --env vsgym/$env-v0 --controller points --gain $g --episodes 50 --seed 0 \
      --json runs/tune/$env-points-g$g.json
  done
  for g in 2 3 5 8 12 20; do
    $V/vsgym evaluate --env vsgym/$env-v0 --controller points --gain $g \
      --policy-kwargs saturation=scale --episodes 50 --seed 0 \
      --json runs/tune/$env-points-scale-g$g.json
  done
done
# held-out seeds: the defaults and the tuned choice (the most successes, then the fewest
# steps: gain 20 with scaled saturation on every env)
for env in PinholeServo FisheyeServo ZoomServo PinholeServoHard; do
  for c in points sdelta; do
    $V/vsgym evaluate --env vsgym/$env-v0 --controller $c --episodes 100 --seed 20000 \
      --json runs/analytic/$env-$c.json
  done
  $V/vsgym evaluate --env vsgym/$env-v0 --controller points --gain 20 \
    --policy-kwargs saturation=scale --episodes 100 --seed 20000 \
    --json runs/analytic/$env-points_scale_g20_tuned.json
done
# detected features: the pinhole models and the analytic controllers on rendered images
for k in 1 2 3; do
  $V/vsgym evaluate --env vsgym/PinholeServo-v0 --model runs/rl/ppo/vsgym-PinholeServo-v0_$k/best_model.zip \
    --episodes 100 --seed 20000 --env-kwargs feature_source=detected --json runs/detected/ppo-$k.json
done
$V/vsgym evaluate --env vsgym/PinholeServo-v0 --controller points --gain 20 \
  --policy-kwargs saturation=scale --episodes 100 --seed 20000 --env-kwargs feature_source=detected \
  --json runs/detected/PinholeServo-points_scale_g20_tuned.json

# (the ZoomServo-v0 rows of the table come from this loop run again on the reward taken at
# the reference focal, into runs/rl-zoomfix: the first loop's ZoomServo runs predate it)
$V/python benchmarks/ship_model.py runs/rl-zoomfix/ppo/vsgym-ZoomServo-v0_{1,2,3} --name zoom-ppo

# a tighter training tolerance (1 mm / 0.25 deg), evaluated at the env's own (2 mm / 0.5 deg)
mkdir -p runs/rl-tight runs/tight-eval
for seed in 0 1 2; do
  $V/vsgym train --env vsgym/PinholeServo-v0 --algo ppo --vec batched --seed $seed --timesteps 1500000 \
    --env-kwargs success_translation=0.001 success_rotation=0.25 --log-folder runs/rl-tight \
    --eval-freq 250000 --eval-episodes 20 --save-freq 500000 --no-progress
done
for k in 1 2 3; do
  M=runs/rl-tight/ppo/vsgym-PinholeServo-v0_$k/best_model.zip
  $V/vsgym evaluate --env vsgym/PinholeServo-v0 --model $M --episodes 100 --seed 20000 \
    --json runs/tight-eval/true-$k.json
  $V/vsgym evaluate --env vsgym/PinholeServo-v0 --model $M --episodes 100 --seed 20000 \
    --env-kwargs feature_source=detected --json runs/tight-eval/detected-$k.json
done

# the shipped pinhole model: the best of these seeds (1) trained again on the id that holds
# the tighter tolerance (the same env, so the same run), then shipped
$V/vsgym train --env vsgym/PinholeServoPrecise-v0 --algo ppo --vec batched --seed 1 --log-folder runs/rl-precise \
  --eval-freq 250000 --eval-episodes 20 --save-freq 500000 --no-progress
$V/python benchmarks/ship_model.py runs/rl-precise/ppo/vsgym-PinholeServoPrecise-v0_1 --name pinhole-ppo

# the pixel agent (CnnPolicy on 84x84 images, 8 PyBullet envs), the hard id with a longer
# horizon of discount, and the off-policy algorithms with smaller networks
mkdir -p runs/pix runs/rl-hard2 runs/rl-offpolicy
$V/vsgym train --env vsgym/PinholeServoPixels-v0 --algo ppo --seed 0 --log-folder runs/pix \
  --eval-freq 25000 --eval-episodes 10 --save-freq 25000 --no-progress
$V/vsgym train --env vsgym/PinholeServoHard-v0 --algo ppo --vec batched --seed 0 --timesteps 4000000 \
  --set gamma=0.995 --log-folder runs/rl-hard2 --eval-freq 500000 --eval-episodes 20 \
  --save-freq 1000000 --no-progress
for algo in sac tqc; do
  extra=""; [ $algo = tqc ] && extra="--set policy_kwargs.n_critics=2"
  $V/vsgym train --env vsgym/PinholeServo-v0 --algo $algo --vec batched --n-envs 16 --seed 0 \
    --timesteps 200000 --log-folder runs/rl-offpolicy --set normalize=true --set gradient_steps=8 \
    --set learning_starts=10000 --set "policy_kwargs.net_arch=[128,128]" $extra \
    --eval-freq 50000 --eval-episodes 20 --save-freq 50000 --no-progress
done

# SAC and TQC on the fisheye and zoom envs: 4 batched sub-envs, 2 gradient steps per 4
# transitions, observations normalized. Both SAC runs were stopped at their 100k checkpoint
# (21 min; the 200k budget would have run past 30 min) and their best models evaluated on
# the test seeds by the function `vsgym train` calls at the end (final_evaluation, 100
# episodes); the TQC runs (2 critics) finished their 75k steps (23 min).
mkdir -p runs/rl-offpolicy2
for env in FisheyeServo ZoomServo; do
  $V/vsgym train --env vsgym/$env-v0 --algo sac --vec batched --n-envs 4 --seed 0 \
    --timesteps 200000 --log-folder runs/rl-offpolicy2 --eval-freq 25000 --eval-episodes 20 \
    --save-freq 25000 --no-progress --set normalize=true --set gradient_steps=2 \
    --set learning_starts=5000 || true  # stopped by hand at 100k steps
  $V/python -c "from pathlib import Path; from vsgym.training.train import final_evaluation; \
final_evaluation(Path('runs/rl-offpolicy2/sac/vsgym-$env-v0_1'), 'vsgym/$env-v0', {}, 100)"
  $V/vsgym train --env vsgym/$env-v0 --algo tqc --vec batched --n-envs 4 --seed 0 \
    --timesteps 75000 --log-folder runs/rl-offpolicy2 --eval-freq 25000 --eval-episodes 20 \
    --save-freq 25000 --no-progress --set normalize=true --set gradient_steps=2 \
    --set learning_starts=5000 --set policy_kwargs.n_critics=2
done

$V/python benchmarks/rl_results.py --runs runs/rl runs/rl-zoomfix runs/pix runs/rl-offpolicy \
  runs/rl-offpolicy2 --analytic runs/analytic --json runs/rl/results.json --markdown runs/rl/results.md
$V/vsgym plot runs/rl/ppo runs/rl-zoomfix/ppo --out docs/rl-curves.png
