"""Acquisition functions side by side: the regret of the apprentice after 5, 10 and 20 queries.

Each (set-up, acquisition, seed) runs ``valuewalk.experiments.active.run_active`` and is kept
as one row of ``benchmarks/active.json`` (resumable: rows already there are not run again; stop
the script and run it again to go on). A set-up is a gridworld size with

* ``--reward paper`` (default): the paper's gridworld and its true reward, one-action queries;
* ``--reward cells``: the gridworld of cell types, terminal goal and jail modelled on the PAC
  active-IRL paper's (Bajgar et al. 2025, arXiv 2508.03693;
  :func:`valuewalk.tabular.mdp.cell_gridworld.cell_gridworld`, whose docstring says what is
  assumed where the paper is silent), one layout per seed, one-action queries;
* ``--reward prior --trajectory-length H``: the set-up of Bajgar et al.'s trajectory queries
  (arXiv 2501.00381), modelled on its query type (its own environments were not available
  offline, so this is not a copy of them): the same dynamics, a true reward drawn per
  seed from the model's prior (so that the posterior is the Bayesian one for the true reward),
  and each query an H-step demonstration from the start state the acquisition picks (the
  trajectory reward EIG against random starts).

An acquisition ``optimal-action-eig:uniform`` is the optimal-action EIG with its target
states weighted by the apprentice's visits from a uniform start (``ActiveConfig.eig_start``),
the start distribution of the regret ``regret_uniform_start``; plain ``optimal-action-eig``
weights them from the loop's start state.

The section "active-<set-up>" of RESULTS.md reports per acquisition the mean +- standard error
over the seeds of the mean-reward apprentice's regret after 5, 10 and 20 queries, how many of
the rounds' posteriors converged, and the seconds per round; the goal is that the EIG
acquisitions reach, within 10 queries, the regret random queries reach after 20. The figure
``docs/figures/active_<set-up>.png`` draws the regret and the summed reward variance against the
number of queries.

    python benchmarks/active.py --size 3 --rounds 20 --seeds 10 [--acquisitions A,B,...]
    python benchmarks/active.py --size 6 --reward prior --trajectory-length 5 --rounds 20 \
        --seeds 10 --acquisitions reward-eig,random
    python benchmarks/active.py --size 12 --rounds 20 --seeds 10 --variant paper
    python benchmarks/active.py --size 6 --reward cells --rounds 20 --seeds 10 \
        --acquisitions reward-eig,optimal-action-eig,optimal-action-eig:uniform,action-entropy,\
reward-variance,random
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd
from records import load_records, record_row

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.experiments.active import ACTIVE_CHAINS, ActiveConfig, run_active
from valuewalk.tabular.decisions.active import ACQUISITIONS
from valuewalk.tabular.plots import active_figure

HERE = os.path.dirname(os.path.abspath(__file__))
CHECKPOINTS = (5, 10, 20)


def machine() -> str:
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}"


def setup_name(size: int, reward: str, trajectory_length: int | None,
               variant: str = "exact", warm_start: bool = False) -> str:
    """``3``, ``12``, ``6-prior-h5``, ``12-paper`` (the paper's approximate posterior) or
    ``12-paper-warm`` (warm-started rounds): the key of a set-up's rows, section and
    figure."""
    return str(size) + ("" if reward == "paper" else f"-{reward}") + (
        "" if trajectory_length is None else f"-h{trajectory_length}") + (
        "" if variant == "exact" else f"-{variant}") + ("-warm" if warm_start else "")


def problem(size: int, reward: str, seed: int):
    """The gridworld and its true reward: the paper's, a draw of the model's prior (one per
    seed, from a generator of its own), or the cell gridworld of the seed's layout."""
    if reward == "cells":
        mdp, true_reward, _ = vw.tabular.cell_gridworld(size, seed)
        return mdp, true_reward
    mdp, true_reward = vw.tabular.gridworld(size)
    if reward == "prior":
        model = vw.tabular.ModelConfig()
        true_reward = model.prior_mean + model.prior_std * np.random.default_rng(
            [size, seed]).normal(size=mdp.num_states)
    return mdp, true_reward


def run_row(size: int, reward: str, trajectory_length: int | None, acquisition: str,
            seed: int, rounds: int, chains, variant: str = "exact",
            warm_start: bool = False) -> dict:
    mdp, true_reward = problem(size, reward, seed)
    setup = setup_name(size, reward, trajectory_length, variant, warm_start)
    name, _, eig_start = acquisition.partition(":")
    table = run_active(mdp, true_reward, ActiveConfig(
        acquisition=name, rounds=rounds, seed=seed, chains=chains,
        trajectory_length=trajectory_length, variant=variant, eig_start=eig_start or "state",
        warm_start=warm_start),
        report=lambda line: print(f"  {setup} {acquisition} seed {seed}: {line}", flush=True))
    return {"name": f"{setup}/{acquisition}/{seed}", "setup": setup, "size": size,
            "reward": reward, "trajectory_length": trajectory_length,
            "acquisition": acquisition, "seed": seed, "rounds": rounds, "variant": variant,
            "warm_start": warm_start,
            "date": datetime.date.today().isoformat(), "chains": chains.num_chains,
            "warmup": chains.num_warmup, "samples": chains.num_samples,
            "target_ess": chains.target_ess, "max_minutes": chains.max_minutes,
            "table": table.to_dict(orient="list")}


def _mean_and_error(values: list[float]) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.2f} (1 seed)"
    return f"{np.mean(values):.2f} +- {np.std(values, ddof=1) / np.sqrt(len(values)):.2f}"


