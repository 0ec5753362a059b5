"""Do two independent runs of the exact tabular posterior agree? (issue 11, item 6; issue 41,
item 3)

For a gridworld of ``--size`` x ``--size`` states (50 Boltzmann pairs, alpha 1, state rewards):
the default run (ValueWalk, 4 chains x (``--warmup`` + ``--samples``), sampler seed 0) against
a second run with sampler seed 1, ``--second``:

* ``long``: the same sampler with 4x the draws;
* ``valuewalk-dhmc``: the same value-space target by discontinuous HMC
  (:mod:`valuewalk.core.kernels.dhmc`: Laplace momentum, coordinate-wise moves that cross the
  jumps by their value; no gradient, no refraction, no guide), drawn on to the rule as below;
* ``policywalk-hmc``: PolicyWalk-HMC (:mod:`valuewalk.tabular.inference.policywalk_hmc`), NUTS in
reward
  space through a policy iteration a gradient: it shares no move with ValueWalk (no value
  space, no refraction, no guide), only the posterior's definition. It draws at least
  ``--samples`` a chain and on until max R-hat <= 1.01 and min bulk ESS >= 400, within
  ``--max-minutes``.

For every reward's posterior mean and sd the gap
between the runs is divided by their combined Monte Carlo standard error,
``sqrt(mcse_a^2 + mcse_b^2)`` (ArviZ); the runs agree when the largest gap is at most 4 (the
bound of the 36-state test against the independent sampler, ``tests/tabular/test_posterior.py``).
Both runs must have converged (max R-hat <= 1.01, min bulk ESS >= 400) for the comparison to
mean anything; the table says when one did not.

The statement this checks is weaker than a test against an independent sampler (both runs use
this code), but it catches what a single run hides: chains that agree with each other within
a run yet stay in one part of the posterior. Section "agreement" of RESULTS.md; one row per
size, rows for other sizes are kept.

Rows are kept by name (``STATES:SECOND``) in ``benchmarks/agreement.json``.

Usage: python benchmarks/agreement.py [--size 12] [--warmup 1000] [--samples 1000]
       [--second long|policywalk-hmc] [--second-warmup W] [--max-minutes 60]
       [--checkpoint-dir DIR] [--table-only] [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import arviz as az
import numpy as np
from records import load_records, record_row
from speed import machine

import valuewalk as vw
from valuewalk.core.diagnostics import rhat_and_ess
from valuewalk.core.sections import write_section
from valuewalk.tabular.methods import MethodConfigs, run_method

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
MAX_GAP = 4.0
# the exact samplers that share no move with ValueWalk's NUTS: name -> the table's label
SECOND_SAMPLERS = {"policywalk-hmc": "PolicyWalk-HMC",
                   "valuewalk-dhmc": "ValueWalk, discontinuous HMC"}


def run(mdp, demos, warmup: int, samples: int, seed: int, max_minutes: float,
        method: str = "valuewalk", checkpoint: str | None = None):
    """``(posterior, wall seconds)`` of ``method``; PolicyWalk-HMC draws on to the rule."""
    until = dict(target_ess=400.0, max_rhat=1.01) if method in SECOND_SAMPLERS else {}
    chains = vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=seed,
                            progress=False, max_minutes=max_minutes, **until)
    start = time.perf_counter()
    configs = MethodConfigs(model=vw.tabular.ModelConfig(rationality=1.0), chains=chains)
    data = run_method(method, mdp, demos, configs, checkpoint_path=checkpoint)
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
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    default, default_s = run(mdp, demos, args.warmup, args.default_samples or args.samples, 0,
                             args.max_minutes)
    if args.second == "long":
        long, long_s = run(mdp, demos, args.warmup, 4 * args.samples, 1, args.max_minutes)
    else:
        checkpoint = (os.path.join(args.checkpoint_dir, f"agreement-{size * size}-"
                                   f"{args.second}.ckpt.npz") if args.checkpoint_dir else None)
        long, long_s = run(mdp, demos, args.second_warmup or args.warmup, args.samples, 1,
                           args.max_minutes, args.second, checkpoint)
        if checkpoint:  # a resumed run: the seconds of all its pieces
            long_s = float(long.posterior.attrs["sampling_time"])
    row = {"name": f"{size * size}:{args.second}", "second": args.second,
           "states": size * size, "date": time.strftime("%Y-%m-%d"),
           "command": " ".join(["python benchmarks/agreement.py", *sys.argv[1:]]),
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
    row["both_converged"] = row["default"]["converged"] and row["long"]["converged"]
    return row


def guide_of(row: dict) -> str:
    """``refraction`` (no guide) or the guide's surrogate of a row (older rows: self-loop)."""
    if row.get("correction") == "refraction":
        return "refraction"
    return row.get("surrogate", "self-loop")


