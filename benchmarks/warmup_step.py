"""NUTS's warmup as the draws' own compiled step (the library: ``Tuning.parameters`` and
``adapt`` around the sampling program, one host call an iteration) against the fused tuning
chunk (a program of its own holding a second copy of the NUTS step), taking turns.

Each run is ValueWalk's exact posterior on the SIZE x SIZE gridworld from PAIRS Boltzmann
pairs (2 chains x (WARMUP + DRAWS)), in a fresh process without a persistent compilation
cache, so that each compiles all of its programs, as a user's first run does. Per mode and
size, the mean over RUNS runs of: seconds of the run, of them in XLA's compiler (JAX's
``backend_compile`` events), the warmup's and the draws' seconds (the posterior's
``warmup_time``, compiling included); the ratio is of the run seconds, two-part over fused.
Writes the section "warmup-step" of RESULTS.md.

    python benchmarks/warmup_step.py --sizes 3,12 --runs 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

RUN = """
import collections, json, os, sys, time
import jax
compiling = collections.Counter()
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **_: compiling.update(
        {{"s": duration}} if event.endswith("backend_compile_duration") else {{}}))
import valuewalk as vw
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.core.kernels import nuts

vw.enable_x64()
if {fused}:  # the fused tuning chunk: the tuning without its two parts
    window_tuning = nuts._window_tuning
    nuts._window_tuning = lambda *args, two_parts: window_tuning(*args, two_parts=False)
mdp, reward = vw.tabular.gridworld({size})
demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs={pairs}, rationality=1.0,
                                            seed=0)
chains = vw.ChainConfig(num_chains=2, num_warmup={warmup}, num_samples={draws},
                        progress=False)
start = time.perf_counter()
posterior = sample_posterior(mdp, demos, vw.tabular.ModelConfig(), chains=chains)
print(json.dumps(dict(seconds=time.perf_counter() - start, compiling=compiling["s"],
                      warmup=posterior.posterior.attrs["warmup_time"],
                      draws=posterior.posterior.attrs["sampling_time"]
                      - posterior.posterior.attrs["warmup_time"])))
"""


def one_run(size: int, pairs: int, warmup: int, draws: int, fused: bool) -> dict:
    environment = {key: value for key, value in os.environ.items()
                   if not key.startswith("JAX_COMPILATION_CACHE")}
    environment["OPENBLAS_NUM_THREADS"] = "1"
    done = subprocess.run([sys.executable, "-c", RUN.format(
        size=size, pairs=pairs, warmup=warmup, draws=draws, fused=fused)],
        capture_output=True, text=True, env=environment, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,12")
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--runs", type=int, default=2, help="runs per mode and size")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    lines = ["## NUTS's warmup on the draws' own step (`python benchmarks/warmup_step.py "
             f"--sizes {args.sizes} --runs {args.runs}`)", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, "
             f"{platform.python_version()}. Each run: ValueWalk's exact posterior on the "
             f"gridworld from {args.pairs} Boltzmann pairs, 2 chains x ({args.warmup} + "
             f"{args.draws}), in a fresh process with no persistent compilation cache; the "
             f"modes take turns; mean of {args.runs} runs per mode. Two-part: the warmup's "
             "iterations run the draws' compiled step between `Tuning.parameters` and "
             "`Tuning.adapt` (the library); fused: the tuning chunk, a program of its own.",
             "",
             "| gridworld | mode | s per run | of them compiling | warmup s | draws s "
             "| ratio (two-part / fused) |", "|---|---|---|---|---|---|---|"]
    for size in (int(s) for s in args.sizes.split(",")):
        results: dict[bool, list] = {True: [], False: []}
        for run in range(args.runs):
            for fused in (True, False):
                result = one_run(size, args.pairs, args.warmup, args.draws, fused)
                print(f"{size}x{size} run {run} {'fused' if fused else 'two-part'}: "
                      f"{json.dumps(result)}", flush=True)
                results[fused].append([result[k] for k in ("seconds", "compiling", "warmup",
                                                             "draws")])
        means = {fused: np.mean(values, axis=0) for fused, values in results.items()}
        for fused in (True, False):
            seconds, compiling, warmup, draws = means[fused]
            ratio = "1 (baseline)" if fused else f"{means[False][0] / means[True][0]:.2f}"
            lines.append(f"| {size}x{size} | {'fused' if fused else 'two-part'} | "
                         f"{seconds:.1f} | {compiling:.1f} | {warmup:.1f} | {draws:.1f} | "
                         f"{ratio} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        from valuewalk.core.sections import write_section

        write_section(args.out, "warmup-step", table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
