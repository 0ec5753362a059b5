"""The low-rank (FITC) GP prior against the exact one, per environment, at 15 trajectories.

For each environment's 15-trajectory training set of split 0 (the first 15 episodes of
``demos generate --seed 0``) and its preset length-scale, this compares the FITC prior the
model would use above ``EXACT_MAX_POINTS`` with the exact GP on the same points:

* KL(exact || FITC) per point (nats), from the dense exact covariance;
* the mean prior correlation between consecutive steps of an episode, exact and FITC, and the
  share of consecutive pairs that keep less than half of their exact covariance;
* the time of one log density and gradient (jit, one core), exact against FITC: the ratio is
  the price of the exact prior.

Usage: python benchmarks/gp_prior.py [--inducing 500] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import speed  # noqa: E402  (the machine line)

import valuewalk as vw  # noqa: E402
from valuewalk.continuous import gp  # noqa: E402
from valuewalk.continuous.experts import generate_demonstrations, transitions_of  # noqa: E402
from valuewalk.continuous.valuewalk import PRESETS, gp_inputs  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402

ENVIRONMENTS = (("CartPole-v1", 2), ("Acrobot-v1", 3), ("LunarLander-v3", 4))
TRAJECTORIES = 15


def time_gradient(prior, size: int, repeats: int = 20) -> float:
    grad = jax.jit(jax.value_and_grad(lambda r: gp.gp_log_density(prior, r)))
    rewards = jnp.asarray(np.random.default_rng(0).normal(size=size))
    jax.block_until_ready(grad(rewards))
    start = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(grad(rewards))
    return (time.perf_counter() - start) / repeats


def compare(env_id: str, num_actions: int, num_inducing: int) -> dict:
    data = transitions_of(generate_demonstrations(env_id, TRAJECTORIES, seed=0, progress=False))
    model = PRESETS[env_id].model
    points = gp_inputs(data, num_actions)
    size = len(points)
    exact = gp.gp_prior(points, model.lengthscale, model.gp_variance, model.gp_jitter,
                        exact_max_points=size)
    fitc = gp.gp_prior(points, model.lengthscale, model.gp_variance, model.gp_jitter,
                       num_inducing, exact_max_points=0)
    covariance = np.asarray(exact.factor) @ np.asarray(exact.factor).T
    # KL(N(0, K) || N(0, F)) with F^-1 = D^-1 - P^T P (Woodbury, P the projection)
    projection, diagonal = np.asarray(fitc.projection), np.asarray(fitc.diagonal)
    trace = np.sum(np.diag(covariance) / diagonal) - np.sum((projection @ covariance)
                                                            * projection)
    kl = 0.5 * (trace - size + fitc.log_det - exact.log_det)
    low_rank = np.asarray(fitc.low_rank)
    same_episode = data.episode[1:] == data.episode[:-1]
    index = np.flatnonzero(same_episode)
    exact_consecutive = covariance[index, index + 1]
    fitc_consecutive = np.sum(low_rank[index] * low_rank[index + 1], axis=1)
    scale = model.gp_variance + model.gp_jitter
    return {"env": env_id, "points": size, "lengthscale": model.lengthscale,
            "used": "exact" if size <= gp.EXACT_MAX_POINTS else f"FITC, {num_inducing}",
            "kl_per_point": kl / size,
            "exact_correlation": float(np.mean(exact_consecutive) / scale),
            "fitc_correlation": float(np.mean(fitc_consecutive) / scale),
            "kept_under_half": float(np.mean(fitc_consecutive < 0.5 * exact_consecutive)),
            "exact_seconds": time_gradient(exact, size),
            "fitc_seconds": time_gradient(fitc, size)}


def section(rows, args) -> str:
    lines = [
        f"Machine: {speed.machine()}. Command: `python benchmarks/gp_prior.py --inducing "
        f"{args.inducing}`. The {TRAJECTORIES}-trajectory training set of split 0 per "
        f"environment, the preset length-scale, variance 1 and jitter 0.1; the exact prior "
        f"is used up to {gp.EXACT_MAX_POINTS:,} points. Correlations are between the rewards of "
        "consecutive steps of an episode (same action encoding as the model). Gradient: one "
        "log density and gradient of the prior alone, jit, one core.",
        "",
        "| environment | points | length-scale | prior used | KL(exact ‖ FITC) per point | "
        "consecutive correlation, exact | FITC | pairs keeping < half | gradient ms, exact | "
        "FITC | exact / FITC |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['env']} | {row['points']:,} | {row['lengthscale']:g} | {row['used']} | "
            f"{row['kl_per_point']:.4f} | {row['exact_correlation']:.3f} | "
            f"{row['fitc_correlation']:.3f} | {row['kept_under_half']:.0%} | "
            f"{1000 * row['exact_seconds']:.2f} | {1000 * row['fitc_seconds']:.2f} | "
            f"{row['exact_seconds'] / row['fitc_seconds']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inducing", type=int, default=500)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    vw.enable_x64()
    rows = []
    for env_id, num_actions in ENVIRONMENTS:
        rows.append(compare(env_id, num_actions, args.inducing))
        print(rows[-1], flush=True)
    text = section(rows, args)
    print(text)
    if args.out:
        write_section(args.out, "gp prior", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
