"""Posteriors of the same shapes one after another: the data as arguments of programs compiled
once per model and shape (the library) against each run compiling its own (its prior a
function of its own, so its model equals no other, as for a density that closes over its
arrays), in one process, taking turns.

Each run is ValueWalk's exact posterior on the SIZE x SIZE gridworld from its own Boltzmann
demonstrations (PAIRS pairs, a seed per run; 2 chains x (300 + 300)), as the rounds of the
active loop and the tests run them. The first run of each mode is left out of the means (it
compiles in both). Per mode: seconds per run, of them in XLA's compiler (JAX's
``backend_compile`` events), and the rest (tracing, the MAP, sampling); the ratio is of the
run seconds, shared over own. Writes the section "shared-compile" of RESULTS.md.

    python benchmarks/shared_compile.py --sizes 3,6 --runs 4
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax
import numpy as np

import valuewalk as vw
from valuewalk.core.sections import write_section
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.priors import normal_prior

HERE = os.path.dirname(os.path.abspath(__file__))
CHAINS = vw.ChainConfig(num_chains=2, num_warmup=300, num_samples=300, progress=False)

_compile_seconds = collections.Counter()
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **_: _compile_seconds.update(
        {"compile": duration} if event.endswith("backend_compile_duration") else {}))


def one_run(size: int, pairs: int, seed: int, share: bool) -> tuple[float, float]:
    """(seconds, of them compiling) of one posterior."""
    mdp, reward = vw.tabular.gridworld(size)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=pairs, rationality=1.0,
                                                seed=seed)
    model = vw.tabular.ModelConfig(rationality=1.0)
    compiled_before, start = _compile_seconds["compile"], time.perf_counter()
    # the baseline: the same prior as a function of its own, so the model is equal to no other
    # and the run compiles its own programs (as a density closing over its arrays would)
    log_prior = None if share else normal_prior(model.prior_mean, model.prior_std)
    sample_posterior(mdp, demos, model, chains=CHAINS, log_prior=log_prior)
    return time.perf_counter() - start, _compile_seconds["compile"] - compiled_before


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,6")
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--runs", type=int, default=4, help="runs per mode and size")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    vw.enable_x64()
    import platform

    lines = ["## Compiled programs shared between runs (`python benchmarks/shared_compile.py "
             f"--sizes {args.sizes} --runs {args.runs}`)", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
             f"{platform.python_version()}. Each run: ValueWalk's exact posterior on the "
             f"gridworld from {args.pairs} Boltzmann pairs of its own seed, 2 chains x (300 + "
             "300); the modes take turns, and the first run of each is left out (it compiles "
             f"in both); mean of {args.runs - 1} runs per mode. Shared: the data are "
             "arguments of programs compiled once per model and shape "
             "(`valuewalk.core.model`); own programs: the same normal prior given as a function of "
             "the run's own (`log_prior=`), so that its model equals no other.",
             "",
             "| gridworld | mode | s per run | of them compiling | rest | ratio (shared / own) |",
             "|---|---|---|---|---|---|"]
    for size in (int(s) for s in args.sizes.split(",")):
        times: dict[bool, list] = {True: [], False: []}
        for run in range(args.runs):
            for share in (True, False):
                seconds, compiling = one_run(size, args.pairs, 1000 * size + 2 * run + share,
                                             share)
                print(f"{size}x{size} run {run} {'shared' if share else 'own'}: "
                      f"{seconds:.1f} s ({compiling:.1f} s compiling)", flush=True)
                if run:
                    times[share].append((seconds, compiling))
        means = {share: np.mean(values, axis=0) for share, values in times.items()}
        for share in (False, True):
            seconds, compiling = means[share]
            ratio = f"{means[True][0] / means[False][0]:.2f}" if share else "1 (baseline)"
            mode = "shared (data as arguments)" if share else "own programs"
            lines.append(f"| {size}x{size} | {mode} | "
                         f"{seconds:.1f} | {compiling:.1f} | {seconds - compiling:.1f} | "
                         f"{ratio} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        write_section(args.out, "shared-compile", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
