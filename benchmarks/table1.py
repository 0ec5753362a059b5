"""The paper's Table 1 (``make bench``): PolicyWalk, PolicyWalk-HMC and ValueWalk side by side.

One process runs every method on the same gridworlds, demonstrations and prior, and reports
seconds per effective sample (wall time of the whole run, set-up and compilation included,
divided by the minimum bulk ESS over the rewards) and the ratios PolicyWalk / ValueWalk and
PolicyWalk-HMC / ValueWalk measured in that run. ValueWalk appears twice: ``exact`` (the same
posterior as the two baselines) and ``paper`` (the paper's soft beta = 10, no-Jacobian variant,
an approximation; the paper's Table 1 timed that variant).

Budgets: PolicyWalk 4 chains x 1,000,000 steps, every 100th kept (the paper's setting);
PolicyWalk-HMC and ValueWalk 4 chains x (1000 warmup + 1000 draws) of NUTS.

Usage: python benchmarks/table1.py [--sizes 3,6,12] [--pw-steps 1000000] [--warmup 1000]
       [--samples 1000] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import speed  # noqa: E402  (ValueWalk rows and the machine line)

import valuewalk as vw  # noqa: E402
from valuewalk.core.diagnostics import max_rhat, min_bulk_ess  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402
from valuewalk.tabular.inference.policywalk import sample_policywalk
from valuewalk.tabular.inference.policywalk_hmc import sample_policywalk_hmc

PAPER = {  # seconds per effective sample in the paper's Table 1
    "policywalk": {9: 0.86, 36: 9.00, 144: 246.43},
    "policywalk-hmc": {9: 0.80, 36: 4.18, 144: 18.44},
    "valuewalk": {9: 0.20, 36: 0.71, 144: 0.77},
}
METHODS = ("valuewalk", "policywalk", "policywalk-hmc")


def run_baseline(method: str, size: int, args) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    start = time.perf_counter()
    if method == "policywalk":
        config = vw.tabular.PolicyWalkConfig(num_steps=args.pw_steps, thin=100, burn_in=10_000)
        chains = vw.ChainConfig(num_chains=4, seed=args.seed, progress=False)
        posterior = sample_policywalk(mdp, demos, model, config, chains)
        stats = posterior.sample_stats
        switches = float(stats["policy_switches"].sum()) / (4 * args.pw_steps)
        detail = (f"acceptance {float(stats['acceptance_rate'].mean()):.2f}, "
                  f"policy switches / step {switches:.2f}")
    else:
        chains = vw.ChainConfig(num_chains=4, num_warmup=args.warmup, num_samples=args.samples,
                                seed=args.seed, progress=False)
        posterior = sample_policywalk_hmc(mdp, demos, model, chains)
        stats = posterior.sample_stats
        detail = (f"leapfrog / draw {float(stats['n_steps'].mean()):.1f}, "
                  f"divergences {int(stats['diverging'].sum())}")
    wall = time.perf_counter() - start
    ess = min_bulk_ess(posterior)
    return {"states": size * size, "method": method, "wall_s": wall, "min_ess": ess,
            "s_per_ess": wall / ess, "rhat": max_rhat(posterior), "detail": detail}


def run_valuewalk(variant: str, size: int, args) -> dict:
    row = speed.run_one(size, variant, args.warmup, args.samples, args.seed)
    return {"states": row["states"], "method": f"valuewalk ({variant})", "wall_s": row["wall_s"],
            "min_ess": row["min_ess"], "s_per_ess": row["s_per_ess"], "rhat": row["rhat"],
            "detail": f"leapfrog / draw {row['leapfrog']:.1f}, divergences {row['divergences']}"}


def paper_figure(method: str, states: int) -> str:
    key = "valuewalk" if method.startswith("valuewalk") else method
    value = PAPER[key].get(states)
    return "—" if value is None else f"{value:g}"


def markdown(rows: list[dict]) -> str:
    lines = [
        "| states | method | wall s | min bulk ESS | s / ESS | paper s / ESS | max R-hat | notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['states']} | {row['method']} | {row['wall_s']:.1f} | {row['min_ess']:.0f} | "
            f"{row['s_per_ess']:.4f} | {paper_figure(row['method'], row['states'])} | "
            f"{row['rhat']:.3f} | {row['detail']} |")
    return "\n".join(lines) + "\n"


def ratio_table(rows: list[dict]) -> str:
    by = {(row["states"], row["method"]): row["s_per_ess"] for row in rows}
    lines = [
        "| states | PolicyWalk / ValueWalk exact | PolicyWalk-HMC / ValueWalk exact | "
        "PolicyWalk / ValueWalk paper variant | PolicyWalk-HMC / ValueWalk paper variant | "
        "paper: PolicyWalk / ValueWalk | paper: PolicyWalk-HMC / ValueWalk |",
        "|---|---|---|---|---|---|---|",
    ]
    for states in sorted({row["states"] for row in rows}):
        def ratio(numerator, denominator, states=states):
            a, b = by.get((states, numerator)), by.get((states, denominator))
            return "—" if a is None or b is None else f"{a / b:.1f}x"

        paper_pw = PAPER["policywalk"].get(states)
        paper_hmc = PAPER["policywalk-hmc"].get(states)
        paper_vw = PAPER["valuewalk"].get(states)
        lines.append(
            f"| {states} | {ratio('policywalk', 'valuewalk (exact)')} | "
            f"{ratio('policywalk-hmc', 'valuewalk (exact)')} | "
            f"{ratio('policywalk', 'valuewalk (paper)')} | "
            f"{ratio('policywalk-hmc', 'valuewalk (paper)')} | "
            f"{'—' if paper_pw is None else f'{paper_pw / paper_vw:.0f}x'} | "
            f"{'—' if paper_hmc is None else f'{paper_hmc / paper_vw:.0f}x'} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,6,12", help="grid widths for every method")
    parser.add_argument("--valuewalk-only-sizes", default="",
                        help="further grid widths run for ValueWalk alone (e.g. 24)")
    parser.add_argument("--pw-steps", type=int, default=1_000_000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", default=",".join(METHODS),
                        help="comma-separated subset of valuewalk, policywalk, policywalk-hmc")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    rows = []
    sizes = [int(s) for s in args.sizes.split(",") if s]
    extra = [int(s) for s in args.valuewalk_only_sizes.split(",") if s]
    methods = args.methods.split(",")
    for size in sizes + extra:
        jobs = [("valuewalk", "exact"), ("valuewalk", "paper")]
        if size in sizes:
            jobs += [("policywalk", None), ("policywalk-hmc", None)]
        for method, variant in jobs:
            if method not in methods:
                continue
            row = (run_valuewalk(variant, size, args) if method == "valuewalk"
                   else run_baseline(method, size, args))
            rows.append(row)
            print(markdown([row]).strip().splitlines()[-1], flush=True)
            write_rows(rows, args, extra)  # an interrupted run keeps the rows it finished
    print(section(rows, args, extra))
    return 0


def section(rows, args, extra) -> str:
    command = (f"python benchmarks/table1.py --sizes {args.sizes} --pw-steps {args.pw_steps} "
               f"--warmup {args.warmup} --samples {args.samples}")
    if extra:
        command += f" --valuewalk-only-sizes {args.valuewalk_only_sizes}"
    if args.methods != ",".join(METHODS):
        command += f" --methods {args.methods}"
    return (
        "## Table 1: seconds per effective sample, PolicyWalk vs PolicyWalk-HMC vs ValueWalk\n\n"
        f"Machine: {speed.machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: `{command}`. "
        "Wall seconds include set-up (MAP), compilation, warmup or burn-in, and sampling. "
        "PolicyWalk: 4 chains x "
        f"{args.pw_steps} steps, every 100th kept; NUTS methods: 4 chains x ({args.warmup} + "
        f"{args.samples}).\n\n" + markdown(rows) + "\nRatios measured in this run (s / ESS of the "
        "baseline over s / ESS of ValueWalk), with the paper's:\n\n" + ratio_table(rows)
    )


def write_rows(rows, args, extra) -> None:
    if args.out:
        write_section(args.out, "table 1", section(rows, args, extra))


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
