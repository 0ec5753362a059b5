"""Acquisition functions side by side: the regret of the apprentice after 5, 10 and 20 queries.

Each (gridworld size, acquisition, seed) runs ``valuewalk.tabular.active_loop.run_active`` and
is kept as one row of ``benchmarks/active.json`` (resumable: rows already there are not run
again; stop the script and run it again to go on). The section "active" of RESULTS.md reports
per acquisition the mean +- standard error over the seeds of the mean-reward apprentice's
regret after 5, 10 and 20 queries, how many of the rounds' posteriors converged, and the
seconds per round; the goal is that the EIG acquisitions reach, within 10 queries, the regret
random queries reach after 20. The figure ``docs/figures/active_W.png`` draws the regret and
the summed reward variance against the number of queries.

    python benchmarks/active.py --size 3 --rounds 20 --seeds 10 [--acquisitions A,B,...]
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd
from records import load_records, record_row

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.active import ACQUISITIONS
from valuewalk.tabular.active_loop import ACTIVE_CHAINS, ActiveConfig, run_active
from valuewalk.tabular.plots import active_figure

HERE = os.path.dirname(os.path.abspath(__file__))
CHECKPOINTS = (5, 10, 20)


def machine() -> str:
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"


def run_row(size: int, acquisition: str, seed: int, rounds: int, chains) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    table = run_active(mdp, reward, ActiveConfig(acquisition=acquisition, rounds=rounds,
                                                 seed=seed, chains=chains),
                       report=lambda line: print(f"  {acquisition} seed {seed}: {line}",
                                                 flush=True))
    return {"name": f"{size}/{acquisition}/{seed}", "size": size, "acquisition": acquisition,
            "seed": seed, "rounds": rounds, "date": datetime.date.today().isoformat(),
            "warmup": chains.num_warmup, "samples": chains.num_samples,
            "table": table.to_dict(orient="list")}


def _mean_and_error(values: list[float]) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.2f} (1 seed)"
    return f"{np.mean(values):.2f} +- {np.std(values, ddof=1) / np.sqrt(len(values)):.2f}"


def markdown(rows: list[dict], size: int) -> str:
    lines = [f"## Active learning on the {size}x{size} gridworld "
             "(`python benchmarks/active.py`)", "",
             f"Machine: {machine()}. Rows in `benchmarks/active.json`, one per (acquisition, "
             "seed), each with its date. Regret of the mean-reward apprentice from state 0, "
             "mean +- SE over the seeds, after q queries (a round's posterior: ValueWalk's "
             "exact target, the chains of the rows; converged: R-hat <= 1.01 and ESS >= 200). "
             "Seconds per round: wall time of the posterior and the acquisition, with the "
             "compilation (rows run beside other jobs count as upper bounds).",
             "", "| acquisition | seeds | " + " | ".join(f"regret after {q}" for q in CHECKPOINTS)
             + " | rounds converged | s per round |", "|---" * (4 + len(CHECKPOINTS)) + "|"]
    by_acquisition: dict[str, list] = {}
    for row in rows:
        by_acquisition.setdefault(row["acquisition"], []).append(pd.DataFrame(row["table"]))
    unconverged = sum(int((~pd.DataFrame(row["table"])["converged"].astype(bool)).sum())
                      for row in rows)
    rounds = sum(len(row["table"]["round"]) for row in rows)
    if unconverged:
        lines.insert(4, f"**NOT CONVERGED: {unconverged} of {rounds} rounds' posteriors** "
                     "(column \"rounds converged\"); their regrets are in the means, so the "
                     "figures below are from short, partly unconverged runs.\n")
    for acquisition, tables in sorted(by_acquisition.items()):
        cells = [_mean_and_error([t["regret_mean_reward"].iloc[queries] for t in tables
                                  if len(t) > queries]) for queries in CHECKPOINTS]
        converged = sum(int(t["converged"].sum()) for t in tables)
        total = sum(len(t) for t in tables)
        seconds = np.mean([t["seconds"].mean() for t in tables])
        lines.append(f"| {acquisition} | {len(tables)} | " + " | ".join(cells)
                     + f" | {converged} of {total} | {seconds:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--acquisitions", default=",".join(ACQUISITIONS))
    parser.add_argument("--warmup", type=int, default=ACTIVE_CHAINS.num_warmup)
    parser.add_argument("--samples", type=int, default=ACTIVE_CHAINS.num_samples)
    parser.add_argument("--record", default=os.path.join(HERE, "active.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args(argv)
    vw.enable_x64()
    chains = vw.ChainConfig(num_chains=ACTIVE_CHAINS.num_chains, num_warmup=args.warmup,
                            num_samples=args.samples, progress=False)
    if not args.table_only:
        for seed in range(args.seeds):
            for acquisition in args.acquisitions.split(","):
                name = f"{args.size}/{acquisition}/{seed}"
                if name in load_records(args.record, "name"):
                    continue
                record_row(args.record, "name",
                           run_row(args.size, acquisition, seed, args.rounds, chains))
    rows = [row for row in load_records(args.record, "name").values()
            if row["size"] == args.size]
    table = markdown(rows, args.size)
    print(table)
    runs: dict[str, list] = {}
    for row in rows:
        runs.setdefault(row["acquisition"], []).append(pd.DataFrame(row["table"]))
    if runs:
        shortest = min(len(t) for tables in runs.values() for t in tables)
        active_figure({a: [t.iloc[:shortest] for t in tables] for a, tables in runs.items()},
                      os.path.join(HERE, "..", "docs", "figures", f"active_{args.size}.png"))
    if args.out:
        write_section(args.out, f"active-{args.size}", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
