#!/usr/bin/env bash
# The continuous-control experiments of issue 4, in the order they were run (see README.md).
# Every step is resumable: a sweep skips jobs whose metrics.json exists, so rerunning this
# script after an interruption finishes what is left.
set -euo pipefail
cd "$(dirname "$0")"
VW=${VW:-../.venv/bin/valuewalk}
# Reduced ValueWalk budget (the paper's 2000 + 5000 per chain is out of reach of one session
# on 2 CPU cores; see README.md): 2 chains x (100 warmup + 100 draws), tree depth <= 6.
BUDGET="--chains 2 --warmup 100 --samples 100 --max-tree-depth 6"
for env in CartPole-v1 Acrobot-v1 LunarLander-v3; do
  [ -f "$env.npz" ] || $VW demos generate --env "$env" --trajectories 1000 --seed 0 \
                         --out "$env.npz" --no-progress
done
$VW control sweep --env CartPole-v1 --demos CartPole-v1.npz --splits 5 \
    --methods valuewalk $BUDGET --workers 2 --no-progress --out cartpole
$VW control sweep --env CartPole-v1 --demos CartPole-v1.npz --splits 5 \
    --methods avril,bc --workers 2 --no-progress --out cartpole
$VW control sweep --env Acrobot-v1 --demos Acrobot-v1.npz --splits 1 \
    --methods valuewalk,avril,bc $BUDGET --workers 2 --no-progress --out acrobot
$VW control sweep --env LunarLander-v3 --demos LunarLander-v3.npz --splits 1 \
    --methods valuewalk,avril,bc $BUDGET --workers 2 --no-progress --out lunarlander
# Budget checks: a few ValueWalk jobs again with a longer budget (summarize.py tabulates them
# next to the sweep's jobs).
$VW control sweep --env Acrobot-v1 --demos Acrobot-v1.npz --trajectories 1,3 --splits 1 \
    --methods valuewalk --chains 2 --warmup 500 --samples 500 --max-tree-depth 8 \
    --no-progress --out acrobot_longer
$VW control sweep --env LunarLander-v3 --demos LunarLander-v3.npz --trajectories 7 --splits 1 \
    --methods valuewalk --chains 2 --warmup 300 --samples 300 --max-tree-depth 7 \
    --no-progress --out lunarlander_longer