def markdown(rows: list[dict], header: str) -> str:
    lines = [header, "",
             "| states | sampler | run | draws / chain | wall s | min bulk ESS | max R-hat "
             "| converged | max gap, means (state) | max gap, sds (state) | agree (gap <= 4) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for name in ("default", "long"):
            run_ = row[name]
            first = name == "default"
            second = row.get("second", "long")
            sampler = (f"ValueWalk, {guide_of(row)}" if first or second == "long"
                       else SECOND_SAMPLERS[second])
            label = "default" if first else ("long" if second == "long" else "to the rule")
            agree = ("yes" if row["agree"] else "**no**") if row.get(
                "both_converged", True) else "no verdict: a run did not converge"
            lines.append(
                f"| {row['states']} | {sampler} | "
                f"{label} (seed {0 if first else 1}) | {run_['draws']} | "
                f"{run_['wall_s']:.0f} | {run_['min_ess']:.0f} | {run_['rhat']:.3f} | "
                f"{'yes' if run_['converged'] else '**NOT CONVERGED**'} | "
                + (f"{row['max_gap_mean']:.2f} ({row['worst_state_mean']}) | "
                   f"{row['max_gap_sd']:.2f} ({row['worst_state_sd']}) | "
                   f"{agree} |" if first else "| | |"))
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=12)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--second", default="long", choices=("long", *SECOND_SAMPLERS),
                        help="the second run: ValueWalk with 4x the draws, PolicyWalk-HMC or "
                             "discontinuous HMC in value space")
    parser.add_argument("--default-samples", type=int, default=None,
                        help="draws a chain of the default ValueWalk run (default: --samples)")
    parser.add_argument("--second-warmup", type=int, default=None,
                        help="warmup of the second run (default: --warmup)")
    parser.add_argument("--max-minutes", type=float, default=60.0)
    parser.add_argument("--record", default=os.path.join(HERE, "agreement.json"))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: rewrite the section from the recorded rows")
    parser.add_argument("--checkpoint-dir",
                        help="the second run writes its chains here after every chunk; the same "
                             "command run again resumes it with what is left of --max-minutes")
    args = parser.parse_args(argv)
    recorded = (load_records(args.record, "name") if args.table_only
                else record_row(args.record, "name", run_row(args.size, args)))
    header = (
        "## Independent runs of the exact target agree (`python benchmarks/agreement.py`)\n\n"
        f"Machine: {machine()}. Rows kept in `benchmarks/agreement.json` (each with its date), "
        f"made by `python benchmarks/agreement.py --size W --warmup {args.warmup} --samples "
        f"{args.samples} [--second policywalk-hmc|valuewalk-dhmc]`. Gridworld, 50 Boltzmann "
        "pairs, alpha 1, "
        "state rewards, the exact target. The default ValueWalk run (seed 0) against an "
        "independent run (seed 1): ValueWalk with 4x the draws, or PolicyWalk-HMC or "
        "discontinuous HMC (value space, coordinate-wise moves) drawn on until max R-hat <= "
        "1.01 and min bulk ESS >= 400 (neither shares a move with ValueWalk's NUTS). "
        "Gap: |difference of a reward's posterior mean (or sd)| over the two runs' combined "
        "Monte Carlo standard error, the largest over all states; compared only where both "
        "runs converged (R-hat <= 1.01, ESS >= 400).")
    table = markdown(sorted(recorded.values(), key=lambda r: r["name"]), header)
    print(table)
    if args.out:
        write_section(args.out, "agreement", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
