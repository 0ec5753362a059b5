"""Seconds a round of the active loop, warm-started against fresh (issue 58, item 1).

One loop per mode on the paper's gridworld of ``--size`` x ``--size`` states
(``valuewalk.experiments.active.run_active``: reward-EIG queries, 5 initial pairs, the loop's
chains: 4 chains, at least 300 draws, on to R-hat <= 1.01 and ESS >= 200 within 5 minutes a
round), in one process, fresh first (its round 0 compiles what both modes share, so the warm
loop's round 0 compiles less; rounds after the first compile nothing in either mode). Fresh:
every round a new run with its 300-iteration tuning warmup (the default). Warm: every round
after the first starts from the previous round's chains and tuned parameters, 50 warmup
iterations that re-tune the step size from them and keep the mass matrix
(``WARM_WARMUP``). The table: per mode, the mean seconds of the rounds after round 0, their
range, how many converged, and the ratio to fresh; the regret after the last round (the two
loops see the same answers only while they query the same states).

    python benchmarks/active_rounds.py --size 12 --rounds 5
    python benchmarks/active_rounds.py --size 12 --rounds 5 --variant paper --modes fresh

``--shorter W/N,...`` adds fresh loops whose rounds warm up for W iterations and draw at least N
draws a chain (the default, ``ACTIVE_CHAINS``, is 300/300; each still draws on to the rule),
against the fresh loop at the default. The table splits a round's seconds
(``run_active``'s ``warmup_seconds``, ``draw_seconds``, ``draws`` and ``leapfrog_steps``).

    python benchmarks/active_rounds.py --size 12 --rounds 5 --variant paper --modes fresh \
        --shorter 150/150,100/200

``--variant`` is each round's posterior (``ActiveConfig.variant``): ``exact`` writes the
section "active rounds" of RESULTS.md, ``paper`` (the softmax policy at temperature 10
without the Jacobian, an approximation of the posterior) the section "active rounds paper".
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.experiments.active import ACTIVE_CHAINS, ActiveConfig, run_active

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=12)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--acquisition", default="reward-eig")
    parser.add_argument("--variant", default="exact", choices=("exact", "paper"))
    parser.add_argument("--modes", default="fresh,warm",
                        help="which loops, comma-separated; fresh is the ratios' baseline")
    parser.add_argument("--shorter", default="",
                        help="fresh loops of fewer iterations, W/N,...: W warmup iterations, "
                             "at least N draws a chain")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    mdp, reward = vw.tabular.gridworld(args.size)
    tables = {}
    modes = args.modes.split(",")
    if "fresh" not in modes:
        parser.error("--modes must include fresh, the baseline")
    loops = {mode: (mode == "warm", ACTIVE_CHAINS) for mode in modes}
    for setting in filter(None, args.shorter.split(",")):
        warmup, samples = (int(part) for part in setting.split("/"))
        loops[f"fresh {warmup}/{samples}"] = (False, dataclasses.replace(
            ACTIVE_CHAINS, num_warmup=warmup, num_samples=samples))
    for mode, (warm_start, chains) in loops.items():
        config = ActiveConfig(acquisition=args.acquisition, rounds=args.rounds,
                              warm_start=warm_start, variant=args.variant, chains=chains)
        start = time.perf_counter()
        tables[mode] = run_active(mdp, reward, config, report=lambda line, m=mode: print(
            f"{m}: {line}", flush=True))
        print(f"{mode}: {time.perf_counter() - start:.0f} s", flush=True)
    fresh_mean = float(tables["fresh"]["seconds"].iloc[1:].mean())
    lines = [f"Machine: {machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: `python "
             f"benchmarks/active_rounds.py {' '.join(sys.argv[1:])}`. The {args.size}x"
             f"{args.size} gridworld ({mdp.num_states} states), {args.acquisition} queries, "
             + ("the exact posterior" if args.variant == "exact" else
                "**the paper's approximate posterior** (softmax policy at temperature 10, no "
                "Jacobian)") + ", "
             f"{args.rounds} rounds after round 0; each round converged when R-hat <= 1.01 "
             "and ESS >= 200 on the rewards. Round 0 includes compiling (the fresh loop's "
             "first).", "",
             "Fresh W/N: fresh rounds of W warmup iterations and at least N draws a chain "
             f"(fresh: {ACTIVE_CHAINS.num_warmup}/{ACTIVE_CHAINS.num_samples}). The split "
             "of a round after round 0, means over those rounds: warmup s, draw s, a "
             "chain's draws, leapfrog steps a draw.", "",
             "| mode | round 0 s | seconds a round after it (mean) | min / max | warmup s | "
             "draw s | draws | leapfrog / draw | rounds converged | ratio to fresh | regret "
             "after the last round |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for mode, table in tables.items():
        later = table.iloc[1:]
        split = (" | ".join(f"{later[column].mean():{form}}" for column, form in (
            ("warmup_seconds", ".1f"), ("draw_seconds", ".1f"), ("draws", ".0f"),
            ("leapfrog_steps", ".0f"))))
        lines.append(
            f"| {mode} | {table['seconds'].iloc[0]:.1f} | {later['seconds'].mean():.1f} | "
            f"{later['seconds'].min():.1f} / {later['seconds'].max():.1f} | {split} | "
            f"{int(table['converged'].sum())} of {len(table)} | "
            + ("1 (baseline)" if mode == "fresh"
               else format(later["seconds"].mean() / fresh_mean, ".2f"))
            + f" | {table['regret_mean_reward'].iloc[-1]:.3f} |")
    text = "\n".join(lines) + "\n"
    for mode, table in tables.items():
        print(mode, table[["round", "pairs", "seconds", "warmup_seconds", "draw_seconds",
                           "draws", "leapfrog_steps", "max_rhat", "min_ess",
                           "converged"]].to_string(), sep="\n")
    print(text)
    if np.isfinite(fresh_mean) and args.out:
        name = "active rounds" + ("" if args.variant == "exact" else f" {args.variant}")
        title = ("A round of the active loop, warm against fresh" if args.variant == "exact"
                 else "A round of the active loop on the paper's approximate posterior")
        write_section(args.out, name, f"## {title} (`python benchmarks/active_rounds.py`)"
                      "\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
