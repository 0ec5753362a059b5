"""Speed of tabular ValueWalk when the dynamics are unknown (``make bench``).

On the paper's gridworlds (9, 36, 144 states, exact target, state rewards, alpha = 1), with
demonstrations from the Boltzmann expert that carry their next states, each transition mode is
run in the same script: ``known`` (the baseline), ``empirical`` and ``bayesian`` (support: the
MDP's non-zeros, or every state). The table gives the wall seconds of the whole run (MAP,
whitening, compilation, warmup, sampling), min bulk ESS and max R-hat of the rewards, seconds
per effective sample and its ratio to the known-dynamics row, and leapfrog steps per draw.

Usage: python benchmarks/dynamics_speed.py [--sizes 3,6,12] [--warmup 1000] [--samples 1000]
       [--modes known,empirical,bayesian-mdp,bayesian-all] [--all-support-sizes 3]
       [--pairs 100] [--out ...]

``bayesian-all`` (support: every state, S A (S - 1) free probabilities) runs only at the
``--all-support-sizes``: at 36 states (6,300 dimensions) it had not finished within 15 minutes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.core.diagnostics import max_rhat, min_bulk_ess
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp import MDPStructure
from valuewalk.tabular.mdp.dynamics import DynamicsConfig

vw.enable_x64()

MODES = {
    "known": DynamicsConfig(),
    "empirical": DynamicsConfig(transitions="empirical", support="mdp"),
    "bayesian-mdp": DynamicsConfig(transitions="bayesian", support="mdp"),
    "bayesian-all": DynamicsConfig(transitions="bayesian", support="all"),
}


def run_one(size: int, mode: str, pairs: int, warmup: int, samples: int, seed: int,
            max_minutes: float | None = None) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, pairs, 1.0, seed=seed)
    dynamics = MODES[mode]
    model_input = mdp if dynamics.is_known else MDPStructure.from_mdp(mdp)
    chains = vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=seed,
                            progress=False, max_minutes=max_minutes)
    start = time.perf_counter()
    data = sample_posterior(model_input, demos, vw.tabular.ModelConfig(rationality=1.0),
                                       chains=chains, dynamics=dynamics)
    wall = time.perf_counter() - start
    ess = min_bulk_ess(data)
    return {"states": size * size, "mode": mode, "pairs": len(demos), "wall_s": wall,
            "draws": int(data.posterior.sizes["draw"]),
            "min_ess": ess, "s_per_ess": wall / ess, "rhat": max_rhat(data),
            "leapfrog": float(data.sample_stats["n_steps"].mean())}


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| states | mode | demo pairs | draws / chain | wall s | min bulk ESS | s / ESS "
             "| × known | leapfrog / draw | max R-hat | converged |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    baseline = {row["states"]: row["s_per_ess"] for row in rows if row["mode"] == "known"}
    for row in rows:
        ratio = row["s_per_ess"] / baseline[row["states"]] if row["states"] in baseline else np.nan
        converged = "yes" if row["rhat"] <= 1.01 and row["min_ess"] >= 400 else "**no**"
        lines.append(
            f"| {row['states']} | {row['mode']} | {row['pairs']} | {row['draws']} | "
            f"{row['wall_s']:.1f} | "
            f"{row['min_ess']:.0f} | {row['s_per_ess']:.3f} | {ratio:.2f} | "
            f"{row['leapfrog']:.1f} | {row['rhat']:.3f} | {converged} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,6,12")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--all-support-sizes", default="3",
                        help="grid widths at which bayesian-all runs")
    parser.add_argument("--pairs", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="wall-time budget of each row; a row stopped by it is marked")
    parser.add_argument("--section", default="dynamics speed",
                        help="RESULTS.md section this run rewrites")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    header = (
        f"## Tabular ValueWalk with unknown dynamics, gridworld, 4 chains x ({args.warmup} "
        f"warmup + {args.samples} draws)\n\nMachine: {machine()}. Date: "
        f"{time.strftime('%Y-%m-%d')}. Command: `python benchmarks/dynamics_speed.py --sizes "
        f"{args.sizes} --modes {args.modes} --all-support-sizes {args.all_support_sizes} "
        f"--pairs {args.pairs} --warmup {args.warmup} --samples {args.samples}"
        + (f" --max-minutes {args.max_minutes:g}" if args.max_minutes else "")
        + (f" --section '{args.section}'" if args.section != "dynamics speed" else "")
        + "`.\nExact target "
        "(hard policy + Jacobian), state rewards, alpha = 1, demonstrations of whole episodes "
        "(up to --pairs pairs) with next states. × known: s / ESS over the known-dynamics row "
        "of the same size. Converged: max R-hat ≤ 1.01 and min bulk ESS ≥ 400. The section is "
        "rewritten after every row, so an interrupted run keeps the rows it finished."
        + (" Each row had a wall-time budget of --max-minutes (warmup included): a row with "
           "fewer draws / chain than --samples was stopped by it." if args.max_minutes else "")
    )
    rows = []
    all_support_sizes = {int(s) for s in args.all_support_sizes.split(",") if s}
    for size in (int(s) for s in args.sizes.split(",")):
        for mode in args.modes.split(","):
            if mode == "bayesian-all" and size not in all_support_sizes:
                continue
            rows.append(run_one(size, mode, args.pairs, args.warmup, args.samples, args.seed,
                                args.max_minutes))
            print(markdown(rows, "").strip().splitlines()[-1], flush=True)
            if args.out:
                write_section(args.out, args.section, markdown(rows, header))
    print(markdown(rows, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
