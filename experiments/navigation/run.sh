#!/usr/bin/env bash
# The safe-navigation experiment of issue 13 (see README.md), its Q-models, and the CartPole
# reward slice.
# Both write into this directory; rerunning resumes an interrupted posterior from its
# checkpoint (the other steps are cheap and run again).
set -euo pipefail
cd "$(dirname "$0")"
VW=${VW:-../../.venv/bin/valuewalk}
export OPENBLAS_NUM_THREADS=1
[ -f run/report.json ] || $VW navigation --out run --no-progress
# the other Q-models of README.md's table (the default above is last-layer)
for model in mlp features; do
  [ -f "$model/report.json" ] || $VW navigation --q-model "$model" --out "$model" --no-progress
done
[ -f ../CartPole-v1.npz ] || $VW demos generate --env CartPole-v1 --trajectories 1000 \
    --seed 0 --out ../CartPole-v1.npz --no-progress
[ -f cartpole_n1/metrics.json ] || $VW control run --env CartPole-v1 \
    --demos ../CartPole-v1.npz --method valuewalk --trajectories 1 --chains 2 --warmup 300 \
    --samples 300 --episodes 100 --max-minutes 20 --no-progress --out cartpole_n1
$VW reward slice --posterior cartpole_n1/posterior.nc --dims 2,3 --action 1 \
    --out cartpole_reward_slice.png
