#!/usr/bin/env bash
# Issue 10's grid: CartPole, Acrobot and LunarLander x 1/3/7/10/15 trajectories x 5 splits x
# ValueWalk (converged: R-hat <= 1.05 and ESS >= 100 on the rewards, within 45 minutes a job),
# AVRIL, BC and EDM, on the Boltzmann-rational experts' demonstrations.
#
# Resumable: a sweep skips every job whose metrics.json exists, and the splits are added one
# at a time (each sweep ends by rewriting results.csv and the figures), so an interrupted run
# loses at most the job in progress. Usage: experiments/grid/run.sh [ENV ...]
set -euo pipefail
cd "$(dirname "$0")"
VW=${VW:-../../.venv/bin/valuewalk}
VALUEWALK="--sampler mams --chains 4 --warmup 200 --samples 200 --target-ess 100 \
  --max-rhat 1.05 --max-minutes 45"
declare -A DIRECTORY=([CartPole-v1]=cartpole [Acrobot-v1]=acrobot [LunarLander-v3]=lunarlander)
for env in "${@:-Acrobot-v1 CartPole-v1 LunarLander-v3}"; do
  for name in $env; do
    [ -f "$name.npz" ] || $VW demos generate --env "$name" --trajectories 1000 --seed 0 \
                            --out "$name.npz" --no-progress
    for splits in 1 2 3 4 5; do
      $VW control sweep --env "$name" --demos "$name.npz" --splits "$splits" \
          --methods valuewalk,avril,bc,edm $VALUEWALK --no-progress --out "${DIRECTORY[$name]}"
    done
  done
done
