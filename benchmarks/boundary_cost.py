"""What one greedy-policy boundary costs refraction: the dense inverse against the banded cache
(issue 41, item 1).

At each boundary the exact target's refraction needs the jump of ``log|det(I - gamma P_pi)|``
when one state's action changes (``delta_fn``) and, when the chain enters the new cell, the
cache of that cell (``update_fn``; :mod:`valuewalk.tabular.jumps`). Per gridworld size, 4
chains (vmapped, as the sampler runs them) each make the same number of random one-state
changes from a random policy, through

* ``dense``: the ``S x S`` inverse by Sherman-Morrison (the cache up to 2026-12-20);
* ``banded (rank R)``: the block LU of a reference matrix and the ``k <= R`` rows changed since
  (Woodbury), rebuilt every ``R`` changes, as a drift rebuilds it.

The table gives microseconds per boundary (the 4 chains together, the rebuilds included), the
ratio to dense, the cache's size per chain, and the largest difference between the two
caches' jumps (rounding level, or the check fails).

Usage: python benchmarks/boundary_cost.py [--sizes 12,24,48] [--changes 256] [--rank 32]
       [--repeats 3] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import jax.numpy as jnp
import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.banded import block_layout
from valuewalk.tabular.bellman import SparseMDP
from valuewalk.tabular.jumps import greedy_log_det_jump

vw.enable_x64()
CHAINS = 4


def changes_fn(jump, rank: int | None):
    """``(policy [S], states [T], actions [T]) -> deltas [T]``: T changes in a row, the cache
    rebuilt every ``rank`` of them (None: never)."""

    def chunk(carry, changes):
        policy, cache = carry
        if rank is not None:
            cache = jump.init_fn(policy)[1]

        def one(carry, change):
            policy, cache = carry
            state, action = change
            delta = jump.delta_fn(cache, policy, state, action)
            cache = jump.update_fn(cache, policy, state, action)
            return (policy.at[state].set(action), cache), delta

        (policy, cache), deltas = jax.lax.scan(one, (policy, cache), changes)
        return (policy, cache), deltas

    def run(policy, states, actions):
        cache = jump.init_fn(policy)[1]
        size = rank or states.shape[0]
        changes = (states.reshape(-1, size), actions.reshape(-1, size))
        return jax.lax.scan(chunk, (policy, cache), changes)[1].reshape(-1)

    return jax.jit(jax.vmap(run))


def cache_bytes(jump, policy) -> int:
    cache = jax.eval_shape(lambda p: jump.init_fn(p)[1], policy)
    return int(sum(np.prod(leaf.shape) * leaf.dtype.itemsize
                   for leaf in jax.tree.leaves(cache)))


def measure(size: int, changes: int, rank: int, repeats: int, seed: int = 0) -> list[dict]:
    mdp, _ = vw.gridworld(size)
    sparse = SparseMDP.from_mdp(mdp)
    indices, probabilities = mdp.successors
    layout = block_layout(indices, probabilities > 0)
    rng = np.random.default_rng(seed)
    policies = jnp.asarray(rng.integers(0, mdp.num_actions, (CHAINS, mdp.num_states)))
    states = jnp.asarray(rng.integers(0, mdp.num_states, (CHAINS, changes)))
    actions = jnp.asarray(rng.integers(0, mdp.num_actions, (CHAINS, changes)))
    variants = {
        "dense": (greedy_log_det_jump(sparse, lambda z: z), None),
        f"banded (rank {rank})": (greedy_log_det_jump(sparse, lambda z: z, layout=layout,
                                                      rank=rank), rank),
    }
    compiled = {name: changes_fn(jump, rank) for name, (jump, rank) in variants.items()}
    deltas = {name: np.asarray(run(policies, states, actions))  # compiles
              for name, run in compiled.items()}
    seconds = {name: [] for name in variants}
    for _ in range(repeats):  # taking turns
        for name, run in compiled.items():
            start = time.perf_counter()
            jax.block_until_ready(run(policies, states, actions))
            seconds[name].append(time.perf_counter() - start)
    rows = []
    for name, (jump, _) in variants.items():
        rows.append({"states": mdp.num_states, "block": layout.block_size, "cache": name,
                     "us_per_boundary": 1e6 * min(seconds[name]) / changes,
                     "cache_mb": cache_bytes(jump, policies[0]) / 2**20,
                     "difference": float(np.max(np.abs(deltas[name] - deltas["dense"])))})
    dense = rows[0]["us_per_boundary"]
    for row in rows:
        row["ratio"] = row["us_per_boundary"] / dense
        assert row["difference"] < 1e-8, row  # the caches must give the same jumps
    return rows


def section(rows, args) -> str:
    lines = [
        f"Machine: {machine()}. Command: `python benchmarks/boundary_cost.py --sizes "
        f"{args.sizes} --changes {args.changes} --rank {args.rank} --repeats {args.repeats}`. "
        f"{CHAINS} chains vmapped, {args.changes} random one-state changes each from a random "
        "policy on the `w x w` gridworld; microseconds per boundary for the 4 chains together "
        "(`delta_fn` and `update_fn`, the banded cache's rebuilds included; best of the "
        "repeats, the variants taking turns); ratio against dense in the same run; cache size "
        "per chain; largest difference of the jumps from dense.",
        "",
        "| states | block | cache | us / boundary | vs dense | cache MB / chain | max difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(f"| {row['states']:,} | {row['block']} | {row['cache']} | "
                     f"{row['us_per_boundary']:,.0f} | {row['ratio']:.3f} | "
                     f"{row['cache_mb']:.2f} | {row['difference']:.1e} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="12,24,48")
    parser.add_argument("--changes", type=int, default=256)
    parser.add_argument("--rank", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    if args.changes % args.rank:
        raise SystemExit("--changes must be a multiple of --rank")
    rows = []
    for size in (int(width) for width in args.sizes.split(",")):
        rows.extend(measure(size, args.changes, args.rank, args.repeats))
        print(section(rows, args), flush=True)
    if args.out:
        write_section(args.out, "boundary cost", section(rows, args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
