"""Continuous ValueWalk speed on CartPole (``make bench``): gradient cost, leapfrog steps per
draw, seconds per effective sample, and the time the paper's budget would take.

Every ratio is measured in this one process:

* gradient cost of the library's fused target (Q evaluated once per distinct state, the first
  layer split into state and action parts) against the plain formula of the same density (Q
  evaluated at the observations for the likelihood and again at observations and successors
  for the rewards, ``rewards_at_pairs``), 2 chains vmapped;
* NUTS with the previous model settings (raw network inputs, weight prior sd 3) against the
  defaults (standardised inputs, sd 1), on one trajectory, same budget and seed.

Usage: python benchmarks/continuous_speed.py [--warmup 100] [--samples 100]
       [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import speed  # noqa: E402  (the machine line)

import valuewalk as vw  # noqa: E402
from valuewalk.continuous.experts import generate_demonstrations  # noqa: E402
from valuewalk.continuous.gp import gp_log_density, rbf_kernel  # noqa: E402
from valuewalk.continuous.presets import PRESETS  # noqa: E402
from valuewalk.continuous.target import ContinuousTarget, gp_inputs  # noqa: E402
from valuewalk.continuous.valuewalk import sample_continuous  # noqa: E402
from valuewalk.core.diagnostics import min_bulk_ess  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402
from valuewalk.data.transitions import Transitions, training_and_test  # noqa: E402

vw.enable_x64()
PAPER_DRAWS = 2000 + 5000  # the paper's CartPole budget per chain
CHAINS = 2


def rewards_at_pairs(q_values_fn, params, data, discount):
    """``[N]``: ``Q(s_n, a_n) - gamma (1 - terminated_n) max_a' Q(s'_n, a')``, Q evaluated at
    the observations and at the next observations separately."""
    q_now = q_values_fn(params, jnp.asarray(data.observations))
    q_next = q_values_fn(params, jnp.asarray(data.next_observations))
    taken = jnp.take_along_axis(q_now, jnp.asarray(data.actions)[:, None], axis=1)[:, 0]
    continuation = discount * (1.0 - jnp.asarray(data.terminated, dtype=jnp.float64))
    return taken - continuation * q_next.max(axis=1)


def plain_logdensity(target: ContinuousTarget):
    """The same density written directly: Q at the observations, then rewards_at_pairs."""
    data, config = target.data, target.config
    observations, actions = jnp.asarray(data.observations), jnp.asarray(data.actions)

    def logdensity(flat):
        params = target.unravel(flat)
        logits = config.rationality * target.q_values_fn(params, observations)
        log_likelihood = jnp.sum(jnp.take_along_axis(jax.nn.log_softmax(logits),
                                                     actions[:, None], axis=1))
        rewards = rewards_at_pairs(target.q_values_fn, params, data, config.discount)
        prior = -0.5 * jnp.sum((flat / config.weight_prior_std) ** 2)
        return log_likelihood + gp_log_density(target.prior, rewards) + prior

    return logdensity


def gradient_ms(logdensity, positions, repeats: int = 50) -> float:
    """Milliseconds per gradient per chain, ``positions [C, P]`` vmapped."""
    grad = jax.jit(jax.vmap(jax.grad(logdensity)))
    jax.block_until_ready(grad(positions))
    start = time.perf_counter()
    for _ in range(repeats):
        result = grad(positions)
    jax.block_until_ready(result)
    return (time.perf_counter() - start) / repeats / positions.shape[0] * 1e3


def nuts_row(name, data, config, warmup, samples, depth, seed=0) -> dict:
    """One ``sample_continuous`` run; its wall time and ESS as the library reports them."""
    posterior, _ = sample_continuous(
        data, 2, config, vw.ChainConfig(num_chains=CHAINS, num_warmup=warmup,
                                        num_samples=samples, seed=seed, progress=False),
        vw.NUTSConfig(max_tree_depth=depth))
    attrs, stats = posterior.posterior.attrs, posterior.sample_stats
    ess = min_bulk_ess(posterior)
    per_draw = attrs["draw_time"] / samples  # all chains together
    return {"run": name, "pairs": len(data), "depth": depth,
            "steps": float(stats["n_steps"].mean()), "step_size": float(stats["step_size"].mean()),
            "seconds": attrs["sampling_time"], "ess": ess,
            "s_per_ess": attrs["sampling_time"] / max(ess, 1e-9), "s_per_draw": per_draw,
            "paper_budget_h": per_draw * PAPER_DRAWS / 3600}


def kernel_eigenvalues_above(data: Transitions, lengthscale: float, thresholds=(0.1, 0.01),
                             subsample: int = 2000) -> list[int]:
    """How many eigenvalues of the GP kernel on ``data``'s pairs exceed each threshold,
    estimated on an evenly spaced subsample (eigenvalues scaled by N / subsample): the rank a
    low-rank prior needs."""
    points = gp_inputs(data, 2)
    points = points[np.linspace(0, len(points) - 1, min(subsample, len(points))).astype(int)]
    kernel = np.asarray(rbf_kernel(jnp.asarray(points), jnp.asarray(points), lengthscale))
    eigenvalues = np.linalg.eigvalsh(kernel) * len(data) / len(points)
    return [int((eigenvalues > threshold).sum()) for threshold in thresholds]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    data = generate_demonstrations("CartPole-v1", 175, seed=0, progress=False)
    model = PRESETS["CartPole-v1"].model
    previous = dataclasses.replace(model, standardize_inputs=False, weight_prior_std=3.0)
    gradient_rows, nuts_rows = [], []
    for trajectories in (1, 15):
        train, _ = training_and_test(data, trajectories, 0)
        target = ContinuousTarget(train, 2, model)
        positions = jnp.asarray(target.map_fits(CHAINS, 0))
        plain = gradient_ms(plain_logdensity(target), positions)
        fused = gradient_ms(target.logdensity_fn, positions)
        gradient_rows.append((trajectories, len(train), plain, fused))
        print(f"gradient, {trajectories} trajectories: plain {plain:.3f} ms, fused "
              f"{fused:.3f} ms", flush=True)
    train, _ = training_and_test(data, 1, 0)
    for name, config in (("raw inputs, weight sd 3 (previous)", previous),
                         ("standardised inputs, weight sd 1 (default)", model)):
        nuts_rows.append(nuts_row(name, train, config, args.warmup, args.samples, 10))
        print(nuts_rows[-1], flush=True)
    train, _ = training_and_test(data, 15, 0)
    nuts_rows.append(nuts_row("default, sweep budget", train, model, args.warmup,
                              args.samples, 6))
    print(nuts_rows[-1], flush=True)
    rank = kernel_eigenvalues_above(train, model.lengthscale)
    text = section(gradient_rows, nuts_rows, rank, args)
    print(text)
    if args.out:
        write_section(args.out, "continuous speed", text)
    return 0


def section(gradient_rows, nuts_rows, rank, args) -> str:
    lines = [
        "## Continuous ValueWalk on CartPole: gradient cost, leapfrog steps, s / ESS\n",
        f"Machine: {speed.machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: "
        f"`python benchmarks/continuous_speed.py --warmup {args.warmup} --samples "
        f"{args.samples}`. Q-network [8] tanh, {CHAINS} chains vmapped, demonstrations from "
        "`generate_demonstrations('CartPole-v1', 175, seed=0)` (split 0).\n",
        "| trajectories | pairs | plain gradient (ms / chain) | fused gradient (ms / chain) "
        "| speed-up |",
        "|---|---|---|---|---|",
    ]
    for trajectories, pairs, plain, fused in gradient_rows:
        lines.append(f"| {trajectories} | {pairs} | {plain:.3f} | {fused:.3f} | "
                     f"{plain / fused:.2f}x |")
    lines += [
        "",
        f"NUTS, {args.warmup} warmup + {args.samples} draws per chain. s / ESS: wall seconds "
        "(MAP start, warmup, draws) over the minimum bulk ESS of the rewards at 200 points. "
        "Paper budget: the measured seconds per draw times 7,000 draws (2000 warmup + 5000).\n",
        "| run | pairs | max depth | leapfrog / draw | step size | wall s | min ESS | s / ESS "
        "| paper budget (h) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in nuts_rows:
        lines.append(f"| {row['run']} | {row['pairs']} | {row['depth']} | {row['steps']:.0f} | "
                     f"{row['step_size']:.3g} | {row['seconds']:.0f} | {row['ess']:.1f} | "
                     f"{row['s_per_ess']:.2f} | {row['paper_budget_h']:.2f} |")
    inducing = PRESETS["CartPole-v1"].model.num_inducing
    lines += ["", f"GP kernel on the 15-trajectory pairs (length-scale 0.2): {rank[0]} "
              f"eigenvalues above the jitter 0.1 and {rank[1]} above 0.01 (estimated on 2,000 "
              f"evenly spaced pairs), against the low-rank prior's {inducing} inducing points."]
    first, second = nuts_rows[0], nuts_rows[1]
    lines += ["", f"Ratios in this run: leapfrog steps per draw, previous / default: "
              f"{first['steps'] / second['steps']:.2f}x; s / ESS, previous / default: "
              f"{first['s_per_ess'] / second['s_per_ess']:.2f}x.\n"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
