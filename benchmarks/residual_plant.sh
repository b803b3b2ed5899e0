#!/usr/bin/env bash
# Issue 13's learned policies on the varying-plant ids, as run on 15 Dec 2026 (2 shared
# cores, two jobs at a time): residual PPO on the best analytic base of each non-planar
# target (chosen on training seeds 0-99, zero correction: it/current/constant on tahri6,
# 99 %; points/current/constant on malis7, 100 %), 3 training seeds each; residuals on the
# other bases and pure RL (no base, the same observation, MLP and budget), then the
# held-out evaluations and the maps of docs/reproductions/residual-rl.md.
#
#   bash benchmarks/residual_plant.sh        (from the repository root, with make .venv/.dev)
set -euo pipefail
cd "$(dirname "$0")/.."
V=.venv/bin
OUT=runs/i13
mkdir -p $OUT/select

# the choice of the base: every constant-depth variant on training seeds 0-99 (SKIP_SELECT=1:
# already done)
[ -n "${SKIP_SELECT:-}" ] || for t in Tahri6 Malis7; do
  for v in points/current/constant points/mean/constant sdelta/current/constant it/current/constant; do
    IFS=/ read -r f i d <<< "$v"
    $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller zero --episodes 100 --seed 0 \
      --env-kwargs base=$f base_interaction=$i base_depth=$d --json $OUT/select/$t-$f-$i-$d.json
  done
done

T6="--env vsgym/ResidualServoTahri6-v0"
M7="--env vsgym/ResidualServoMalis7-v0"
COMMON="--algo ppo --eval-freq 50000 --eval-episodes 20 --save-freq 50000 --no-progress"
{
  for seed in 0 1 2; do
    echo "$T6 --env-kwargs base=it base_interaction=current base_depth=constant --seed $seed --log-folder $OUT/tahri6-it-constant"
    echo "$M7 --env-kwargs base=points base_interaction=current base_depth=constant --seed $seed --log-folder $OUT/malis7-points-constant"
  done
  for seed in 0 1 2; do
    echo "$T6 --env-kwargs base=none residual_scale=1.0 --seed $seed --log-folder $OUT/tahri6-rl"
  done
  echo "$T6 --env-kwargs base=sdelta base_interaction=current base_depth=constant --seed 0 --log-folder $OUT/tahri6-sdelta-constant"
  echo "$T6 --env-kwargs base=invariant base_interaction=current base_depth=estimated --seed 0 --log-folder $OUT/tahri6-invariant-estimated"
} | xargs -P 2 -I{} sh -c "nice $V/vsgym train {} $COMMON"
# one other algorithm: SAC on tahri6's best base (sac.yml's residual recipe; it ran beside
# the two jobs above at about 40 steps/s and was stopped at its 40k checkpoint, 17 min, then
# its best model evaluated on the test seeds as vsgym train does at the end)
$V/vsgym train $T6 --algo sac --env-kwargs base=it base_interaction=current base_depth=constant \
  --seed 0 --log-folder $OUT/tahri6-it-constant-sac --eval-freq 20000 --eval-episodes 20 \
  --save-freq 20000 --no-progress || true  # stopped by hand at 40k steps
$V/python -c "from pathlib import Path; from vsgym.training.train import final_evaluation; \
final_evaluation(Path('$OUT/tahri6-it-constant-sac/sac/vsgym-ResidualServoTahri6-v0_1'), \
'vsgym/ResidualServoTahri6-v0', dict(base='it', base_interaction='current', base_depth='constant'), 100)"

# the bases alone (zero correction) on the learned policies' test seeds 20000-20099
mkdir -p $OUT/heldout
for tv in Tahri6:it/current/constant Tahri6:sdelta/current/constant Tahri6:points/current/constant \
          Tahri6:invariant/current/estimated Malis7:points/current/constant; do
  t=${tv%%:*}; IFS=/ read -r f i d <<< "${tv#*:}"
  $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller zero --episodes 100 --seed 20000 \
    --env-kwargs base=$f base_interaction=$i base_depth=$d --json $OUT/heldout/$t-$f-$i-$d.json
done

