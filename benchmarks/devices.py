"""Chains on one CPU device against chains split over two (what the ``valuewalk`` command does
with the exact tabular sampler's chains on a 2-core machine; :mod:`valuewalk.core.devices`).

Each job runs twice, in a fresh process each time (the device count is fixed when JAX starts):
``XLA_FLAGS=--xla_force_host_platform_device_count=1``, then ``=2``; same data, same seed, same
fixed budget. The table gives the whole process's wall seconds, the sampler's seconds (warmup
and draws), min bulk ESS and max R-hat of the rewards, seconds per effective sample and the
ratio of the one-device wall time to the two-device one. Every job splits its chains over the
two devices (``VALUEWALK_SPLIT_VMAPPED_CHAINS=1``; by default only chains mapped one after
another are split, a rule this table is the reason for). The draws of the two runs agree to
rounding only (the module docstring of ``valuewalk.core.devices``), so their ESS differ a little.

Jobs: ``exact-144`` (tabular, the exact target by refraction, whose chains the driver maps one
after another), ``paper-144`` (tabular, the paper's soft Jacobian-free variant, vmapped chains),
``cartpole-1`` (continuous ValueWalk on CartPole, 1 trajectory, MAMS, vmapped chains; the
demonstrations of issue 10's grid, ``experiments/grid/CartPole-v1.npz``, generated first by
``valuewalk demos generate --env CartPole-v1 --trajectories 1000 --seed 0`` where missing).
Section "devices" of RESULTS.md. Both cores should be otherwise idle.

Budgets (4 chains, warmup + draws): 300 + 300 for the tabular jobs, 100 + 100 for CartPole.

Usage: python benchmarks/devices.py [--jobs exact-144,paper-144,cartpole-1]
       [--out benchmarks/RESULTS.md]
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
BUDGETS = {"exact-144": (300, 300), "paper-144": (300, 300), "cartpole-1": (100, 100)}
DEVICE_COUNTS = (1, 2)


CARTPOLE_DEMOS = os.path.join(ROOT, "experiments", "grid", "CartPole-v1.npz")


def child(job: str, warmup: int, samples: int) -> dict:
    """Run ``job`` in this process (its devices already fixed by ``XLA_FLAGS``)."""
    import jax

    import valuewalk as vw
    from valuewalk.core.diagnostics import rhat_and_ess

    vw.enable_x64()
    if job == "cartpole-1":
        from valuewalk.cli import main

        with tempfile.TemporaryDirectory() as out:
            code = main(["control", "run", "--env", "CartPole-v1", "--demos", CARTPOLE_DEMOS,
                         "--trajectories", "1", "--method", "valuewalk", "--sampler", "mams",
                         "--chains", "4", "--warmup", str(warmup), "--samples", str(samples),
                         "--no-progress", "--out", out])
            if code != 0:
                raise SystemExit(code)
            metrics = json.load(open(os.path.join(out, "metrics.json")))
        sampler_s, ess, rhat = (metrics["fit_time_s"], metrics["min_ess_reward"],
                                metrics["max_rhat_reward"])
    else:
        mdp, reward = vw.gridworld(12)
        demos = vw.boltzmann_demonstrations(mdp, reward, 142, 1.0, seed=0)
        options = ({} if job == "exact-144" else
                   dict(policy="soft", policy_temperature=10.0, jacobian=False))
        data = vw.sample_posterior(
            mdp, demos, vw.ModelConfig(rationality=1.0), vw.ValueWalkConfig(**options),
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
    parser.add_argument("--jobs", default=",".join(BUDGETS))
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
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
    if "cartpole-1" in args.jobs.split(",") and not os.path.exists(CARTPOLE_DEMOS):
        subprocess.run([sys.executable, "-m", "valuewalk", "demos", "generate", "--env",
                        "CartPole-v1", "--trajectories", "1000", "--seed", "0", "--no-progress",
                        "--out", CARTPOLE_DEMOS], check=True)
    rows = ["| job | warmup + draws | devices | process s | sampler s | min bulk ESS | max R-hat "
            "| s / ESS | one device / this |", "|---|---|---|---|---|---|---|---|---|"]
    for job in args.jobs.split(","):
        baseline = None
        for devices in DEVICE_COUNTS:
            result = run_job(job, devices)
            if result["devices"] != devices:
                raise SystemExit(f"{job}: asked for {devices} devices, JAX had "
                                 f"{result['devices']}")
            baseline = baseline or result["process_s"]
            warmup, samples = BUDGETS[job]
            rows.append(f"| {job} | {warmup} + {samples} | {devices} | "
                        f"{result['process_s']:.1f} | {result['sampler_s']:.1f} | "
                        f"{result['min_ess']:.0f} | "
                        f"{result['max_rhat']:.3f} | "
                        f"{result['process_s'] / result['min_ess']:.3f} | "
                        f"{baseline / result['process_s']:.2f}x |")
            print(rows[-1], flush=True)
    import platform

    import jax

    table = "\n".join([
        "## Chains on one CPU device or split over two",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {_cpu_model()}, Python "
        f"{platform.python_version()}, jax {jax.__version__}. Date: {time.strftime('%Y-%m-%d')}. "
        f"Command: `python benchmarks/devices.py --jobs {args.jobs}`. 4 chains, a fixed "
        "budget: short runs, so the R-hat and ESS columns say only that both runs are alike, "
        "not that either has converged by the usual rule. Process seconds include start-up, "
        "the MAP and compilation. Every job splits its chains over both devices "
        "(`VALUEWALK_SPLIT_VMAPPED_CHAINS=1`); both cores otherwise idle.",
        "",
        *rows])
    write_section(args.out, "devices", table)
    print(f"wrote section 'devices' of {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
