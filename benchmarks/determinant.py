"""Cost of the exact target's log determinant per leapfrog point: dense LU vs block-tridiagonal
elimination vs sparse LU (``make bench``; issue 11).

For each gridworld size a short NUTS run of the exact target (4 chains, ``--warmup`` +
``--samples``, sparse determinant, ``--correction trajectory`` so that every leapfrog point asks
for it: refraction, the default up to 300 states, asks its jump cache instead) records the
greedy policies at which the sampler evaluated ``log|det(I - gamma P_pi)|``, in the order it
asked for them (one batch of 4 chains per
leapfrog point). That sequence is then replayed through

* ``dense``: ``slogdet`` of the dense ``S x S`` matrix in JAX (compiled, the 4 chains vmapped);
* ``banded``: block-tridiagonal elimination in JAX (:mod:`valuewalk.tabular.mdp.banded`, compiled
  and vmapped), what ``--determinant auto`` takes on gridworlds from 100 states on;
* ``sparse LU``: a SuperLU factorisation at every point (``--determinant sparse``).

(Until 2026-12-20 a fourth variant kept sparse factors per chain and updated them by the matrix
determinant lemma; the sampler never used it, and it was removed with the host-side updates of
:mod:`valuewalk.tabular.mdp.determinant`. Refraction's banded cache is measured by
``benchmarks/boundary_cost.py``.)

The table gives microseconds per leapfrog point (4 chains), the ratio to dense, and the
largest difference from the dense value (which must be at rounding level). Dense is replayed
on at most ``--dense-points`` points at the largest sizes (its cost does not depend on the
policy).

Usage: python benchmarks/determinant.py [--sizes 12,24,48] [--warmup 30] [--samples 10]
       [--points 2000] [--dense-points 20] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import jax.numpy as jnp
import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk import target as valuewalk_module
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp import determinant
from valuewalk.tabular.mdp.banded import block_layout
from valuewalk.tabular.mdp.bellman import SparseMDP, log_abs_det_jacobian

vw.enable_x64()


def recorded_policies(mdp, demos, warmup: int, samples: int, seed: int,
                      points: int) -> np.ndarray:
    """int [T, 4, S]: the last ``points`` policy batches a short sparse-determinant NUTS run
    asked for (the warmup adapts on the smooth guide, so they come from its draws)."""
    statistics = determinant.DeterminantStatistics(record=points)
    original = valuewalk_module.policy_log_abs_det_fn
    valuewalk_module.policy_log_abs_det_fn = lambda m: original(m, statistics=statistics)
    try:
        sample_posterior(
            mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
            valuewalk=vw.tabular.ValueWalkConfig(determinant="sparse", correction="trajectory"),
            chains=vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples,
                                  seed=seed, progress=False))
    finally:
        valuewalk_module.policy_log_abs_det_fn = original
    return np.stack([batch for batch in statistics.policies if batch.shape[0] == 4])


def replay(fn, sequence) -> tuple[float, np.ndarray]:
    """(µs per batch, values [T, 4]) of ``fn`` over ``sequence``."""
    fn(sequence[0])
    start = time.perf_counter()
    values = np.stack([np.asarray(fn(batch)) for batch in sequence])
    return (time.perf_counter() - start) / len(sequence) * 1e6, values


def run_one(size: int, warmup: int, samples: int, points: int, dense_points: int,
            seed: int) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 100, 1.0, seed=seed)
    sequence = recorded_policies(mdp, demos, warmup, samples, seed, points)
    sparse_mdp = SparseMDP.from_mdp(mdp)
    dense_fn = jax.jit(jax.vmap(lambda policy: log_abs_det_jacobian(
        sparse_mdp, jax.nn.one_hot(policy, mdp.num_actions, dtype=jnp.float64))))
    dense_sequence = sequence[:dense_points] if size >= 48 else sequence
    dense_us, dense_values = replay(lambda batch: dense_fn(jnp.asarray(batch)), dense_sequence)
    indices, probabilities = mdp.successors
    layout = block_layout(indices, probabilities > 0)
    banded_fn = jax.jit(jax.vmap(lambda policy: log_abs_det_jacobian(
        sparse_mdp, jax.nn.one_hot(policy, mdp.num_actions, dtype=jnp.float64), layout)))
    banded_us, banded_values = replay(lambda batch: banded_fn(jnp.asarray(batch)), sequence)
    fresh = determinant.policy_log_abs_det_fn(mdp)
    fresh_us, fresh_values = replay(lambda batch: fresh(jnp.asarray(batch)), sequence)
    error = max(np.max(np.abs(fresh_values[:len(dense_values)] - dense_values)),
                np.max(np.abs(banded_values - fresh_values)))
    return {"states": size * size, "points": len(sequence), "dense_points": len(dense_values),
            "dense_us": dense_us, "fresh_us": fresh_us,
            "banded_us": banded_us, "block_size": layout.block_size,
            "error": float(error)}


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| states | leapfrog points replayed | dense µs | banded µs (block) | sparse LU µs "
             "| dense / banded | dense / sparse LU | max abs difference |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(
            f"| {row['states']} | {row['points']} (dense: {row['dense_points']}) | "
            f"{row['dense_us']:.0f} | {row['banded_us']:.0f} ({row['block_size']}) | "
            f"{row['fresh_us']:.0f} | "
            f"{row['dense_us'] / row['banded_us']:.2f}x | "
            f"{row['dense_us'] / row['fresh_us']:.2f}x | {row['error']:.1e} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="12,24,48")
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--samples", type=int, default=10)
    parser.add_argument("--points", type=int, default=2000)
    parser.add_argument("--dense-points", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    header = (
        "## Log determinant of the exact target: dense vs banded vs sparse LU\n\n"
        f"Machine: {machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: `python "
        f"benchmarks/determinant.py --sizes {args.sizes} --warmup {args.warmup} --samples "
        f"{args.samples} --points {args.points} --dense-points {args.dense_points}`.\n"
        "Microseconds per leapfrog point for 4 chains, on the greedy policies a short NUTS "
        "run of the exact target (state rewards, alpha = 1, 100 demonstration pairs) asked for, "
        "replayed in order. Dense at 2,304 states is timed on the first --dense-points points "
        "only. The section is rewritten after every row."
    )
    rows = []
    for size in (int(s) for s in args.sizes.split(",")):
        rows.append(run_one(size, args.warmup, args.samples, args.points, args.dense_points,
                            args.seed))
        print(markdown(rows, "").strip().splitlines()[-1], flush=True)
        if args.out:
            write_section(args.out, "determinant", markdown(rows, header))
    print(markdown(rows, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
