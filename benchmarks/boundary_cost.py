"""What one greedy-policy boundary costs refraction: the dense inverse against the banded cache
(issue 41, item 1).

At each boundary the exact target's refraction needs the jump of ``log|det(I - gamma P_pi)|``
when one state's action changes and, when the chain enters the new cell, the cache of that
cell (both from one ``change_fn``; :mod:`valuewalk.tabular.inference.valuewalk.jumps`). Per
gridworld size, 4
chains (vmapped, as the sampler runs them) each make the same number of random one-state
changes from a random policy, through

* ``dense``: the ``S x S`` inverse by Sherman-Morrison (the cache up to 2026-12-20);
* ``banded (rank R)``: the block LU of a reference matrix and the ``k <= R`` rows changed since
  (Woodbury), rebuilt every ``R`` changes, as a drift rebuilds it.

The table gives microseconds per boundary (the 4 chains together, the rebuilds included), the
ratio to dense, the cache's size per chain, and the largest difference between the two
caches' jumps (rounding level, or the check fails).

With ``--sampler-sizes``, a second table: the exact target's refractive leapfrog on those
gridworlds (50 Boltzmann pairs, alpha 1), once with each cache (``--determinant dense`` keeps
the dense inverse, ``banded`` takes the banded cache above 300 states): ``--sampler-steps``
steps of ``--sampler-step-size`` from the sampler's start points, vmapped over 4 chains, in
milliseconds per step.

Usage: python benchmarks/boundary_cost.py [--sizes 12,24,48] [--changes 256] [--rank 32]
       [--repeats 3] [--sampler-sizes 24,48] [--sampler-steps 50]
       [--sampler-step-size 0.0133]
       [--out benchmarks/RESULTS.md]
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
from valuewalk.tabular.inference.valuewalk.jumps import greedy_log_det_jump
from valuewalk.tabular.mdp.banded import block_layout
from valuewalk.tabular.mdp.bellman import SparseMDP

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
            delta, cache = jump.change_fn(cache, policy, state, action)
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
    mdp, _ = vw.tabular.gridworld(size)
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


def sampler_rows(size: int, steps: int, step_size: float, repeats: int) -> list[dict]:
    """Milliseconds per refractive leapfrog step of the exact target, per cache."""
    from blackjax.mcmc import metrics
    from blackjax.mcmc.integrators import IntegratorState

    from valuewalk.core.kernels.refraction import refractive_leapfrog
    from valuewalk.tabular.inference.valuewalk import (
        BANDED_JUMP_MIN_STATES,
        REFRACTION_MAX_STATES,
        build_target,
    )
    from valuewalk.tabular.inference.valuewalk.jumps import BANDED_JUMP_RANK

    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    rng = np.random.default_rng(0)
    rows, compiled = [], {}
    # the dense inverse for the comparison even above the sampler's limit for it (memory only)
    refraction_max_states = max(REFRACTION_MAX_STATES, mdp.num_states)
    for cache, determinant in (("dense", "dense"), (f"banded (rank {BANDED_JUMP_RANK})", "banded")):
        if determinant == "banded" and mdp.num_states <= BANDED_JUMP_MIN_STATES:
            continue  # the sampler keeps the dense inverse there
        target = build_target(mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
                              vw.tabular.ValueWalkConfig(
                                  correction="refraction", determinant=determinant,
                                  refraction_max_states=refraction_max_states))
        shape = target.map_variable.shape
        dimension = int(np.prod(shape))
        leapfrog = refractive_leapfrog(
            lambda position, fn=target.smooth_logdensity_fn, shape=shape: fn(
                position.reshape(shape)),
            target.jump)
        kinetic = metrics.default_metric(jnp.ones(dimension)).kinetic_energy
        one_step = leapfrog.integrator(None, kinetic)
        center = np.asarray(target.position_fn(target.map_variable)).ravel()
        # the sampler's start points (the MAP dispersed by one whitened sd), unit momenta
        positions = jnp.asarray(center[None] + np.random.default_rng(0).normal(
            size=(CHAINS, dimension)))
        momenta = jnp.asarray(rng.normal(size=(CHAINS, dimension)))

        def run(position, momentum, leapfrog=leapfrog, one_step=one_step):
            state = leapfrog.init(position)
            state = IntegratorState(state.position, momentum, state.logdensity,
                                    state.logdensity_grad)
            state = jax.lax.fori_loop(0, steps, lambda _, state: one_step(state, step_size),
                                      state)
            return state.logdensity

        compiled[cache] = jax.jit(jax.vmap(run))
        jax.block_until_ready(compiled[cache](positions, momenta))  # compiles
        rows.append({"states": mdp.num_states, "cache": cache, "inputs": (positions, momenta)})
    seconds = {row["cache"]: [] for row in rows}
    for _ in range(repeats):  # taking turns
        for row in rows:
            start = time.perf_counter()
            jax.block_until_ready(compiled[row["cache"]](*row["inputs"]))
            seconds[row["cache"]].append(time.perf_counter() - start)
    for row in rows:
        del row["inputs"]
        row["ms_per_step"] = 1e3 * min(seconds[row["cache"]]) / steps
        row["ratio"] = row["ms_per_step"] / (1e3 * min(seconds[rows[0]["cache"]]) / steps)
    return rows


def sampler_section(rows, args) -> str:
    lines = [
        "",
        f"The exact target's refractive leapfrog (50 Boltzmann pairs on the `w x w` gridworld, "
        f"alpha 1): {args.sampler_steps} steps of size {args.sampler_step_size:g} from the "
        "sampler's 4 start points (the MAP dispersed by one whitened sd) with unit momenta, "
        "compiled and vmapped as NUTS runs them; milliseconds per step of the 4 chains (best "
        "of the repeats, the caches taking turns), against the dense inverse in the same run.",
        "",
        "| states | cache | ms / leapfrog step | vs dense |",
        "|---|---|---|---|",
    ]
    for row in rows:
        lines.append(f"| {row['states']:,} | {row['cache']} | {row['ms_per_step']:.1f} | "
                     f"{row['ratio']:.2f} |")
    return "\n".join(lines)


def section(rows, args) -> str:
    lines = [
        f"Machine: {machine()}. Command: `python benchmarks/boundary_cost.py --sizes "
        f"{args.sizes} --changes {args.changes} --rank {args.rank} --repeats {args.repeats}"
        + (f" --sampler-sizes {args.sampler_sizes} --sampler-steps {args.sampler_steps} "
           f"--sampler-step-size {args.sampler_step_size:g}" if args.sampler_sizes else "")
        + "`. "
        f"{CHAINS} chains vmapped, {args.changes} random one-state changes each from a random "
        "policy on the `w x w` gridworld; microseconds per boundary for the 4 chains together "
        "(`change_fn`, the banded cache's rebuilds included; best of the "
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
    parser.add_argument("--sampler-sizes", default="",
                        help="grid widths for the sampler table (none by default)")
    parser.add_argument("--sampler-steps", type=int, default=50)
    parser.add_argument("--sampler-step-size", type=float, default=0.0133,
                        help="the step size NUTS adapted at 576 states (RESULTS, 'scaling')")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    if args.changes % args.rank:
        raise SystemExit("--changes must be a multiple of --rank")
    rows, text = [], ""
    for size in (int(width) for width in args.sizes.split(",") if width):
        rows.extend(measure(size, args.changes, args.rank, args.repeats))
        text = section(rows, args)
        print(text, flush=True)
    sampled = []
    for size in (int(width) for width in args.sampler_sizes.split(",") if width):
        sampled.extend(sampler_rows(size, args.sampler_steps, args.sampler_step_size,
                                    args.repeats))
        print(sampler_section(sampled, args), flush=True)
    if sampled:
        text += "\n" + sampler_section(sampled, args)
    if args.out:
        write_section(args.out, "boundary cost", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
