"""The low-rank (FITC) GP prior against the exact one, per environment, at 15 trajectories.

For each environment's 15-trajectory training set of split 0 (the first 15 episodes of
``demos generate --seed 0``) and its preset length-scale, this compares the FITC prior the
model would use above ``EXACT_MAX_POINTS`` with the exact GP on the same points:

* the independent blocks of the exact prior (points with a kernel below 1e-300 between them),
  and its log density in blocks against the dense one;
* KL(exact || FITC) per point (nats), from the dense exact covariance;
* the mean prior correlation between consecutive steps of an episode, exact and FITC, and the
  share of consecutive pairs that keep less than half of their exact covariance;
* the time of one log density and gradient (jit, one core): the exact prior dense and in
  blocks, and FITC; and of the whole ValueWalk target (4 chains vmapped) with the exact prior
  dense, in blocks (where it has more than one) and without it. The ratios are against the
  dense exact prior.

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
from jax.flatten_util import ravel_pytree  # noqa: E402

import valuewalk as vw  # noqa: E402
from valuewalk.continuous import gp  # noqa: E402
from valuewalk.continuous.experts import generate_demonstrations  # noqa: E402
from valuewalk.continuous.presets import PRESETS  # noqa: E402
from valuewalk.continuous.target import ContinuousTarget, gp_inputs  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402

ENVIRONMENTS = (("CartPole-v1", 2), ("Acrobot-v1", 3), ("LunarLander-v3", 4))
TRAJECTORIES = 15


def best_seconds(functions: dict, argument, rounds: int = 5, repeats: int = 10) -> dict:
    """Seconds of one call of each jitted function in ``functions``: the best of ``rounds``
    means over ``repeats`` calls, after one call to compile. The functions take turns round by
    round, so a slow spell of the machine falls on all of them."""
    for function in functions.values():
        jax.block_until_ready(function(argument))
    best = {name: float("inf") for name in functions}
    for _ in range(rounds):
        for name, function in functions.items():
            start = time.perf_counter()
            for _ in range(repeats):
                jax.block_until_ready(function(argument))
            best[name] = min(best[name], (time.perf_counter() - start) / repeats)
    return best


def time_gradients(priors: dict, size: int) -> dict:
    """Seconds of one log density and gradient of each prior in ``priors`` alone."""
    def gradient(prior):
        return jax.jit(jax.value_and_grad(lambda r: gp.gp_log_density(prior, r)))

    return best_seconds({name: gradient(prior) for name, prior in priors.items()},
                        jnp.asarray(np.random.default_rng(0).normal(size=size)))


def time_target_gradients(data, num_actions: int, model, priors: dict,
                          num_chains: int = 4) -> dict:
    """Seconds of one log density and gradient of the whole ValueWalk target with each prior
    in ``priors``, ``num_chains`` chains vmapped, as the sampler calls it."""
    def gradient(prior):
        target = ContinuousTarget(data, num_actions, model)
        target.prior = prior  # the log density reads it when traced
        return jax.jit(jax.vmap(jax.value_and_grad(target.logdensity_fn))), target

    functions = {name: gradient(prior) for name, prior in priors.items()}
    flat, _ = ravel_pytree(next(iter(functions.values()))[1].init_params(jax.random.key(0)))
    return best_seconds({name: function for name, (function, _) in functions.items()},
                        flat + 0.01 * jnp.arange(num_chains)[:, None], rounds=10)


def compare(env_id: str, num_actions: int, num_inducing: int) -> dict:
    data = generate_demonstrations(env_id, TRAJECTORIES, seed=0, progress=False)
    model = PRESETS[env_id].model
    points = gp_inputs(data, num_actions)
    size = len(points)
    arguments = (model.lengthscale, model.gp_variance, model.gp_jitter)
    blocks = gp.independent_blocks(points, model.lengthscale, max_pairs=size**2)
    dense = gp.exact_prior(jnp.asarray(points), [np.arange(size)], *arguments)
    blocked = gp.exact_prior(jnp.asarray(points), blocks, *arguments)
    fitc = gp.gp_prior(points, *arguments, num_inducing, exact_max_points=0)
    used = gp.gp_prior(points, *arguments, num_inducing)
    covariance = np.asarray(dense.factors[0]) @ np.asarray(dense.factors[0]).T
    # KL(N(0, K) || N(0, F)) with F^-1 = D^-1 - P^T P (Woodbury, P the projection)
    projection, diagonal = np.asarray(fitc.projection), np.asarray(fitc.diagonal)
    trace = np.sum(np.diag(covariance) / diagonal) - np.sum((projection @ covariance)
                                                            * projection)
    kl = 0.5 * (trace - size + fitc.log_det - dense.log_det)
    low_rank = np.asarray(fitc.low_rank)
    same_episode = data.episode[1:] == data.episode[:-1]
    index = np.flatnonzero(same_episode)
    exact_consecutive = covariance[index, index + 1]
    fitc_consecutive = np.sum(low_rank[index] * low_rank[index + 1], axis=1)
    scale = model.gp_variance + model.gp_jitter
    rewards = jnp.asarray(np.random.default_rng(1).normal(size=size))
    dense_value = float(gp.gp_log_density(dense, rewards))
    return {"env": env_id, "points": size, "lengthscale": model.lengthscale,
            "used": ("FITC, " + str(num_inducing) if used.low_rank is not None else
                     "exact" + (f", {len(blocks)} blocks" if len(used.factors) > 1 else "")),
            "blocks": len(blocks), "largest_block": max(len(block) for block in blocks),
            "block_share": sum(len(block)**2 for block in blocks) / size**2,
            "blocks_error": abs(float(gp.gp_log_density(blocked, rewards)) - dense_value)
            / abs(dense_value),
            "kl_per_point": kl / size,
            "exact_correlation": float(np.mean(exact_consecutive) / scale),
            "fitc_correlation": float(np.mean(fitc_consecutive) / scale),
            "kept_under_half": float(np.mean(fitc_consecutive < 0.5 * exact_consecutive)),
            **{f"{name}_seconds": seconds for name, seconds in time_gradients(
                {"dense": dense, "blocks": blocked, "fitc": fitc}, size).items()},
            **({} if used.low_rank is not None or len(blocks) == 1 else {
                f"target_{name}_seconds": seconds for name, seconds in time_target_gradients(
                    data, num_actions, model,
                    # no factors: a constant log density, so "no_prior" times the rest
                    {"dense": dense, "blocks": blocked,
                     "no_prior": gp.GaussianProcessPrior((), (), None, None, None, 0.0)}).items()})}


def section(rows, args) -> str:
    lines = [
        f"Machine: {speed.machine()}. Command: `python benchmarks/gp_prior.py --inducing "
        f"{args.inducing}`. The {TRAJECTORIES}-trajectory training set of split 0 per "
        f"environment, the preset length-scale, variance 1 and jitter 0.1. The exact prior "
        f"is factorised in independent blocks (points whose kernel is below 1e-300 between "
        f"them) and used while the blocks' sum of n_b^2 is at most {gp.EXACT_MAX_POINTS:,}^2; "
        "'share of N^2' is that sum over N^2, and the error is |log density in blocks - "
        "dense| / |dense| at one random reward vector. Correlations are between the rewards "
        "of consecutive steps of an episode (same action encoding as the model). Gradient: "
        "one log density and gradient of the prior alone, jit, one core; the ratios are "
        "against the dense exact prior. Target: the whole ValueWalk log density and gradient "
        "(Q-network, likelihood, prior), 4 chains vmapped as the sampler calls it, where the "
        "exact prior has more than one block, and without the prior (the Q-network and the "
        "likelihood alone). Times: the best of 5 (prior) or 10 (target) means over 10 calls, the "
        "variants of a row taking turns.",
        "",
        "| environment | points | length-scale | prior used | blocks (largest) | share of N^2 | "
        "error, blocks vs dense | KL(exact ‖ FITC) per point | consecutive correlation, exact "
        "| FITC | pairs keeping < half | gradient ms, exact dense | exact blocks | FITC | dense / "
        "blocks | dense / FITC | target ms, dense | blocks | dense / blocks | no prior |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['env']} | {row['points']:,} | {row['lengthscale']:g} | {row['used']} | "
            f"{row['blocks']} ({row['largest_block']:,}) | {row['block_share']:.2f} | "
            f"{row['blocks_error']:.1e} | "
            f"{row['kl_per_point']:.4f} | {row['exact_correlation']:.3f} | "
            f"{row['fitc_correlation']:.3f} | {row['kept_under_half']:.0%} | "
            f"{1000 * row['dense_seconds']:.2f} | {1000 * row['blocks_seconds']:.2f} | "
            f"{1000 * row['fitc_seconds']:.2f} | "
            f"{row['dense_seconds'] / row['blocks_seconds']:.1f} | "
            f"{row['dense_seconds'] / row['fitc_seconds']:.1f} | "
            + ("— | — | — | — |" if "target_dense_seconds" not in row else
               f"{1000 * row['target_dense_seconds']:.1f} | "
               f"{1000 * row['target_blocks_seconds']:.1f} | "
               f"{row['target_dense_seconds'] / row['target_blocks_seconds']:.2f} | "
               f"{1000 * row['target_no_prior_seconds']:.1f} |"))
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
