"""Does the exact default converge on every seed? (issue 11, item 1)

For each gridworld size and seed: demonstrations from the paper's collector (whole Boltzmann
episodes from the start state, ``--pairs`` pairs at most, alpha 1, demonstration seed = the
seed) and the exact default sampler (hard policy, Jacobian, ``--determinant auto``; the
guide's Jacobian surrogate ``--surrogate``, default ``auto``: the self-loop terms below 100
states, the soft determinant from 100 on) at the fixed budget of
4 chains x (``--warmup`` + ``--samples``), sampler seed = the seed. A run has converged when
its max rank-normalised split R-hat is at most 1.01 and its min bulk ESS at least 400 on the
rewards.

Rows are kept in ``benchmarks/convergence.json`` (by size, seed and surrogate) and skipped on
the next run, so the table is built in pieces (``--rerun`` repeats them); section
"convergence" of RESULTS.md is rewritten after every row.

Usage: python benchmarks/convergence.py [--sizes 3,6,12] [--seeds 0,1,2,3] [--pairs 142]
       [--surrogate auto|self-loop|soft-determinant] [--sharpness B]
       [--correction trajectory|refraction] [--warmup 1000]
       [--samples 1000]
       [--until-converged [--max-minutes 30]] [--out benchmarks/RESULTS.md]

With ``--until-converged`` a row draws past ``--samples`` (a chunk of 100 at a time) until it
has converged, within ``--max-minutes``: the cost of convergence rather than its rate at a
fixed budget; such rows are kept and shown apart.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from records import load_records, record_row
from speed import machine

import valuewalk as vw
from valuewalk.core.diagnostics import rhat_and_ess
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
TARGET_ESS, MAX_RHAT = 400.0, 1.01


def row_key(size: int, seed: int, surrogate: str, until_converged: bool = False) -> str:
    return (f"{size}:{seed}" + ("" if surrogate == "self-loop" else f":{surrogate}")
            + (":until-converged" if until_converged else ""))


def surrogate_of(size: int, option: str, sharpness: float | None = None,
                 correction: str = "trajectory") -> str:
    """The surrogate ``--surrogate option`` resolves to on the ``size`` gridworld, with its
    ``--sharpness`` where given (the row's label); ``refraction`` for ``--correction
    refraction``, which has no guide."""
    if correction == "refraction":
        return "refraction"
    mdp, _ = vw.tabular.gridworld(size)
    config = vw.tabular.ValueWalkConfig(surrogate=option, correction=correction)
    indices, probabilities = mdp.successors
    determinant = config.determinant_layout(indices, probabilities > 0)[0]
    return label(config.surrogate_for(determinant, mdp.num_states), sharpness)


def label(surrogate: str, sharpness: float | None) -> str:
    return surrogate + ("" if sharpness is None else f" sharpness {sharpness:g}")


def run_row(size: int, seed: int, args) -> dict:
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, args.pairs, 1.0, seed=seed)
    chains = vw.ChainConfig(num_chains=4, num_warmup=args.warmup, num_samples=args.samples,
                            seed=seed, progress=False, max_rhat=MAX_RHAT,
                            target_ess=TARGET_ESS if args.until_converged else None,
                            max_minutes=args.max_minutes if args.until_converged else None)
    start = time.perf_counter()
    data = sample_posterior(mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
                                       vw.tabular.ValueWalkConfig(surrogate=args.surrogate,
                                                          surrogate_sharpness=args.sharpness,
                                                          correction=args.correction),
                                       chains=chains)
    wall = time.perf_counter() - start
    rhat, ess = rhat_and_ess(data)
    surrogate = (label(data.posterior.attrs["surrogate_used"], args.sharpness)
                 if args.correction == "trajectory" else "refraction")
    return {"key": row_key(size, seed, surrogate, args.until_converged),
            "states": size * size, "seed": seed,
            "surrogate": surrogate, "pairs": len(demos),
            "warmup": args.warmup, "samples": int(data.posterior.sizes["draw"]),
            "until_converged": args.until_converged, "wall_s": wall, "min_ess": ess,
            "rhat": rhat, "converged": bool(ess >= TARGET_ESS and rhat <= MAX_RHAT),
            "leapfrog": float(data.sample_stats["n_steps"].mean()),
            "divergences": int(data.sample_stats["diverging"].sum()),
            "date": time.strftime("%Y-%m-%d")}


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| states | guide | seed | demo pairs | warmup + draws | wall s | min bulk ESS "
             "| max R-hat | leapfrog / draw | divergences | s / ESS | converged |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        budget = "until converged" if row.get("until_converged") else "fixed budget"
        lines.append(
            f"| {row['states']} | {row.get('surrogate', 'self-loop')}, {budget} | {row['seed']} | "
            f"{row['pairs']} | {row['warmup']} + "
            f"{row['samples']} | {row['wall_s']:.0f} | {row['min_ess']:.0f} | {row['rhat']:.3f} "
            f"| {row['leapfrog']:.0f} | {row['divergences']} | "
            f"{row['wall_s'] / row['min_ess']:.2f} | "
            f"{'yes' if row['converged'] else '**NOT CONVERGED**'} |")
    by_size: dict[tuple, list[bool]] = {}
    for row in rows:
        by_size.setdefault((row["states"], row.get("surrogate", "self-loop") + (
            ", until converged" if row.get("until_converged") else "")), []).append(
            row["converged"])
    lines += ["", "Converged runs per size: " + "; ".join(
        f"{states} states, {surrogate}: {sum(flags)} of {len(flags)}"
        for (states, surrogate), flags in by_size.items()) + "."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,6,12")
    parser.add_argument("--seeds", default="0,1,2,3")
    parser.add_argument("--pairs", type=int, default=142)
    parser.add_argument("--surrogate", default="auto",
                        choices=("auto", "self-loop", "soft-determinant", "none"))
    parser.add_argument("--sharpness", type=float,
                        help="the surrogate's per-state temperature, --surrogate-sharpness "
                        "(default: one temperature)")
    parser.add_argument("--correction", default="trajectory",
                        choices=("trajectory", "refraction"),
                        help="how the Jacobian's jumps enter: NUTS on a guide weighted by the "
                        "exact density, or the exact density with its jumps crossed by "
                        "refraction (rows labelled 'refraction')")
    parser.add_argument("--until-converged", action="store_true",
                        help="draw past --samples until converged or --max-minutes (rows "
                             "kept apart from the fixed-budget ones)")
    parser.add_argument("--max-minutes", type=float, default=30.0)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--rerun", action="store_true", help="rerun rows already recorded")
    parser.add_argument("--record", default=os.path.join(HERE, "convergence.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    recorded = load_records(args.record, "key")
    header = (
        "## Exact target on every seed (`python benchmarks/convergence.py`)\n\n"
        f"Machine: {machine()}. Rows kept in `benchmarks/convergence.json` (each with its "
        "date), run in pieces by `python benchmarks/convergence.py --sizes W,... --seeds "
        "S,...`. Gridworld, demonstrations from the paper's collector (whole Boltzmann "
        "episodes, alpha 1, up to --pairs pairs; demonstration seed = sampler seed = the "
        "row's seed), the exact target (`--determinant auto`), 4 chains at a fixed budget; "
        "the guide surrogate of each row, or 'refraction' for `--correction refraction` (no "
        "guide: the Jacobian's jumps crossed exactly, the default up to 300 states since "
        "2026-12-17). "
        f"Converged: max R-hat <= {MAX_RHAT} and min bulk ESS >= {TARGET_ESS:.0f} on the "
        "rewards.")
    for size in (int(s) for s in args.sizes.split(",")):
        for seed in (int(s) for s in args.seeds.split(",")):
            key = row_key(size, seed, surrogate_of(size, args.surrogate, args.sharpness,
                                                   args.correction), args.until_converged)
            if key in recorded and not args.rerun:
                continue
            recorded = record_row(args.record, "key", run_row(size, seed, args))
            table = markdown(sorted(recorded.values(), key=lambda r: (
                r["states"], r.get("surrogate", "self-loop"), bool(r.get("until_converged")),
                r["seed"])), header)
            print(table.split("\n\n", 2)[-1], flush=True)
            if args.out:
                write_section(args.out, "convergence", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
