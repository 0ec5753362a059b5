"""What sets the step size of continuous ValueWalk (issue 40, item 2): the curvature of each term.

For CartPole and LunarLander with 15 trajectories of split 0 (the grid's demonstrations), the
``mlp`` model (the paper's network) at two independent MAP fits and at two points along a short
NUTS chain started from the first: the largest and smallest eigenvalues of the negative Hessian
of each term of the log density separately, the Boltzmann likelihood, the GP prior on the
rewards and the weight prior, by Lanczos on Hessian-vector products (SciPy's ``eigsh``). Then
the ``features`` model the same way, in its whitened coordinates (the Laplace factor at its
MAP), where the whole negative Hessian is the identity at the MAP: how far it moves from that
along a chain says how well one fixed metric serves.

A leapfrog step of size ``eps`` is stable for ``eps < 2 / sqrt(lambda_max)`` of the whole
negative Hessian in the sampler's coordinates (after the mass matrix), and the trajectory
length needed grows with ``sqrt(lambda_max / lambda_min)``.

Usage: python benchmarks/continuous_curvature.py [--envs CartPole-v1,LunarLander-v3]
       [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh
from speed import machine

import valuewalk as vw
from valuewalk.continuous.presets import PRESETS
from valuewalk.continuous.target import ContinuousTarget
from valuewalk.continuous.valuewalk import sample_continuous
from valuewalk.continuous.whitening import laplace_whitening
from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.sections import write_section
from valuewalk.data.transitions import training_and_test

vw.enable_x64()
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ACTIONS = {"CartPole-v1": 2, "Acrobot-v1": 3, "LunarLander-v3": 4}


def extreme_eigenvalues(function, point) -> tuple[float, float]:
    """``(largest, smallest)`` eigenvalue of ``-hess function`` at ``point [P]``: Lanczos
    (ARPACK) for the largest of ``-H``, then for the largest of ``lambda_max I + H`` (the
    smallest end, found from the top as well, where Lanczos converges)."""
    point = jnp.asarray(point)
    hvp = jax.jit(lambda v: -jax.jvp(jax.grad(function), (point,), (v,))[1])
    size = point.size

    def top(matvec) -> float:
        operator = LinearOperator((size, size), matvec=matvec, dtype=np.float64)
        try:
            return float(eigsh(operator, k=1, which="LA", return_eigenvectors=False,
                               tol=1e-3, maxiter=3000)[0])
        except ArpackNoConvergence as failure:  # the best Ritz value it had
            return float(np.max(failure.eigenvalues)) if failure.eigenvalues.size else np.nan

    largest = top(lambda v: np.asarray(hvp(jnp.asarray(v))))
    shift = abs(largest) + 1e-12
    smallest = shift - top(lambda v: shift * v - np.asarray(hvp(jnp.asarray(v))))
    return largest, float(smallest)


def term_rows(target, points: dict, transform=None) -> list[tuple]:
    rows = []
    for label, point in points.items():
        for term in ("boltzmann", "gp", "weight_prior", "all"):
            def function(flat, term=term):
                theta = flat if transform is None else transform(flat)
                if term == "all":
                    return target.logdensity_fn(theta)
                return target.log_density_terms(theta)[term]
            rows.append((label, term, *extreme_eigenvalues(function, point)))
            print(rows[-1], flush=True)
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="CartPole-v1,LunarLander-v3")
    parser.add_argument("--work", default=os.path.join(ROOT, "out", "continuous_models"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    from continuous_models import demonstrations

    from valuewalk.data.transitions import load_transitions

    os.makedirs(args.work, exist_ok=True)
    lines = [
        "Issue 40, item 2 (`python benchmarks/continuous_curvature.py`): extreme eigenvalues "
        "of the negative Hessian of each term of the log density (Lanczos on Hessian-vector "
        "products), 15 trajectories of split 0. `mlp`: in the weights, at two MAP fits and "
        "at draws 10 and 20 of one NUTS chain (tree depth at most 8, 30 warmup iterations) "
        "from MAP 0. `features` (256 per action, the length-scale by the held-out rule): in "
        "the whitened coordinates of its Laplace "
        "factor, at the MAP and at draws 10 and 20 of one NUTS chain (30 warmup iterations).",
        ""]
    for env_id in args.envs.split(","):
        data = load_transitions(demonstrations(env_id, args.work), env_id)
        train, _ = training_and_test(data, 15, 0)
        model = PRESETS[env_id].model
        target = ContinuousTarget(train, ACTIONS[env_id], model)
        fits = target.map_fits(2, 0)
        chains = ChainConfig(num_chains=1, num_warmup=30, num_samples=20, seed=0,
                             progress=False)
        _, run = sample_continuous(train, ACTIONS[env_id], model, chains,
                                   NUTSConfig(max_tree_depth=8))
        points = {"MAP 0": fits[0], "MAP 1": fits[1], "chain draw 10": run.theta[0, 9],
                  "chain draw 20": run.theta[0, 19]}
        rows = term_rows(target, points)
        features = dataclasses.replace(model, q_model="features")
        linear = ContinuousTarget(train, ACTIONS[env_id], features)
        mode = linear.map_fits(1, 0)[0]
        whitening = laplace_whitening(linear.logdensity_fn, mode, 1.0)
        _, linear_run = sample_continuous(train, ACTIONS[env_id], features, chains)
        to_z = np.linalg.solve(whitening.factor, (linear_run.theta[0] - mode).T).T
        linear_rows = term_rows(linear, {"MAP": np.zeros(mode.size),
                                         "chain draw 10": to_z[9], "chain draw 20": to_z[19]},
                                transform=whitening.position)
        lines += [f"### {env_id}, 15 trajectories ({len(train)} pairs)", "",
                  "| model | point | term | largest | smallest |", "|---|---|---|---|---|"]
        lines += [f"| mlp | {p} | {t} | {hi:.4g} | {lo:.4g} |" for p, t, hi, lo in rows]
        lines += [f"| features (whitened) | {p} | {t} | {hi:.4g} | {lo:.4g} |"
                  for p, t, hi, lo in linear_rows]
        lines.append("")
    lines.append(f"Machine: {machine()}.")
    text = "\n".join(lines)
    print(text)
    write_section(args.out, "continuous curvature", text)


if __name__ == "__main__":
    main()
