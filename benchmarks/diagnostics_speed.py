"""Convergence diagnostics at many rewards: ArviZ's R-hat and bulk ESS against the vectorised
ones the driver checks after every chunk.

    python benchmarks/diagnostics_speed.py [--quantities 144,2304,10000] [--draws 600]

Times one call of ``valuewalk.core.diagnostics.max_rhat_and_min_ess`` (rank-normalised split
R-hat and bulk ESS of every quantity, vectorised) against ``arviz.rhat`` and
``arviz.ess(method="bulk")`` on the same array: 4 chains of ``--draws`` draws of AR(1)
processes (coefficient 0.7) with small chain offsets, one per quantity (a reward of a tabular
run). Best of ``--repeats``; checks that both give the same maximum and minimum. Rewrites the
"diagnostics" section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import arviz as az
import numpy as np
from speed import machine

from valuewalk.core.diagnostics import max_rhat_and_min_ess
from valuewalk.core.sections import write_section

NUM_CHAINS = 4


def chains(num_draws: int, count: int, seed: int = 0) -> np.ndarray:
    """``[4, num_draws, count]`` AR(1) chains, coefficient 0.7, offsets of 0.05 sd."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(NUM_CHAINS, num_draws, count))
    values = np.empty_like(noise)
    values[:, 0] = noise[:, 0]
    for draw in range(1, num_draws):
        values[:, draw] = 0.7 * values[:, draw - 1] + noise[:, draw]
    return values + 0.05 * rng.normal(size=(NUM_CHAINS, 1, count))


def best_of(repeats: int, fn, values):
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn(values)
        best = min(best, time.perf_counter() - start)
    return best, result


def arviz_extremes(values):
    dataset = az.convert_to_dataset({"x": values})
    return (float(az.rhat(dataset)["x"].max()),
            float(az.ess(dataset, method="bulk")["x"].min()))


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "", "| quantities | draws / chain | ArviZ s | vectorised s | x ArviZ | "
             "max R-hat (both) | min bulk ESS (both) |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['quantities']} | {row['draws']} | {row['arviz_s']:.2f} | "
                     f"{row['vectorised_s']:.3f} | {row['arviz_s'] / row['vectorised_s']:.1f}x | "
                     f"{row['rhat']:.4f} | {row['ess']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quantities", default="144,2304,10000")
    parser.add_argument("--draws", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    header = (
        "## Convergence diagnostics at many rewards (`python benchmarks/diagnostics_speed.py`)"
        f"\n\nMachine: {machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: `python "
        f"benchmarks/diagnostics_speed.py --quantities {args.quantities} --draws {args.draws} "
        f"--repeats {args.repeats}`. One evaluation of max rank-normalised split R-hat and min "
        f"bulk ESS over all quantities, {NUM_CHAINS} chains, best of {args.repeats}: ArviZ "
        "(`arviz.rhat`, `arviz.ess(method=\"bulk\")`) against "
        "`valuewalk.core.diagnostics.max_rhat_and_min_ess`, which the driver evaluates after "
        "every chunk of a `--target-ess` run. Both columns agree (rounded)."
    )
    rows = []
    for count in (int(c) for c in args.quantities.split(",")):
        values = chains(args.draws, count)
        vectorised_s, (rhat, ess) = best_of(args.repeats, max_rhat_and_min_ess, values)
        arviz_s, (arviz_rhat, arviz_ess) = best_of(args.repeats, arviz_extremes, values)
        if not np.allclose([rhat, ess], [arviz_rhat, arviz_ess], rtol=1e-9):
            raise SystemExit(f"disagreement at {count} quantities: {rhat, ess} (vectorised) "
                             f"against {arviz_rhat, arviz_ess} (ArviZ)")
        rows.append({"quantities": count, "draws": args.draws, "arviz_s": arviz_s,
                     "vectorised_s": vectorised_s, "rhat": rhat, "ess": ess})
        print(markdown(rows, "").strip().splitlines()[-1], flush=True)
    if args.out:
        write_section(args.out, "diagnostics", markdown(rows, header))
    print(markdown(rows, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
