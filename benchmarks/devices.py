"""Chains on one CPU device against chains split over two (what the ``valuewalk`` command does
with the exact tabular sampler's chains on a 2-core machine; :mod:`valuewalk.core.devices`).

Each job runs twice, in a fresh process each time (the device count is fixed when JAX starts):
``XLA_FLAGS=--xla_force_host_platform_device_count=1``, then ``=2``; same data, same seed, same
fixed budget. The table gives the whole process's wall seconds, the sampler's seconds (warmup
and draws), min bulk ESS and max R-hat of the rewards, seconds per effective sample and the
ratios of the one-device seconds to the two-device ones, of the whole process and of the
sampler alone. Every job splits its chains over the two devices
(``VALUEWALK_SPLIT_VMAPPED_CHAINS=1``; by default the chains of continuous ValueWalk and those
mapped one after another are split, a rule these tables are the reason for). The draws of the
two runs agree to rounding only (the module docstring of ``valuewalk.core.devices``), so their
ESS differ a little.

Jobs: ``exact-144`` (tabular, the exact target by refraction, whose chains the driver maps one
after another), ``paper-144`` (tabular, the paper's soft Jacobian-free variant, vmapped chains),
``cartpole-1`` and ``cartpole-3`` (continuous ValueWalk on CartPole, 1 and 3 trajectories,
MAMS, vmapped chains), ``lunarlander-1`` (LunarLander, 1 trajectory, NUTS, vmapped chains): split
0 of the demonstrations of issue 10's grid, ``experiments/grid/ENV.npz``, generated first by
``valuewalk demos generate --env ENV --trajectories 1000 --seed 0`` where missing, with each
environment's sampler of that grid. Both cores should be otherwise idle.

Budgets (4 chains, warmup + draws): 300 + 300 for the tabular jobs, 100 + 100 for CartPole,
50 + 50 for LunarLander (its NUTS steps are the costliest of the three environments').

Usage: python benchmarks/devices.py [--jobs exact-144,paper-144,cartpole-1,cartpole-3,lunarlander-1]
       [--out benchmarks/RESULTS.md] [--section devices]

The default jobs write section "devices"; ``--jobs cartpole-3,lunarlander-1 --section
devices-larger`` wrote the larger continuous jobs' own section, so neither run overwrites the
other's rows.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BUDGETS = {"exact-144": (300, 300), "paper-144": (300, 300), "cartpole-1": (100, 100),
           "cartpole-3": (100, 100), "lunarlander-1": (50, 50)}
DEFAULT_JOBS = "exact-144,paper-144,cartpole-1"
DEVICE_COUNTS = (1, 2)
# continuous jobs: environment, trajectories, sampler (the grid's, experiments/grid/run.sh),
# evaluation episodes of the apprentice (300, the default, for cartpole-1 as first measured;
# 10 for the larger jobs, whose 300 episodes take minutes and do not depend on the devices)
CONTROL_JOBS = {"cartpole-1": ("CartPole-v1", 1, "mams", 300),
                "cartpole-3": ("CartPole-v1", 3, "mams", 10),
                "lunarlander-1": ("LunarLander-v3", 1, "nuts", 10)}


def demos_path(env_id: str) -> str:
    return os.path.join(ROOT, "experiments", "grid", f"{env_id}.npz")


def child(job: str, warmup: int, samples: int) -> dict:
    """Run ``job`` in this process (its devices already fixed by ``XLA_FLAGS``)."""
    import jax

    import valuewalk as vw
    from valuewalk.core.diagnostics import rhat_and_ess
    from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior

    vw.enable_x64()
    if job in CONTROL_JOBS:
        from valuewalk.cli import main

        env_id, trajectories, sampler, episodes = CONTROL_JOBS[job]
        with tempfile.TemporaryDirectory() as out:
            code = main(["control", "run", "--env", env_id, "--demos", demos_path(env_id),
                         "--trajectories", str(trajectories), "--method", "valuewalk",
                         "--sampler", sampler, "--chains", "4", "--warmup", str(warmup),
                         "--samples", str(samples), "--episodes", str(episodes),
                         "--no-progress", "--out", out])
            if code != 0:
                raise SystemExit(code)
            metrics = json.load(open(os.path.join(out, "metrics.json")))
        sampler_s, ess, rhat = (metrics["fit_time_s"], metrics["min_ess_reward"],
                                metrics["max_rhat_reward"])
    else:
        mdp, reward = vw.tabular.gridworld(12)
        demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 142, 1.0, seed=0)
        options = ({} if job == "exact-144" else
                   dict(policy="soft", policy_temperature=10.0, jacobian=False))
        data = sample_posterior(
            mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
            vw.tabular.ValueWalkConfig(**options),
            chains=vw.ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=0,
                                  progress=False))
        sampler_s = float(data.posterior.attrs["sampling_time"])
        rhat, ess = rhat_and_ess(data)
    return {"sampler_s": float(sampler_s),
            "min_ess": float(ess), "max_rhat": float(rhat),
            "devices": jax.local_device_count()}


def run_job(job: str, devices: int) -> dict:
    environment = {**os.environ, "VALUEWALK_SPLIT_VMAPPED_CHAINS": "1",
                   "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, __file__, "--child", job], capture_output=True,
                          text=True, env=environment)
    if done.returncode != 0:
        raise SystemExit(f"{job} on {devices} device(s) failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return {**result, "process_s": time.perf_counter() - start}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default=DEFAULT_JOBS)
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    parser.add_argument("--section", default="devices",
                        help="the section of --out this run rewrites (default: devices)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, *BUDGETS[args.child])))
        return 0
    sys.path.insert(0, HERE)
    from speed import _cpu_model

    from valuewalk.core.sections import write_section

    unknown = set(args.jobs.split(",")) - set(BUDGETS)
    if unknown:
        parser.error(f"unknown jobs {sorted(unknown)}; choose from {', '.join(BUDGETS)}")
    for env_id in {CONTROL_JOBS[job][0] for job in args.jobs.split(",") if job in CONTROL_JOBS}:
        if not os.path.exists(demos_path(env_id)):
            subprocess.run([sys.executable, "-m", "valuewalk", "demos", "generate", "--env",
                            env_id, "--trajectories", "1000", "--seed", "0", "--no-progress",
                            "--out", demos_path(env_id)], check=True)
    rows = ["| job | warmup + draws | devices | process s | sampler s | min bulk ESS | max R-hat "
            "| s / ESS | one device / this | on sampler s |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for job in args.jobs.split(","):
        baseline = sampler_baseline = None
        for devices in DEVICE_COUNTS:
            result = run_job(job, devices)
            if result["devices"] != devices:
                raise SystemExit(f"{job}: asked for {devices} devices, JAX had "
                                 f"{result['devices']}")
            baseline = baseline or result["process_s"]
            sampler_baseline = sampler_baseline or result["sampler_s"]
            warmup, samples = BUDGETS[job]
            rows.append(f"| {job} | {warmup} + {samples} | {devices} | "
                        f"{result['process_s']:.1f} | {result['sampler_s']:.1f} | "
                        f"{result['min_ess']:.0f} | "
                        f"{result['max_rhat']:.3f} | "
                        f"{result['process_s'] / result['min_ess']:.3f} | "
                        f"{baseline / result['process_s']:.2f}x | "
                        f"{sampler_baseline / result['sampler_s']:.2f}x |")
            print(rows[-1], flush=True)
    import platform

    import jax

    title = "## Chains on one CPU device or split over two"
    if args.section != "devices":
        title += f": {', '.join(args.jobs.split(','))}"
    section_option = "" if args.section == "devices" else f" --section {args.section}"
    table = "\n".join([
        title,
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {_cpu_model()}, Python "
        f"{platform.python_version()}, jax {jax.__version__}. Date: {time.strftime('%Y-%m-%d')}. "
        f"Command: `python benchmarks/devices.py --jobs {args.jobs}{section_option}`. 4 "
        "chains, a fixed budget: short runs, so the R-hat and ESS columns say only that both "
        "runs are alike, not that either has converged by the usual rule. Process seconds "
        "include start-up, "
        "the MAP and compilation. Every job splits its chains over both devices "
        "(`VALUEWALK_SPLIT_VMAPPED_CHAINS=1`); both cores otherwise idle.",
        "",
        *rows])
    write_section(args.out, args.section, table)
    print(f"wrote section {args.section!r} of {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
