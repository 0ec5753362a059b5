"""Do two independent runs of the exact tabular sampler agree? (issue 11, item 6)

For a gridworld of ``--size`` x ``--size`` states (50 Boltzmann pairs, alpha 1, state rewards):
the default run (4 chains x (``--warmup`` + ``--samples``), sampler seed 0) and an independent
long run (sampler seed 1, 4x the draws). For every reward's posterior mean and sd the gap
between the runs is divided by their combined Monte Carlo standard error,
``sqrt(mcse_a^2 + mcse_b^2)`` (ArviZ); the runs agree when the largest gap is at most 4 (the
bound of the 36-state test against the independent sampler, ``tests/tabular/test_posterior.py``).
Both runs must have converged (max R-hat <= 1.01, min bulk ESS >= 400) for the comparison to
mean anything; the table says when one did not.

The statement this checks is weaker than a test against an independent sampler (both runs use
this code), but it catches what a single run hides: chains that agree with each other within
a run yet stay in one part of the posterior. Section "agreement" of RESULTS.md; one row per
size, rows for other sizes are kept.

Usage: python benchmarks/agreement.py [--size 12] [--warmup 1000] [--samples 1000]
       [--max-minutes 60] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import arviz as az
import numpy as np
from records import record_row
from speed import machine

import valuewalk as vw
from valuewalk.core.diagnostics import rhat_and_ess
from valuewalk.core.sections import write_section

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
MAX_GAP = 4.0


def run(mdp, demos, warmup: int, samples: int, seed: int, max_minutes: float):
    chains = vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=seed,
                            progress=False, max_minutes=max_minutes)
    start = time.perf_counter()
    data = vw.sample_posterior(mdp, demos, vw.ModelConfig(rationality=1.0), chains=chains)
    return data, time.perf_counter() - start


def gaps(first, second) -> dict[str, np.ndarray]:
    """``|statistic_a - statistic_b| / sqrt(mcse_a^2 + mcse_b^2)`` per reward, for the
    posterior mean and sd."""
    result = {}
    for statistic in ("mean", "sd"):
        values = [getattr(data.posterior["reward"], "mean" if statistic == "mean" else "std")(
            ("chain", "draw")).values for data in (first, second)]
        errors = [az.mcse(data, var_names=["reward"], method=statistic)["reward"].values
                  for data in (first, second)]
        result[statistic] = np.abs(values[0] - values[1]) / np.hypot(*errors)
    return result


def run_row(size: int, args) -> dict:
    mdp, reward = vw.gridworld(size)
    demos = vw.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    default, default_s = run(mdp, demos, args.warmup, args.samples, 0, args.max_minutes)
    long, long_s = run(mdp, demos, args.warmup, 4 * args.samples, 1, args.max_minutes)
    row = {"states": size * size, "date": time.strftime("%Y-%m-%d"),
           "surrogate": default.posterior.attrs["surrogate_used"],
           "correction": default.posterior.attrs.get("correction_used", "trajectory")}
    for name, data, seconds in (("default", default, default_s), ("long", long, long_s)):
        rhat, ess = rhat_and_ess(data)
        row[name] = {"draws": int(data.posterior.sizes["draw"]), "wall_s": seconds,
                     "min_ess": ess, "rhat": rhat, "converged": bool(ess >= 400 and rhat <= 1.01)}
    found = gaps(default, long)
    for statistic, values in found.items():
        row[f"max_gap_{statistic}"] = float(values.max())
        row[f"worst_state_{statistic}"] = int(values.argmax())
    row["agree"] = max(row["max_gap_mean"], row["max_gap_sd"]) <= MAX_GAP
    return row


def guide_of(row: dict) -> str:
    """``refraction`` (no guide) or the guide's surrogate of a row (older rows: self-loop)."""
    if row.get("correction") == "refraction":
        return "refraction"
    return row.get("surrogate", "self-loop")


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| states | guide | run | draws / chain | wall s | min bulk ESS | max R-hat "
             "| converged | max gap, means (state) | max gap, sds (state) | agree (gap <= 4) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for name in ("default", "long"):
            run_ = row[name]
            first = name == "default"
            lines.append(
                f"| {row['states']} | {guide_of(row)} | "
                f"{name} (seed {0 if first else 1}) | {run_['draws']} | "
                f"{run_['wall_s']:.0f} | {run_['min_ess']:.0f} | {run_['rhat']:.3f} | "
                f"{'yes' if run_['converged'] else '**NOT CONVERGED**'} | "
                + (f"{row['max_gap_mean']:.2f} ({row['worst_state_mean']}) | "
                   f"{row['max_gap_sd']:.2f} ({row['worst_state_sd']}) | "
                   f"{'yes' if row['agree'] else '**no**'} |" if first else "| | |"))
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=12)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--max-minutes", type=float, default=60.0)
    parser.add_argument("--record", default=os.path.join(HERE, "agreement.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    recorded = record_row(args.record, "states", run_row(args.size, args))
    header = (
        "## Independent runs of the exact target agree (`python benchmarks/agreement.py`)\n\n"
        f"Machine: {machine()}. Rows kept in `benchmarks/agreement.json` (each with its date), "
        f"made by `python benchmarks/agreement.py --size W --warmup {args.warmup} --samples "
        f"{args.samples}`. Gridworld, 50 Boltzmann pairs, alpha 1, state rewards, the exact "
        "default (`--determinant auto`). The default run (seed 0) against an independent "
        "run with 4x the draws (seed 1). Gap: |difference of a reward's posterior mean (or "
        "sd)| over the two runs' combined Monte Carlo standard error, the largest over all "
        "states.")
    table = markdown(sorted(recorded.values(), key=lambda r: r["states"]), header)
    print(table)
    if args.out:
        write_section(args.out, "agreement", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
