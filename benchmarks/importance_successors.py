"""The reward error of the successor estimators against K (issue 40, item 1).

On SafeNavigation (``valuewalk navigation``'s task, whose transition density is known), the
rewards of one fixed Q-network (the MAP fit of the empirical target on 3 expert trajectories)
at every evaluation point, ``R_m = Q(s_m, a_m) - gamma E[V(s')]``, with ``E[V(s')]`` estimated
from K successors a point by: the simulator (draws from the dynamics), self-normalised
importance sampling (``importance``, the default) and the paper's unnormalised weights
(``importance-unnormalised``). Reference: the simulator with 2,048 successors a point. The
table gives the RMS error over points and 5 seeds, and the 5-95% range over points of the
effective discount ``gamma mean_k w_mk`` of the unnormalised weights.

Usage: python benchmarks/importance_successors.py [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax.numpy as jnp
import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.continuous import navigation
from valuewalk.continuous.box_actions import ActionBox
from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.experts import generate_demonstrations
from valuewalk.continuous.successors import successor_set
from valuewalk.continuous.target import ContinuousTarget
from valuewalk.core.sections import write_section

vw.enable_x64()
HERE = os.path.dirname(os.path.abspath(__file__))
COUNTS = (1, 4, 16, 64)
KINDS = ("simulator", "importance", "importance-unnormalised")
SEEDS = 5


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    data = generate_demonstrations(navigation.ENV_ID, 3, seed=0, progress=False)
    config = ContinuousConfig(hidden_sizes=(16,), rationality=5.0, lengthscale=1.0)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 256, 64)
    empirical = ContinuousTarget(data, box, config)
    theta = jnp.asarray(empirical.map_fits(1, 0)[0])
    values = np.asarray(empirical.q_on_set(empirical.unravel(theta),
                                           jnp.asarray(data.next_observations),
                                           jnp.asarray(empirical.action_set[:64]))).max(-1)

    def rewards(kind, count, seed):
        successors = successor_set(kind, navigation.ENV_ID, data, None, count, seed)
        target = ContinuousTarget(data, box, config, successors, q_model=empirical.q_model)
        return np.asarray(target.reward_fn(theta)), successors

    reference, _ = rewards("simulator", 2048, 100)
    rows = []
    for count in COUNTS:
        errors = {kind: [] for kind in KINDS}
        for seed in range(SEEDS):
            for kind in KINDS:
                estimate, successors = rewards(kind, count, seed)
                errors[kind].append(estimate - reference)
                if kind == "importance-unnormalised" and seed == 0:
                    discount = 0.95 * successors.weights.mean(axis=1)
        rms = {kind: float(np.sqrt(np.mean(np.square(errors[kind])))) for kind in KINDS}
        low, high = np.quantile(discount, [0.05, 0.95])
        rows.append((count, rms, low, high, float(np.mean(discount > 1))))
        print(count, rms, low, high, flush=True)
    lines = [
        "Issue 40, item 1 (`python benchmarks/importance_successors.py`): SafeNavigation, 3 "
        f"expert trajectories ({len(data)} evaluation points), the rewards of the MAP network "
        "(16 tanh units) at the points with K successors a point, against the simulator with "
        f"2,048; |V(s')| at the recorded successors: median {np.median(np.abs(values)):.1f}, "
        f"max {np.abs(values).max():.1f}. RMS reward error over points and {SEEDS} seeds; "
        "effective discount `gamma mean_k w` of the unnormalised weights over points (seed 0).",
        "", "| K | simulator | importance (self-normalised, default) | importance-unnormalised "
        "(the paper's) | unnormalised gamma mean w, 5-95% | share above 1 |",
        "|---|---|---|---|---|---|"]
    for count, rms, low, high, above in rows:
        lines.append(f"| {count} | {rms['simulator']:.3f} | {rms['importance']:.3f} | "
                     f"{rms['importance-unnormalised']:.3f} | {low:.2f}-{high:.2f} | "
                     f"{above:.0%} |")
    lines += ["", f"Machine: {machine()}."]
    text = "\n".join(lines)
    print(text)
    write_section(args.out, "importance successors", text)


if __name__ == "__main__":
    main()