# held-out maps in the training box (seeds 20000-20009 per cell), the depth direction the
# worst unbalanced vertex (the rule of the env's draws), with every variant of $VARIANTS
# on the map, the best single one chosen on 50 training episodes and the envelope
# (8 min on tahri6, 23 min on malis7, 11 min on the square, beside other jobs); then the
# same out of the training box (every range x 1.5, a 1.5x grid; the box drawn in red).
VARIANTS=points/current/constant,points/mean/constant,sdelta/current/constant,it/current/constant,points/current/estimated
models() { ls $OUT/$1/ppo/*/best_model.zip | paste -sd, -; }
mkdir -p $OUT/maps
common="--grid 5 --episodes-per-cell 10 --variants $VARIANTS --select-episodes 50 --resume"
for box in "box" "ood --env-kwargs error_scale=1.5 --x focal:-0.9:0.9 --y depthdist:-0.6:0.6"; do
  read -r name extra <<< "$box"
  [ "$name" = box ] && extra="--x focal:-0.6:0.6 --y depthdist:-0.4:0.4"
  # the square: the shipped residual (its own per-point base, the fixed plant)
  $V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic,residual \
    --controller points/current/constant $extra $common \
    --json $OUT/maps/square-$name-variants.json --out $OUT/maps/square-$name-variants
  for tb in "Tahri6 tahri6-it-constant it/current/constant" "Malis7 malis7-points-constant points/current/constant"; do
    read -r t folder base <<< "$tb"
    $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic,residual \
      --residual-model "$(models $folder)" --controller $base --depth-imbalance 0.25 $extra $common \
      --json $OUT/maps/${t,,}-$name-variants.json --out $OUT/maps/${t,,}-$name-variants
  done
done
$V/python benchmarks/region_table.py $(for t in square tahri6 malis7; do for b in box ood; do
  echo "$t,$b=$OUT/maps/$t-$b-variants.json"; done; done)
# (pure RL is judged on its 100 held-out episodes, final_evaluation.json: its map would cost
# 300 steps per episode)

# out of the training box: every range x 1.5 (error_scale), the same 100 test seeds
mkdir -p $OUT/ood
for tb in "Tahri6 tahri6-it-constant it current constant" "Malis7 malis7-points-constant points current constant"; do
  read -r t folder f i d <<< "$tb"
  $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller zero --episodes 100 --seed 20000 \
    --env-kwargs base=$f base_interaction=$i base_depth=$d error_scale=1.5 --json $OUT/ood/$t-base.json
  for k in 1 2 3; do
    $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller model --episodes 100 --seed 20000 \
      --model $OUT/$folder/ppo/vsgym-ResidualServo$t-v0_$k/best_model.zip \
      --env-kwargs base=$f base_interaction=$i base_depth=$d error_scale=1.5 \
      --json $OUT/ood/$t-residual-$k.json
  done
done

# 21 Dec 2026: tahri6's residual trained on the 1.5x box itself, first as above (seeds 0
# and 1), then with the shipped square residual's error observation and penalty (3 seeds);
# the 1.5x map of the latter beside its base (4 min with two workers).
X15="base=it base_interaction=current base_depth=constant error_scale=1.5"
{
  for seed in 0 1; do echo "$T6 --env-kwargs $X15 --seed $seed --log-folder $OUT/tahri6-it-constant-x1.5"; done
  for seed in 0 1 2; do
    echo "$T6 --env-kwargs $X15 error_gain=50 failure_penalty=40 --seed $seed --log-folder $OUT/tahri6-it-constant-x1.5-gain50"
  done
} | xargs -P 2 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON"
$V/vsgym study robustness-learned $T6 --policies analytic,residual \
  --residual-model "$(models tahri6-it-constant-x1.5-gain50)" --controller it/current/constant \
  --depth-imbalance 0.25 --env-kwargs $X15 error_gain=50 failure_penalty=40 \
  --x focal:-0.9:0.9 --y depthdist:-0.6:0.6 --grid 5 --episodes-per-cell 10 --workers 2 \
  --json $OUT/maps/tahri6-x1.5-gain50.json --out $OUT/maps/tahri6-x1.5-gain50
# the same on malis7's best base (9-9.5 min per run)
M15="base=points base_interaction=current base_depth=constant error_scale=1.5 error_gain=50 failure_penalty=40"
for seed in 0 1 2; do echo "$M7 --env-kwargs $M15 --seed $seed --log-folder $OUT/malis7-points-constant-x1.5-gain50"; done \
  | xargs -P 2 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON"
$V/vsgym study robustness-learned $M7 --policies analytic,residual \
  --residual-model "$(models malis7-points-constant-x1.5-gain50)" --controller points/current/constant \
  --depth-imbalance 0.25 --env-kwargs $M15 --x focal:-0.9:0.9 --y depthdist:-0.6:0.6 --grid 5 \
  --episodes-per-cell 10 --workers 2 --json $OUT/maps/malis7-x1.5-gain50.json --out $OUT/maps/malis7-x1.5-gain50

# 22 Dec 2026: tahri6 in the training box with the error x50 observed and a failure
# penalty of 40: residual PPO on the best base and pure RL, 3 seeds each (pure RL 11-13
# min per run; the residuals stopped at the 30-minute budget, 150-190k steps, and then
# evaluated on the test seeds as vsgym train does at its end); their maps in the box.
G="error_gain=50 failure_penalty=40"
{
  for seed in 0 1 2; do
    echo "$T6 --env-kwargs base=none residual_scale=1.0 $G --seed $seed --log-folder $OUT/tahri6-rl-gain50"
    echo "$T6 --env-kwargs base=it base_interaction=current base_depth=constant $G --seed $seed --log-folder $OUT/tahri6-it-constant-gain50"
  done
} | xargs -P 2 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON || true"
for run in $OUT/tahri6-it-constant-gain50/ppo/*; do
  [ -f $run/final_evaluation.json ] || $V/python -c "from pathlib import Path; import yaml; \
from vsgym.training.train import final_evaluation; a = yaml.safe_load(open('$run/args.yml')); \
final_evaluation(Path('$run'), a['env'], a['env_kwargs'], 100)"
done
$V/vsgym study robustness-learned $T6 --policies analytic,residual \
  --residual-model "$(models tahri6-it-constant-gain50)" --controller it/current/constant \
  --depth-imbalance 0.25 --env-kwargs $G --x focal:-0.6:0.6 --y depthdist:-0.4:0.4 --grid 5 \
  --episodes-per-cell 10 --workers 2 --json $OUT/maps/tahri6-gain50.json --out $OUT/maps/tahri6-gain50
$V/vsgym study robustness-learned $T6 --policies analytic,rl --rl-model "$(models tahri6-rl-gain50)" \
  --controller it/current/constant --depth-imbalance 0.25 --env-kwargs $G --x focal:-0.6:0.6 \
  --y depthdist:-0.4:0.4 --grid 5 --episodes-per-cell 10 --workers 2 \
  --json $OUT/maps/tahri6-rl-gain50.json --out $OUT/maps/tahri6-rl-gain50  # added 22 Dec, fourth session

# Where eig(Q) of the best bases is unstable at all (the analytic map, the study's camera,
# F = 800 px): nowhere over focal -95..+300 % x depthdist +-95 % or pp +-200 px x depth
# -90..+300 %; only at principal-point errors near one focal length.
for ct in "it/current/constant tahri6" "points/current/constant malis7"; do
  read -r c t <<< "$ct"
  $V/vsgym study robustness --controller $c --target $t --x focal:-0.95:3 --y depthdist:-0.95:0.95 --grid 11 --no-empirical
  $V/vsgym study robustness --controller $c --target $t --x pp:-1000:1000 --y focal:-0.6:0.6 --grid 21 \
    --no-empirical --json docs/robustness-eig-pp-$t-${c%%/*}.json
done

# malis7 with principal-point errors up to +-120 px (0.94 F) added to the env's box: the
# analytic family on training seeds 0-49 (the best: sdelta/current/constant, 20 %), then
# residual PPO on it with the error x50 observed, 3 seeds, and the map over pp +-160 px
# (1.25 F: the outer columns out of the box, where the point law's eig(Q) is unstable).
for P in pp_error=120 pp_error=40; do
for v in points/current/constant points/desired/constant points/mean/constant points/current/desired \
         points/current/estimated sdelta/current/constant it/current/constant it/desired/constant \
         invariant/current/estimated invariant/desired/desired invariant/mean/estimated; do
  IFS=/ read -r f i d <<< "$v"
  $V/vsgym evaluate $M7 --controller zero --episodes 50 --seed 0 \
    --env-kwargs base=$f base_interaction=$i base_depth=$d $P --json $OUT/select/malis7-pp${P#pp_error=}-$f-$i-$d.json
done
done
P="pp_error=120"
MP="base=sdelta base_interaction=current base_depth=constant $P $G"
for seed in 0 1 2; do echo "$M7 --env-kwargs $MP --seed $seed --log-folder $OUT/malis7-sdelta-constant-pp120-gain50"; done \
  | xargs -P 2 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON || true"
$V/vsgym study robustness-learned $M7 --policies analytic,residual \
  --residual-model "$(models malis7-sdelta-constant-pp120-gain50)" --controller sdelta/current/constant \
  --variants points/current/constant,points/current/estimated,sdelta/current/constant,it/current/constant,invariant/current/estimated \
  --select-episodes 50 --depth-imbalance 0.25 --env-kwargs $MP --x pp:-160:160 --y focal:-0.6:0.6 \
  --grid 5 --episodes-per-cell 10 --workers 2 --json $OUT/maps/malis7-pp120.json --out $OUT/maps/malis7-pp120
# the point law alone over pp +-160 px (9x9): only the pp = 0 column reaches 90 %
$V/vsgym study robustness-learned $M7 --policies analytic --controller points/current/constant \
  --depth-imbalance 0.25 --x pp:-160:160 --y focal:-0.6:0.6 --grid 9 --episodes-per-cell 10 \
  --json $OUT/maps/malis7-pp-analytic.json
# the paired test outcomes of docs/residual-gain50-runs.json (the base alone, then each model)
for folder in tahri6-it-constant-gain50 tahri6-rl-gain50 malis7-sdelta-constant-pp120-gain50; do
  $V/python benchmarks/paired_heldout.py $OUT/$folder/ppo/* --json $OUT/paired-$folder.json
done
# the same on a +-40 px box (0.31 F), where the point law half works: it is the best of the
# family there (66 % on the training seeds, tied with points/mean/constant)
MP="base=points base_interaction=current base_depth=constant pp_error=40 $G"
for seed in 0 1 2; do echo "$M7 --env-kwargs $MP --seed $seed --log-folder $OUT/malis7-points-constant-pp40-gain50"; done \
  | xargs -P 3 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON || true"
$V/python benchmarks/paired_heldout.py $OUT/malis7-points-constant-pp40-gain50/ppo/* \
  --json $OUT/paired-malis7-points-constant-pp40-gain50.json
$V/vsgym study robustness-learned $M7 --policies analytic,residual \
  --residual-model "$(models malis7-points-constant-pp40-gain50)" --controller points/current/constant \
  --variants points/current/constant,points/mean/constant,it/desired/constant \
  --select-episodes 50 --depth-imbalance 0.25 --env-kwargs $MP --x pp:-160:160 --y focal:-0.6:0.6 \
  --grid 5 --episodes-per-cell 10 --workers 2 --json $OUT/maps/malis7-pp40.json --out $OUT/maps/malis7-pp40

# 22 Dec 2026, later: the family tuned on its base gain (training seeds 0-49) on the +-40 px
# and +-120 px boxes. This loop covers the main settings; the 89 that ran (gains 1-96, the
# point laws with per-point depths too) are listed in docs/residual-tuned-runs.json "tuning"
tune() {  # TARGET FEATURES/INTERACTION/DEPTH PP GAINS...: the base alone, 50 training seeds
  local t=$1 f i d pp=$3; IFS=/ read -r f i d <<< "$2"; shift 3
  for g in "$@"; do
    $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller zero --episodes 50 --seed 0 \
      --env-kwargs base=$f base_interaction=$i base_depth=$d pp_error=$pp base_gain=$g \
      --json $OUT/select/$t-pp$pp-$f-$i-$d-g$g.json
  done
}
for P in 40 120; do for t in Tahri6 Malis7; do
  for v in points/current/constant points/mean/constant sdelta/current/constant it/desired/constant; do
    tune $t $v $P 3 6 12 24
  done
done; done
# the earlier residuals paired with the tuned bases on the test seeds, and the tuned bases' maps
$V/python benchmarks/paired_heldout.py $OUT/malis7-points-constant-pp40-gain50/ppo/* \
  --baseline points/current/constant@8 --baseline points/current/constant@24 --json $OUT/paired-malis7-pp40-tuned.json
$V/python benchmarks/paired_heldout.py $OUT/tahri6-it-constant-gain50/ppo/* --baseline it/current/constant@2 \
  --json $OUT/paired-tahri6-inbox-tuned.json
$V/vsgym study robustness-learned $M7 --policies analytic --controller points/current/constant@8 --depth-imbalance 0.25 \
  --env-kwargs base=points base_interaction=current base_depth=constant pp_error=40 $G --x pp:-160:160 --y focal:-0.6:0.6 \
  --grid 5 --episodes-per-cell 10 --json $OUT/maps/malis7-pp40-tuned8.json
$V/vsgym study robustness-learned $T6 --policies analytic --controller it/current/constant@2 --depth-imbalance 0.25 \
  --env-kwargs base=it base_interaction=current base_depth=constant $G --x focal:-0.6:0.6 --y depthdist:-0.4:0.4 \
  --grid 5 --episodes-per-cell 10 --json $OUT/maps/tahri6-inbox-tuned2.json
$V/vsgym study robustness-learned $T6 --policies analytic --controller it/current/constant@4 --depth-imbalance 0.25 \
  --env-kwargs base=it base_interaction=current base_depth=constant error_scale=1.5 $G --x focal:-0.9:0.9 \
  --y depthdist:-0.6:0.6 --grid 5 --episodes-per-cell 10 --json $OUT/maps/tahri6-x1.5-tuned4.json
# residual PPO on a tuned base (TARGET FEATURES[/INTERACTION] GAIN PP; interaction current
# unless named), 3 seeds, three jobs at a time; the paired test outcomes; the +-160 px map with
# the variants (VARIANTS) tuned on GAINS; optionally a run-name SUFFIX, more training flags
# (EXTRA) and a variant to pair with too
tuned_residual() {
  local t=$1 b=${2%%/*} i=current g=$3 pp=$4 variants=$5 gains=$6 suffix=${7:-} extra=${8:-} baseline=${9:-}
  [[ $2 == */* ]] && i=${2#*/}
  local tp="base=$b base_interaction=$i base_depth=constant base_gain=$g pp_error=$pp $G"
  local run=$t-$b-g$g-pp$pp$suffix env="--env vsgym/ResidualServo$t-v0"
  [[ $i == current ]] || run=$t-$b-$i-g$g-pp$pp$suffix
  for seed in 0 1 2; do echo "$env --env-kwargs $tp --seed $seed --log-folder $OUT/$run"; done \
    | xargs -P 3 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON $extra || true"
  $V/python benchmarks/paired_heldout.py $OUT/$run/ppo/* ${baseline:+--baseline $baseline} \
    --json $OUT/paired-$run.json
  $V/vsgym study robustness-learned $env --policies analytic,residual --residual-model "$(models $run)" \
    --controller $b/$i/constant@$g --variants $variants --gains $gains \
    --select-episodes 50 --depth-imbalance 0.25 --x pp:-160:160 --y focal:-0.6:0.6 --grid 5 --episodes-per-cell 10 \
    --env-kwargs $tp --workers 2 --json $OUT/maps/$run.json --out $OUT/maps/$run
}
# the tuned best bases of the +-120 px box, then the tuned point law of the +-40 px box
tuned_residual Malis7 points 24 120 points/current/constant,points/mean/constant,sdelta/current/constant,it/desired/constant 6,12,24
tuned_residual Tahri6 sdelta 6 120 sdelta/current/constant,points/current/constant,it/current/constant,it/desired/constant 3,6,12
tuned_residual Malis7 points 8 40 points/current/constant,points/mean/constant 4,8,12

# 22 Dec 2026, third session. ViSP's adaptive gain L0:LINF (slope 30) for the tuned bases,
# training seeds 0-49; then every failure of the tuned bases on the test seeds, classified
tune Malis7 points/current/constant 120 48:8 32:8 32:12 24:8 24:12 48:12 32:4
tune Tahri6 sdelta/current/constant 120 12:3 12:2 16:3 9:3 12:4 8:2
tune Malis7 points/current/constant 40 16:4 16:6 12:4 24:6
failures() {  # "TARGET VARIANT PP"...: each base's failures on the test seeds, classified
  for base in "$@"; do
    set -- $base
    $V/python benchmarks/base_failures.py --env vsgym/ResidualServo$1-v0 --controller $2 \
      --env-kwargs pp_error=$3 --json $OUT/failures-$1-$(echo $2 | tr '/@' '--')-pp$3.json
  done
}
failures "Malis7 points/current/constant@24 120" "Tahri6 sdelta/current/constant@6 120" \
  "Malis7 points/current/constant@8 40"
$V/python benchmarks/paired_heldout.py $OUT/Malis7-points-g24-pp120/ppo/* \
  --baseline points/current/constant@24:12 --json $OUT/paired-malis7-pp120-adaptive.json
$V/python benchmarks/paired_heldout.py $OUT/Tahri6-sdelta-g6-pp120/ppo/* \
  --baseline sdelta/current/constant@12:3 --json $OUT/paired-tahri6-pp120-adaptive.json
# residual PPO on malis7's +-120 px box with the optimiser stabilised (SB3's learning rate,
# a KL limit), the map with the adaptive gains among the tuned ones; the tahri6 map likewise
tuned_residual Malis7 points 24 120 points/current/constant,points/mean/constant,sdelta/current/constant,it/desired/constant \
  6,12,24,24:12,32:8 -kl "--set learning_rate=3e-4 --set target_kl=0.02" points/current/constant@24:12
tuned_residual Tahri6 sdelta 6 120 sdelta/current/constant,points/current/constant,it/current/constant,it/desired/constant \
  3,6,12,12:3,12:4 -kl "--set learning_rate=3e-4 --set target_kl=0.02" sdelta/current/constant@12:4
$V/vsgym study robustness-learned $T6 --policies analytic,residual \
  --residual-model "$(models Tahri6-sdelta-g6-pp120)" --controller sdelta/current/constant@6 \
  --variants sdelta/current/constant,points/current/constant,it/current/constant,it/desired/constant \
  --gains 3,6,12,12:3,12:4 --select-episodes 50 --depth-imbalance 0.25 --x pp:-160:160 --y focal:-0.6:0.6 \
  --grid 5 --episodes-per-cell 10 --workers 2 --json $OUT/maps/tahri6-pp120-adaptive.json \
  --env-kwargs base=sdelta base_interaction=current base_depth=constant base_gain=6 pp_error=120 $G

# 22 Dec 2026, fourth session. The "broyden" law (L_hat corrected on line) tuned on training
# seeds 0-49 like the gains above; paired on the test seeds with the constant-gain, adaptive
# and residual policies; its failures; the +-160 px maps with it among the tuned variants
tune Malis7 points/broyden/constant 120 2 4 8 12 24 24:12
tune Malis7 points/broyden/desired 120 8
tune Malis7 sdelta/broyden/constant 120 6
tune Malis7 it/broyden/desired 120 6
tune Malis7 points/broyden/constant 40 4 8 12
tune Tahri6 sdelta/broyden/constant 120 1.5 2 3 4 6 12 12:4
tune Tahri6 it/broyden/constant 120 3 6 12
tune Tahri6 points/broyden/constant 120 3 6 12
tune Tahri6 it/broyden/desired 120 6
for g in 1 2 3 4; do  # the 1.5x box of tahri6 (no pp error): base_gain and error_scale
  $V/vsgym evaluate --env vsgym/ResidualServoTahri6-v0 --controller zero --episodes 50 --seed 0 \
    --env-kwargs base=it base_interaction=broyden base_depth=constant error_scale=1.5 base_gain=$g \
    --json $OUT/select/Tahri6-x1.5-it-broyden-constant-g$g.json
done
P="$V/python benchmarks/paired_heldout.py"  # --recorded: the residuals' shipped test outcomes
$P --recorded docs/residual-stable-ppo-runs.json:malis7-pp120-kl --baseline points/broyden/constant@12 \
  --json $OUT/paired-malis7-pp120-broyden.json
$P --recorded docs/residual-stable-ppo-runs.json:tahri6-pp120-kl --baseline sdelta/broyden/constant@4 \
  --json $OUT/paired-tahri6-pp120-broyden.json
$P --recorded docs/residual-tuned-runs.json:malis7-pp40-g8 --baseline points/broyden/constant@12 \
  --json $OUT/paired-malis7-pp40-broyden.json
$P --recorded docs/residual-tuned-runs.json:tahri6-x1.5-tuned --baseline it/broyden/constant@2 \
  --json $OUT/paired-tahri6-x1.5-broyden.json
failures "Malis7 points/broyden/constant@12 120" "Tahri6 sdelta/broyden/constant@4 120" \
  "Malis7 points/broyden/constant@12 40"
# residual PPO on the broyden law of the +-120 px boxes (the stabler recipe), paired with it
# and the constant-gain base; the +-160 px maps with the broyden law among the tuned variants
tuned_residual Malis7 points/broyden 12 120 \
  points/current/constant,points/mean/constant,sdelta/current/constant,it/desired/constant,points/broyden/constant \
  6,12,24,24:12,32:8 -kl "--set learning_rate=3e-4 --set target_kl=0.02" points/current/constant@24
tuned_residual Tahri6 sdelta/broyden 4 120 \
  sdelta/current/constant,points/current/constant,it/current/constant,it/desired/constant,sdelta/broyden/constant \
  3,4,6,12,12:3,12:4 -kl "--set learning_rate=3e-4 --set target_kl=0.02" sdelta/current/constant@6
# the same residuals on a map twice the training box in pp (+-240 px), 8 variants
wide_map() {  # TARGET FEATURES GAIN VARIANTS GAINS
  local run=$1-$2-broyden-g$3-pp120 tp="base=$2 base_interaction=broyden base_depth=constant base_gain=$3"
  $V/vsgym study robustness-learned --env vsgym/ResidualServo$1-v0 --policies analytic,residual \
    --residual-model "$(models $run-kl)" --controller $2/broyden/constant@$3 --variants $4 --gains $5 \
    --select-episodes 50 --depth-imbalance 0.25 --x pp:-240:240 --y focal:-0.6:0.6 --grid 5 \
    --episodes-per-cell 10 --workers 2 --json $OUT/maps/$run-wide.json --out $OUT/maps/$run-wide \
    --env-kwargs $tp pp_error=120 $G
}
wide_map Tahri6 sdelta 4 sdelta/current/constant,sdelta/broyden/constant 3,4,6,12:3
wide_map Malis7 points 12 points/current/constant,points/broyden/constant 6,12,24,24:12

# 22 Dec 2026, fifth session: tahri6 on a +-240 px box, where the law leaves room (94 % of
# the training seeds) and eig(Q) is unstable for pp <= -200 px; the law tuned on training
# seeds (12 settings), residual PPO on the chosen @4 (3 seeds), paired, maps +-320 / +-480 px
tune Tahri6 sdelta/broyden/constant 240 1.5 2 3 4 6 12:4
tune Tahri6 it/broyden/constant 240 3 6 12
tune Tahri6 points/broyden/constant 240 3 6 12
box_residual() {  # GAIN PP GAINS HALF...: residual PPO on tahri6's law@GAIN of the +-PP px
  # box (3 seeds), paired on the test seeds, maps +-HALF px with the variants at GAINS
  local g=$1 pp=$2 gains=$3; shift 3
  local run=Tahri6-sdelta-broyden-g$g-pp$pp-kl
  local tp="base=sdelta base_interaction=broyden base_depth=constant base_gain=$g pp_error=$pp $G"
  for seed in 0 1 2; do echo "$T6 --env-kwargs $tp --seed $seed --log-folder $OUT/$run"; done \
    | xargs -P 3 -I{} sh -c "timeout 1790 nice $V/vsgym train {} $COMMON --set learning_rate=3e-4 --set target_kl=0.02 || true"
  $V/python benchmarks/paired_heldout.py $OUT/$run/ppo/* --json $OUT/paired-$run.json
  for half in "$@"; do
    $V/vsgym study robustness-learned $T6 --policies analytic,residual --residual-model "$(models $run)" \
      --controller sdelta/broyden/constant@$g \
      --variants sdelta/current/constant,points/current/constant,it/current/constant,sdelta/broyden/constant \
      --gains $gains --select-episodes 50 --depth-imbalance 0.25 --x pp:-$half:$half --y focal:-0.6:0.6 \
      --grid 5 --episodes-per-cell 10 --env-kwargs $tp --workers 2 \
      --json $OUT/maps/$run-$half.json --out $OUT/maps/$run-$half
  done
}
box_residual 4 240 2,3,4,6 320 480
# the eig(Q)-unstable share of the (u0, v0) training squares (zero focal error, 25 x 25 cells)
$V/python - <<'PY'
import numpy as np
from vsgym.controllers.robustness import closed_loop_matrix, feature_factory, goal_image, stability_margin
from vsgym.controllers.variants import goal_depths
from vsgym.envs.servo_env import env_parts
from vsgym.errors import ModelError
sensor, task = env_parts("vsgym/ResidualServoTahri6-v0", base="sdelta", base_depth="constant")
camera, target = sensor.camera(), task.target
uv, depth, _ = goal_image(camera, target, None)
features = feature_factory("sdelta", target)
for half in (240, 360):
    grid = np.linspace(-half, half, 25)
    unstable = [
        stability_margin(closed_loop_matrix(features(e.nominal_camera(camera)), camera, uv, depth,
                                            goal_depths("constant", e.nominal_depths(depth)[None])))[0] <= 0
        for e in (ModelError(pp=(float(u), float(v))) for u in grid for v in grid)
    ]
    print(f"eig(Q) unstable in {np.mean(unstable):.1%} of the +-{half} px (u0, v0) square")
PY
# the seed-0 residual's actions at pp = (-240, -240) px: saturated or not (20 test seeds)
$V/python - <<'PY'
from pathlib import Path
import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO
import vsgym.envs  # noqa: F401
kw = dict(base="sdelta", base_interaction="broyden", base_depth="constant", base_gain=4,
          pp_error=240, error_gain=50, failure_penalty=40)
env = gym.make("vsgym/ResidualServoTahri6-v0", **kw)
run = next(r for r in Path("runs/i13/Tahri6-sdelta-broyden-g4-pp240-kl/ppo").iterdir()
           if "--seed 0 " in (r / "command.txt").read_text())  # the folders follow the start order
model = PPO.load(run / "best_model.zip", device="cpu")
for opts, label in ((None, "drawn"), ({"errors": {"pp": (-240.0, -240.0)}}, "pp=(-240,-240)")):
    acts, succ = [], []
    for s in range(20000, 20020):
        obs, info = env.reset(seed=s, options=opts)
        done = False
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            acts.append(a)
            obs, r, te, tr, info = env.step(a)
            done = te or tr
        succ.append(info["is_success"])
    A = np.abs(np.array(acts))
    print(label, "success", np.mean(succ), "mean |a|", A.mean().round(3),
          "saturated (>0.99)", (A > 0.99).mean().round(3), "p95", np.percentile(A, 95).round(3))
PY
# the same on a +-360 px box (12.6 % of its square eig-unstable): the law tuned, the chosen @2
tune Tahri6 sdelta/broyden/constant 360 1.5 2 3 4 6 12:4
tune Tahri6 it/broyden/constant 360 3
tune Tahri6 points/broyden/constant 360 3
box_residual 2 360 1.5,2,3,4 480
# the goal's maps again on fresh episodes: seeds 30000-30009 (malis7 +-160 px), then 30 per
# cell from seed 40000 (malis7 +-160 / +-240 px; tahri6 +-160 px for the +-120 px box, +-320
# px for the +-240 px box), with the broyden law at two gains as the variants
fresh_map() {  # RUN FEATURES GAIN PP HALF GAINS SEED EPISODES NAME
  local t=${1%%-*} tp="base=$2 base_interaction=broyden base_depth=constant base_gain=$3 pp_error=$4 $G"
  $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic,residual \
    --residual-model "$(models $1)" --controller $2/broyden/constant@$3 \
    --variants $2/broyden/constant --gains $6 --select-episodes 50 --depth-imbalance 0.25 \
    --x pp:-$5:$5 --y focal:-0.6:0.6 --grid 5 --episodes-per-cell $8 --seed $7 --workers 2 \
    --env-kwargs $tp --json $OUT/maps/$9.json --out $OUT/maps/$9
}
fresh_map Malis7-points-broyden-g12-pp120-kl points 12 120 160 6,12 30000 10 malis7-pp120-broyden-seed30000
fresh_map Malis7-points-broyden-g12-pp120-kl points 12 120 160 6,12 40000 30 malis7-pp120-broyden-e30
fresh_map Malis7-points-broyden-g12-pp120-kl points 12 120 240 6,12 40000 30 malis7-pp120-broyden-wide-e30
fresh_map Tahri6-sdelta-broyden-g4-pp120-kl sdelta 4 120 160 3,4 40000 30 tahri6-pp120-broyden-e30
fresh_map Tahri6-sdelta-broyden-g4-pp240-kl sdelta 4 240 320 3,4 40000 30 tahri6-pp240-broyden-320-e30
# the shipped square residual out of its box (1.5x), 30 fresh episodes per cell
$V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic,residual \
  --controller points/current/constant --env-kwargs error_scale=1.5 --x focal:-0.9:0.9 \
  --y depthdist:-0.6:0.6 --grid 5 --episodes-per-cell 30 --seed 40000 --workers 2 \
  --json $OUT/maps/square-ood-e30.json --out $OUT/maps/square-ood-e30

# 22 Dec 2026, sixth session: the region table's maps (above: 10 episodes, seeds 20000-20009
# in every cell) again with 30 fresh episodes per cell (seed 40000), in and out of the box
# (1-8 min per map beside up to six training jobs). The tahri6 residuals with the error x50
# observed retrained to their chosen 100k checkpoint (the same validation and test outcomes,
# 0.99 / 0.93 / 0.98), malis7's on its best base (new models: 0.99 / 1.0 / 1.0), the 1.5x-box
# residuals (the same test outcomes); pure RL: the fourth session's models.
E30="--grid 5 --episodes-per-cell 30 --seed 40000 --workers 2"
declare -A AXES=([box]="--x focal:-0.6:0.6 --y depthdist:-0.4:0.4"
                 [ood]="--x focal:-0.9:0.9 --y depthdist:-0.6:0.6")
declare -A SCALE=([box]="" [ood]="error_scale=1.5")
for box in box ood; do
  extra="--env-kwargs ${SCALE[$box]} ${AXES[$box]} $E30 --variants $VARIANTS --select-episodes 50"
  $V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic,residual \
    --controller points/current/constant $extra \
    --json $OUT/maps/square-$box-variants-e30.json --out $OUT/maps/square-$box-variants-e30
  for tb in "Tahri6 it/current/constant" "Malis7 points/current/constant"; do
    read -r t base <<< "$tb"
    $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic \
      --controller $base --depth-imbalance 0.25 $extra \
      --json $OUT/maps/${t,,}-$box-variants-e30.json
  done
done
$V/vsgym study robustness-learned $T6 --policies analytic --controller it/current/constant@2 \
  --depth-imbalance 0.25 ${AXES[box]} $E30 --json $OUT/maps/tahri6-box-it2-e30.json
$V/vsgym study robustness-learned $T6 --policies analytic --controller it/current/constant@4 \
  --depth-imbalance 0.25 --env-kwargs error_scale=1.5 ${AXES[ood]} $E30 \
  --json $OUT/maps/tahri6-ood-it4-e30.json
for seed in 0 1 2; do
  echo "$T6 --env-kwargs base=it base_interaction=current base_depth=constant $G" \
    "--timesteps 100000 --seed $seed --log-folder $OUT/tahri6-it-constant-gain50-100k"
  echo "$M7 --env-kwargs base=points base_interaction=current base_depth=constant" \
    "--seed $seed --log-folder $OUT/malis7-points-constant-e30"
done | xargs -P 3 -I{} sh -c "nice $V/vsgym train {} $COMMON"
for run in "Tahri6 tahri6-it-constant-gain50-100k it/current/constant $G" \
           "Malis7 malis7-points-constant-e30 points/current/constant"; do
  read -r t folder base kw <<< "$run"
  for box in box ood; do
    $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic,residual \
      --residual-model "$(models $folder)" --controller $base --depth-imbalance 0.25 \
      --env-kwargs $kw ${SCALE[$box]} ${AXES[$box]} $E30 \
      --json $OUT/maps/${t,,}-$box-residual-e30.json --out $OUT/maps/${t,,}-$box-residual-e30
  done
done
# the in-box residuals on the 1.5x test draws
for tb in "Tahri6 tahri6-it-constant-gain50-100k it $G" \
          "Malis7 malis7-points-constant-e30 points"; do
  read -r t folder f kw <<< "$tb"
  for run in $OUT/$folder/ppo/*; do
    $V/vsgym evaluate --env vsgym/ResidualServo$t-v0 --controller model --episodes 100 \
      --seed 20000 --model $run/best_model.zip --json $run/ood_evaluation.json \
      --env-kwargs base=$f base_interaction=current base_depth=constant error_scale=1.5 $kw
  done
done
# the residuals trained on the 1.5x box (the 21 Dec commands above, three jobs at a time) and
# their 1.5x maps on 30 fresh episodes per cell
for seed in 0 1 2; do
  echo "$T6 --env-kwargs $X15 $G --seed $seed --log-folder $OUT/tahri6-x1.5-e30"
  echo "$M7 --env-kwargs $M15 --seed $seed --log-folder $OUT/malis7-x1.5-e30"
done | xargs -P 3 -I{} sh -c "nice $V/vsgym train {} $COMMON"
for tb in "Tahri6 tahri6-x1.5-e30 it" "Malis7 malis7-x1.5-e30 points"; do
  read -r t folder f <<< "$tb"
  $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic,residual \
    --residual-model "$(models $folder)" --controller $f/current/constant --depth-imbalance 0.25 \
    --env-kwargs base=$f base_interaction=current base_depth=constant error_scale=1.5 $G \
    ${AXES[ood]} $E30 --json $OUT/maps/${t,,}-x1.5-gain50-e30.json
done
$V/vsgym study robustness-learned $T6 --policies analytic,rl \
  --rl-model "$(models tahri6-rl-gain50)" --controller it/current/constant --depth-imbalance 0.25 \
  --env-kwargs $G ${AXES[box]} $E30 \
  --json $OUT/maps/tahri6-box-rl-e30.json
$V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic,rl \
  --controller points/current/constant ${AXES[box]} $E30 --json $OUT/maps/square-box-rl-e30.json
M=$OUT/maps
$V/python benchmarks/region_table.py "square=$M/square-box-variants-e30.json+$M/square-box-rl-e30.json" \
  "tahri6=$M/tahri6-box-variants-e30.json+$M/tahri6-box-residual-e30.json+$M/tahri6-box-rl-e30.json" \
  "malis7=$M/malis7-box-variants-e30.json+$M/malis7-box-residual-e30.json" \
  "square,ood=$M/square-ood-variants-e30.json" \
  "tahri6,ood=$M/tahri6-ood-variants-e30.json+$M/tahri6-ood-residual-e30.json" \
  "malis7,ood=$M/malis7-ood-variants-e30.json+$M/malis7-ood-residual-e30.json"

# 25 Dec 2026: the in-box maps with every variant of the family (27 on the square, 33 on
# tahri6 and malis7), 30 fresh episodes per cell; 810, 1211 and 1269 s with two workers;
# the square's 1.5x map too (940 s).
ALL="${AXES[box]} $E30 --variants all --select-episodes 50"
$V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic \
  --controller points/current/constant $ALL --json $M/square-box-all-e30.json
for tb in "Tahri6 it/current/constant" "Malis7 points/current/constant"; do
  read -r t base <<< "$tb"
  $V/vsgym study robustness-learned --env vsgym/ResidualServo$t-v0 --policies analytic \
    --controller $base --depth-imbalance 0.25 $ALL --json $M/${t,,}-box-all-e30.json
done
$V/vsgym study robustness-learned --env vsgym/ResidualServo-v0 --policies analytic \
  --controller points/current/constant --env-kwargs error_scale=1.5 ${AXES[ood]} $E30 \
  --variants all --select-episodes 50 --json $M/square-ood-all-e30.json
$V/python benchmarks/region_table.py "square=$M/square-box-all-e30.json" \
  "tahri6=$M/tahri6-box-all-e30.json" "malis7=$M/malis7-box-all-e30.json"
