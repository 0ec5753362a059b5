"""Elliptical slice sampling of the exact reward posterior
(``valuewalk.tabular.inference.elliptical``)
against the exact value-space sampler (ValueWalk, hard policy with the Jacobian, the default),
on the paper's gridworlds, taking turns in one process (issue 56's first move measured).

Each row: 4 chains, WARMUP discarded draws (ValueWalk: its warmup) and DRAWS kept, seed 0,
the gridworld of SIZE x SIZE states with 50 Boltzmann pairs (alpha 1), the prior normal with
sd 10; seconds of the whole call (compiling included), max R-hat and min bulk ESS on the
rewards, converged at R-hat <= 1.01 and ESS >= 400, seconds per effective sample (an upper
bound where not converged), likelihood evaluations a draw (elliptical slice) or leapfrog steps
a draw (NUTS), and the s / ESS ratio to ValueWalk's row of the same size. Writes the section
"elliptical slice" of RESULTS.md.

``elliptical:fitted`` is the best case for the move: its reference Gaussian has the mean and
covariance of the converged valuewalk row's reward draws (that row runs first), so what it
measures is how far the exact posterior is from any Gaussian the ellipses could be drawn from,
not how good a reference a fit could find (issue 56, the second move).

    python benchmarks/elliptical_slice.py --sizes 3,12 --warmup 200 --draws 1000
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from speed import machine  # noqa: E402

import valuewalk as vw  # noqa: E402
from valuewalk.core.diagnostics import rhat_and_ess  # noqa: E402
from valuewalk.tabular.inference.elliptical import EllipticalSliceConfig, sample_elliptical_slice  # noqa: E402
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior

vw.enable_x64()
HERE = os.path.dirname(os.path.abspath(__file__))
TARGET_ESS, MAX_RHAT = 400.0, 1.01


def fitted_reference(data, inflation: float = 1.0):
    """``(mean, factor)``: the Gaussian of the reward draws in ``data`` (pooled over chains),
    its sd times ``inflation``."""
    rewards = np.asarray(data.posterior["reward"])
    rewards = rewards.reshape(-1, int(np.prod(rewards.shape[2:])))
    covariance = np.cov(rewards.T) * inflation ** 2
    return rewards.mean(axis=0), np.linalg.cholesky(
        covariance + 1e-9 * np.trace(covariance) / len(covariance) * np.eye(len(covariance)))


def one_row(size: int, method: str, warmup: int, draws: int, exact_draws=None) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    chains = vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=draws, seed=0,
                            progress=False)
    start = time.perf_counter()
    if method == "valuewalk":
        data = sample_posterior(mdp, demos, model, chains=chains)
        per_draw = float(data.sample_stats["n_steps"].mean())
    else:
        reference = method.split(":")[1]
        if reference == "fitted" and exact_draws is None:
            raise SystemExit("elliptical:fitted needs the valuewalk row of its size first")
        data = sample_elliptical_slice(
            mdp, demos, model, chains,
            EllipticalSliceConfig(reference="prior" if reference == "fitted" else reference),
            reference_gaussian=fitted_reference(exact_draws) if reference == "fitted" else None)
        per_draw = float(data.sample_stats["evaluations"].mean())
    seconds = time.perf_counter() - start
    rhat, ess = rhat_and_ess(data)
    return {"states": mdp.num_states, "method": method, "seconds": seconds, "rhat": rhat,
            "ess": ess, "per_draw": per_draw, "data": data,
            "converged": bool(rhat <= MAX_RHAT and ess >= TARGET_ESS)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,12")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--methods",
                        default="valuewalk,elliptical:laplace,elliptical:prior,elliptical:fitted")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    lines = [f"Machine: {machine()}. `python benchmarks/elliptical_slice.py --sizes {args.sizes} "
             f"--warmup {args.warmup} --draws {args.draws}`: the paper's gridworld, 50 Boltzmann "
             f"pairs (alpha 1), prior N(0, 10^2), 4 chains x ({args.warmup} + {args.draws}), "
             "seed 0, whole call (compiling included); converged: R-hat <= 1.01 and bulk ESS "
             ">= 400 on the rewards (where not, s / ESS is a bound). Per draw: leapfrog steps "
             "(ValueWalk, NUTS) or likelihood evaluations (elliptical slice, one Q* solve "
             "each). elliptical:laplace draws its ellipses from the Laplace fit at the MAP's "
             "reward (sd x 1.5), elliptical:prior from the prior, elliptical:fitted from the "
             "Gaussian of the valuewalk row's converged reward draws (their mean and "
             "covariance: the best Gaussian reference one can have; its seconds leave out "
             "that row's).",
             "",
             "| states | method | s | max R-hat | min ESS | converged | s / ESS | per draw "
             "| s / ESS ratio to ValueWalk |", "|---|---|---|---|---|---|---|---|---|"]
    for size in (int(s) for s in args.sizes.split(",")):
        rows = []
        for method in args.methods.split(","):
            exact = next((r["data"] for r in rows if r["method"] == "valuewalk"), None)
            row = one_row(size, method, args.warmup, args.draws, exact)
            print({k: v for k, v in row.items() if k != "data"}, flush=True)
            rows.append(row)
        base = next((r for r in rows if r["method"] == "valuewalk"), None)
        for row in rows:
            per_ess = row["seconds"] / max(row["ess"], 1e-9)
            ratio = ("1 (baseline)" if row is base else "" if base is None else
                     f"{per_ess / (base['seconds'] / base['ess']):.0f}")
            lines.append(f"| {row['states']} | {row['method']} | {row['seconds']:.1f} | "
                         f"{row['rhat']:.3f} | {row['ess']:.0f} | "
                         f"{'yes' if row['converged'] else 'NOT CONVERGED'} | "
                         f"{per_ess:.3g} | {row['per_draw']:.1f} | {ratio} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        from valuewalk.core.sections import write_section

        write_section(args.out, "elliptical slice", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
