#!/usr/bin/env bash
# Issue 10's grid: CartPole, Acrobot and LunarLander x 1/3/7/10/15 trajectories x 5 splits x
# ValueWalk (converged: R-hat <= 1.05 and ESS >= 100 on the rewards, within 45 minutes a job),
# AVRIL, BC and EDM, on the Boltzmann-rational experts' demonstrations.
#
# Resumable: a sweep skips every job whose metrics.json exists and ends by rewriting
# results.csv and the figures, so an interrupted run loses at most the job in progress.
#   experiments/grid/run.sh baselines [ENV ...]   AVRIL, BC and EDM, all 5 splits (minutes a job)
#   experiments/grid/run.sh valuewalk [ENV ...]   ValueWalk, one split after another (up to
#                                                 45 minutes a job)
#   experiments/grid/run.sh default [ENV ...]     ValueWalk with the default Q-model of each
#                                                 environment's preset (issue 40: last-layer on
#                                                 CartPole and Acrobot, features on LunarLander),
#                                                 NUTS, the default budget (warmup 300, at least
#                                                 200 draws, on to R-hat <= 1.01 and ESS >= 400),
#                                                 at most 30 minutes a job, into ENV/default/
# Both parts may run at once (one per core); ENV defaults to all three.
set -euo pipefail
cd "$(dirname "$0")"
VW=${VW:-../../.venv/bin/valuewalk}
PART=${1:?usage: run.sh baselines|valuewalk|default [ENV ...]}
shift
ENVS=${*:-Acrobot-v1 CartPole-v1 LunarLander-v3}
VALUEWALK="--chains 4 --samples 200 --target-ess 100 --max-rhat 1.05 --max-minutes 45"
declare -A DIRECTORY=([CartPole-v1]=cartpole [Acrobot-v1]=acrobot [LunarLander-v3]=lunarlander)
# the faster sampler per environment in benchmarks/RESULTS.md ("continuous samplers")
declare -A SAMPLER=([CartPole-v1]=mams [Acrobot-v1]=mams [LunarLander-v3]=nuts)
# 300 tuning steps for MAMS: until 2026-12-16 its --warmup 200 ran 1.5x the steps asked for
# (300), so the jobs made before and after tune alike (BlackJAX tuner num_steps 1000)
declare -A WARMUP=([CartPole-v1]=300 [Acrobot-v1]=300 [LunarLander-v3]=200)
for env in $ENVS; do
  [ -f "$env.npz" ] || $VW demos generate --env "$env" --trajectories 1000 --seed 0 \
                          --out "$env.npz" --no-progress
  if [ "$PART" = default ]; then
    for splits in 1 2 3 4 5; do
      $VW control sweep --env "$env" --demos "$env.npz" --splits "$splits" \
          --methods valuewalk --chains 4 --max-minutes 30 --no-progress \
          --out "${DIRECTORY[$env]}/default"
    done
  elif [ "$PART" = baselines ]; then
    $VW control sweep --env "$env" --demos "$env.npz" --splits 5 --methods avril,bc,edm \
        --no-progress --out "${DIRECTORY[$env]}"
  else
    for splits in 1 2 3 4 5; do
      $VW control sweep --env "$env" --demos "$env.npz" --splits "$splits" \
          --methods valuewalk --sampler "${SAMPLER[$env]}" --warmup "${WARMUP[$env]}" $VALUEWALK \
          --no-progress \
          --out "${DIRECTORY[$env]}"
    done
  fi
done
