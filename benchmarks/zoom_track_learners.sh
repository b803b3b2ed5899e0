#!/usr/bin/env bash
# The learned zoom on vsgym/ZoomTrack-v0 under the reward contract: PPO from scratch, SAC
# and residual PPO on the tuned rule, 3 training seeds each (50k, 30k and 50k steps: about
# 17 min a run two at a time on 2 cores; any run is stopped at 30 min), two runs at a
# time; then the study on the 200 held-out seeds 20000-20199 beside the tuned rules and
# the shipped static-target agent.
# Usage: benchmarks/zoom_track_learners.sh [train|study|all] (default all); RUNS=runs/zoom-track-learners
set -euo pipefail
RUNS=${RUNS:-runs/zoom-track-learners}
VSGYM=${VSGYM:-vsgym}
COMMON=(--eval-episodes 20 --final-episodes 0 --no-progress)

train_one() {  # env algo seed steps eval_freq
    local name=$1-$2-$3 log=$RUNS/logs
    mkdir -p "$log"
    echo "$(date -u +%FT%TZ) start $name" >> "$RUNS/runs.log"
    local t0=$SECONDS rc=0
    timeout 1800 $VSGYM train --env "$1" --algo "$2" --seed "$3" --log-folder "$RUNS/$2-${1#vsgym/}-s$3" \
        --timesteps "$4" --eval-freq "$5" --save-freq "$5" "${COMMON[@]}" > "$log/${name//\//_}.log" 2>&1 || rc=$?
    echo "$(date -u +%FT%TZ) end $name rc=$rc wall_s=$((SECONDS - t0))" >> "$RUNS/runs.log"
}

train() {
    local jobs=(
        "vsgym/ZoomTrack-v0 ppo 0 50000 12500" "vsgym/ZoomTrack-v0 sac 0 30000 10000"
        "vsgym/ZoomTrackResidual-v0 ppo 0 50000 12500" "vsgym/ZoomTrack-v0 ppo 1 50000 12500"
        "vsgym/ZoomTrack-v0 sac 1 30000 10000" "vsgym/ZoomTrackResidual-v0 ppo 1 50000 12500"
        "vsgym/ZoomTrack-v0 ppo 2 50000 12500" "vsgym/ZoomTrack-v0 sac 2 30000 10000"
        "vsgym/ZoomTrackResidual-v0 ppo 2 50000 12500"
    )
    for job in "${jobs[@]}"; do
        # shellcheck disable=SC2086
        train_one $job &
        while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n; done
    done
    wait
}

study() {
    local ppo=() sac=() res=() s
    for s in 0 1 2; do  # each run's best checkpoint (by held-out success, then return)
        ppo+=("$RUNS/ppo-ZoomTrack-v0-s$s/ppo/vsgym-ZoomTrack-v0_1/best_model.zip")
        sac+=("$RUNS/sac-ZoomTrack-v0-s$s/sac/vsgym-ZoomTrack-v0_1/best_model.zip")
        res+=("$RUNS/ppo-ZoomTrackResidual-v0-s$s/ppo/vsgym-ZoomTrackResidual-v0_1/best_model.zip")
    done
    local IFS=,
    $VSGYM study zoom --env vsgym/ZoomTrack-v0 --tuned envs/models/zoom_track_rules.json --tuned-only \
        --policies heuristic-zoom,margin-zoom,tordoff-murray,zoom-agent \
        --model "envs/models/zoom_agent.zip,${ppo[*]},${sac[*]}" --residual-model "${res[*]}" \
        --episodes 200 --seed 20000 --workers 2 --json "$RUNS/study/zoom.json" --out "$RUNS/study"
}

case "${1:-all}" in
    train) train ;;
    study) study ;;
    all) train; study ;;
    *) echo "usage: $0 [train|study|all]" >&2; exit 2 ;;
esac
