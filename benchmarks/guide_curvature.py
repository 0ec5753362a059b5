"""How curved is the exact target's guide in the chain's coordinates? (issue 11, item 3)

NUTS on the exact target integrates a smooth guide: the density without the Jacobian plus a
smooth surrogate of the log Jacobian (``--surrogate``). The chain is whitened by the Laplace
approximation of the density without the Jacobian, so at the MAP that part has curvature 1 in
every direction, and the rest of the guide's curvature is what the surrogate adds. For each
gridworld and guide this prints the largest and the most negative eigenvalue of the whitened
negative Hessian of the guide at the MAP (by Lanczos on Hessian-vector products; 1 and 1 would
be the smooth part alone) and the spread of the surrogate's logit gaps that sets them
(:func:`valuewalk.tabular.inference.valuewalk.logit_spread`: the Laplace sd of each state's
action-value
gaps, median and 90th percentile over states). It also counts the greedy-action changes
along a leapfrog trajectory, each a jump of the exact log determinant.

Usage: python benchmarks/guide_curvature.py [--sizes 6,12,24,48] [--out benchmarks/RESULTS.md]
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
import scipy.sparse.linalg
from speed import machine

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk import build_target, logit_spread, surrogate_logits_fn
from valuewalk.tabular.mdp.bellman import SparseMDP

vw.enable_x64()

GUIDES = {
    "self-loop beta 2": dict(surrogate="self-loop"),
    "self-loop sharpness 2": dict(surrogate="self-loop", surrogate_sharpness=2.0),
    "self-loop sharpness 10": dict(surrogate="self-loop", surrogate_sharpness=10.0),
    "soft-determinant beta 5": dict(surrogate="soft-determinant"),
    "soft-determinant sharpness 10": dict(surrogate="soft-determinant",
                                           surrogate_sharpness=10.0),
}


def extreme_curvatures(target, dimension: int) -> tuple[float, float]:
    """(largest, most negative) eigenvalue of minus the guide's Hessian at ``z = 0``."""
    gradient = jax.grad(target.guide_logdensity_fn)
    zero = jnp.zeros(dimension)
    product = jax.jit(lambda v: -jax.jvp(gradient, (zero,), (v,))[1])
    operator = scipy.sparse.linalg.LinearOperator(
        (dimension, dimension), matvec=lambda v: np.asarray(product(jnp.asarray(v))),
        dtype=np.float64)
    largest = scipy.sparse.linalg.eigsh(operator, k=1, which="LA", tol=1e-4,
                                        return_eigenvectors=False)[0]
    smallest = scipy.sparse.linalg.eigsh(operator, k=1, which="SA", tol=1e-4,
                                         return_eigenvectors=False)[0]
    return float(largest), float(smallest)


def crossings_along_a_trajectory(target, mdp, step_size: float, steps: int, seed: int = 0
                                 ) -> tuple[float, float]:
    """Leapfrog on the guide from a draw of the Laplace approximation (``z`` and the momentum
    standard normal, unit mass): ``(greedy-action changes per unit of trajectory length,
    summed over states, and the sd of the exact-minus-guide remainder's change per square
    root of length)``, over ``steps`` steps of ``step_size``. The remainder is the log weight
    NUTS puts on each trajectory point beyond the guide's energy."""
    sparse = SparseMDP.from_mdp(mdp)
    logits_fn = surrogate_logits_fn(sparse, vw.tabular.ModelConfig())
    policy = jax.jit(lambda z: jnp.argmax(logits_fn(target.chain_variable_fn(z)), axis=-1))
    gradient = jax.jit(jax.grad(target.guide_logdensity_fn))
    remainder = jax.jit(target.log_correction_fn)
    rng = np.random.default_rng(seed)
    position = jnp.asarray(rng.normal(size=mdp.num_states))
    momentum = jnp.asarray(rng.normal(size=mdp.num_states))
    force, greedy, weight = gradient(position), policy(position), remainder(position)
    changes, increments = [], []
    for _ in range(steps):
        momentum = momentum + 0.5 * step_size * force
        position = position + step_size * momentum
        force = gradient(position)
        momentum = momentum + 0.5 * step_size * force
        new_greedy, new_weight = policy(position), remainder(position)
        changes.append(int(jnp.sum(new_greedy != greedy)))
        increments.append(float(new_weight - weight))
        greedy, weight = new_greedy, new_weight
    return np.mean(changes) / step_size, np.std(increments) / np.sqrt(step_size)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="6,12,24,48")
    parser.add_argument("--guides", default=",".join(GUIDES),
                        help=f"comma-separated, from: {', '.join(GUIDES)}")
    parser.add_argument("--step-size", type=float, default=0.02,
                        help="of the trajectories along which greedy-action changes are counted")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    model = vw.tabular.ModelConfig(rationality=1.0)
    lines = ["| states | guide | whitening | largest curvature | most negative curvature "
             "| logit-gap sd, median | 90th percentile | greedy changes / length "
             "| remainder sd / sqrt(length) | s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for size in (int(width) for width in args.sizes.split(",")):
        mdp, reward = vw.tabular.gridworld(size)
        demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
        for name in args.guides.split(","):
            start = time.perf_counter()
            target = build_target(mdp, demos, model,
                                  vw.tabular.ValueWalkConfig(policy="hard", jacobian=True,
                                                             **GUIDES[name]))
            largest, smallest = extreme_curvatures(target, mdp.num_states)
            spread = logit_spread(surrogate_logits_fn(SparseMDP.from_mdp(mdp), model),
                                  target.chain_variable_fn, (mdp.num_states,),
                                  target.reference_policy)
            crossings, wander = crossings_along_a_trajectory(target, mdp, args.step_size,
                                                             args.steps)
            lines.append(f"| {mdp.num_states} | {name} | {target.whitening} | {largest:.3g} | "
                         f"{smallest:.3g} | {np.median(spread):.1f} | "
                         f"{np.percentile(spread, 90):.1f} | {crossings:.0f} | {wander:.1f} | "
                         f"{time.perf_counter() - start:.0f} |")
            print(lines[-1], flush=True)
    section = (
        "## The exact target's guide: curvature at the MAP and greedy changes along a "
        "trajectory (`python benchmarks/guide_curvature.py`)\n\n"
        f"Machine: {machine()}. Gridworlds with 50 Boltzmann pairs (seed 0), alpha 1, the exact "
        "target; eigenvalues of minus the guide's Hessian in the chain's whitened coordinates "
        "at the MAP (the density without the Jacobian alone gives 1 and 1 there). `beta`: one "
        "inverse temperature for the surrogate's softmax at every state (the default); "
        "`sharpness b`: `--surrogate-sharpness b`, the temperature b / (the state's logit-gap "
        "sd). Along a trajectory (leapfrog on the guide, step size "
        f"{args.step_size:g}, {args.steps} steps, from a draw of the Laplace approximation): "
        "the greedy actions that change, summed over states, per unit of length, and the sd "
        "of the change of the exact-minus-guide remainder (the part of NUTS's weights the "
        "guide does not follow) per square root of length.\n\n" + "\n".join(lines) + "\n")
    if args.out:
        write_section(args.out, "guide curvature", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