def chains_text(rows: list[dict]) -> str:
    """How the rows' posteriors were drawn (every row of a set-up alike, else said)."""
    settings = {(row.get("chains"), row["warmup"], row["samples"], row.get("target_ess"),
                 row.get("max_minutes")) for row in rows}
    if len(settings) != 1:
        return "chains differing between rows (see active.json)"
    chains, warmup, samples, target_ess, minutes = settings.pop()
    text = f"{chains} chains x ({warmup} warmup + {samples} draws"
    if target_ess is not None:
        text += (f", drawing on until R-hat <= 1.01 and ESS >= {target_ess:.0f}"
                 + (f" or {minutes:g} minutes" if minutes else ""))
    return text + ")"


def markdown(rows: list[dict], setup: str, command: str) -> str:
    lines = [f"## Active learning, set-up {setup} (`{command}`)", "",
             f"Machine: {machine()}. Rows in `benchmarks/active.json`, one per (acquisition, "
             "seed), each with its date. Regret of the mean-reward apprentice, mean +- SE over "
             "the seeds, after q queries. A round's posterior: "
             + ("ValueWalk's exact target" if all(row.get("variant", "exact") == "exact"
                                                  for row in rows)
                else "**the paper's approximate posterior** (softmax policy at temperature "
                     "10, no Jacobian)")
             + f", {chains_text(rows)}, "
             + ("every round after the first warm-started from the one before"
                if all(row.get("warm_start") for row in rows)
                else "every round fresh (its own tuning warmup)")
             + "; converged: R-hat <= 1.01 and ESS >= 200. "
             "Seconds per round: wall time of the posterior and the acquisition, with the "
             "compilation (rows run beside other jobs count as upper bounds).",
             ""]
    unconverged = sum(int((~pd.DataFrame(row["table"])["converged"].astype(bool)).sum())
                      for row in rows)
    rounds = sum(len(row["table"]["round"]) for row in rows)
    if unconverged:
        lines += [f"**NOT CONVERGED: {unconverged} of {rounds} rounds' posteriors** (column "
                  "\"rounds converged\"); their regrets are in the means, so the figures below "
                  "are from partly unconverged runs.", ""]
    by_acquisition: dict[str, list] = {}
    for row in rows:
        by_acquisition.setdefault(row["acquisition"], []).append(pd.DataFrame(row["table"]))
    trajectories = any(row.get("trajectory_length") for row in rows)
    missing = [a for a in (("reward-eig", "random") if trajectories else ACQUISITIONS)
               if a not in by_acquisition]
    if missing:
        lines += [f"Not run in this set-up: {', '.join(missing)}.", ""]
    for column, title in (("regret_mean_reward", "from state 0"),
                          ("regret_uniform_start", "averaged over the start states")):
        lines += [f"Regret {title}:", "",
                  "| acquisition | seeds | " + " | ".join(f"after {q}" for q in CHECKPOINTS)
                  + " | rounds converged | s per round |", "|---" * (4 + len(CHECKPOINTS)) + "|"]
        for acquisition, tables in sorted(by_acquisition.items()):
            kept = [t for t in tables if column in t]
            cells = [_mean_and_error([t[column].iloc[queries] for t in kept
                                      if len(t) > queries]) for queries in CHECKPOINTS]
            converged = sum(int(t["converged"].sum()) for t in kept)
            total = sum(len(t) for t in kept)
            seconds = np.mean([t["seconds"].mean() for t in kept]) if kept else float("nan")
            lines.append(f"| {acquisition} | {len(kept)} | " + " | ".join(cells)
                         + f" | {converged} of {total} | {seconds:.1f} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def draw_figure(rows: list[dict], setup: str) -> None:
    """``docs/figures/active_<setup>.png`` from the set-up's rows: each acquisition over the
    rounds all its seeds reached (not cut to the shortest acquisition's)."""
    runs: dict[str, list] = {}
    for row in rows:
        runs.setdefault(row["acquisition"], []).append(pd.DataFrame(row["table"]))
    if runs:
        active_figure({a: [t.iloc[:min(len(x) for x in tables)] for t in tables]
                       for a, tables in runs.items()},
                      os.path.join(HERE, "..", "docs", "figures", f"active_{setup}.png"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=3)
    parser.add_argument("--reward", choices=("paper", "prior", "cells"), default="paper")
    parser.add_argument("--trajectory-length", type=int, default=None)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--acquisitions", default=",".join(ACQUISITIONS))
    parser.add_argument("--warmup", type=int, default=ACTIVE_CHAINS.num_warmup)
    parser.add_argument("--samples", type=int, default=ACTIVE_CHAINS.num_samples)
    parser.add_argument("--record", default=os.path.join(HERE, "active.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--variant", choices=("exact", "paper"), default="exact",
                        help="each round's posterior: exact, or the paper's approximation "
                             "(its rows, section and figure are the set-up's name + -paper)")
    parser.add_argument("--warm-start", action="store_true",
                        help="rounds after the first start from the previous round's chains "
                             "(ActiveConfig.warm_start, the loop's default; the set-up's name "
                             "+ -warm); without it every round is fresh, as in the rows "
                             "recorded before the warm start was the default")
    args = parser.parse_args(argv)
    vw.enable_x64()
    chains = dataclasses.replace(ACTIVE_CHAINS, num_warmup=args.warmup,
                                 num_samples=args.samples)
    setup = setup_name(args.size, args.reward, args.trajectory_length, args.variant,
                       args.warm_start)
    if not args.table_only:
        for seed in range(args.first_seed, args.seeds):
            for acquisition in args.acquisitions.split(","):
                if f"{setup}/{acquisition}/{seed}" in load_records(args.record, "name"):
                    continue
                record_row(args.record, "name",
                           run_row(args.size, args.reward, args.trajectory_length,
                                   acquisition, seed, args.rounds, chains, args.variant,
                                   args.warm_start))
    rows = [row for row in load_records(args.record, "name").values()
            if row.get("setup", str(row["size"])) == setup]
    command = (f"python benchmarks/active.py --size {args.size}"
               + ("" if args.reward == "paper" else f" --reward {args.reward}")
               + ("" if args.trajectory_length is None
                  else f" --trajectory-length {args.trajectory_length}")
               + f" --rounds {args.rounds}"
               + ("" if args.variant == "exact" else f" --variant {args.variant}")
               + (" --warm-start" if args.warm_start else ""))
    table = markdown(rows, setup, command)
    print(table)
    draw_figure(rows, setup)
    if args.out:
        write_section(args.out, f"active-{setup}", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
