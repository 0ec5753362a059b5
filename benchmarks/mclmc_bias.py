"""Unadjusted MCLMC on continuous ValueWalk: its bias on the reward marginals against a long
NUTS run, and its speed beside MAMS and NUTS (issue 10, item 2).

Unadjusted MCLMC has no Metropolis correction, so it may only be used where its bias is
measured negligible. For each problem (the first ones of ``continuous_samplers.py``: CartPole
with 1 trajectory, Acrobot with 3), this runs

* a long NUTS reference (``--reference`` warmup,draws per chain),
* unadjusted MCLMC (``--mclmc``; one draw per decoherence length ``L``),
* MAMS (``--mams``, its default settings), the adjusted sampler it would replace,

all with ``CHAINS`` chains from the same MAP starts. Per reward at the stored evaluation points
and per sampler, the gap to the reference is ``|mean - mean_ref|`` over the combined Monte
Carlo standard error (and the same for the sd), and the bias in units of the reference's
posterior sd. A sampler's bias counts as negligible when its largest gap is at most 4 (not
detectable at this precision) and its largest bias below 0.1 posterior sd; the reference
itself must have converged (R-hat <= 1.01, ESS >= 400) for the row to mean anything.

Usage: python benchmarks/mclmc_bias.py [--problems cartpole,acrobot] [--reference 500,3000]
       [--mclmc 200,3000] [--mams 1000,2000] [--energy-variances 5e-4,1e-4]
       [--out benchmarks/RESULTS.md]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import arviz as az
import numpy as np
from speed import machine

import valuewalk as vw
from valuewalk.continuous.experts import generate_demonstrations
from valuewalk.continuous.presets import PRESETS
from valuewalk.continuous.valuewalk import sample_continuous
from valuewalk.core.diagnostics import rhat_and_ess
from valuewalk.core.kernels.mams import MAMSConfig
from valuewalk.core.kernels.mclmc import MCLMCConfig
from valuewalk.core.sections import write_section
from valuewalk.data.transitions import training_and_test

CHAINS = 4
MAX_GAP, MAX_BIAS_SD = 4.0, 0.1
PROBLEMS = {  # name -> (environment, demonstrations generated, trajectories kept)
    "cartpole": ("CartPole-v1", 110, 1),
    "acrobot": ("Acrobot-v1", 115, 3),
}


def problem(name: str):
    env_id, generated, kept = PROBLEMS[name]
    data = generate_demonstrations(env_id, generated, seed=0, progress=False)
    train, _ = training_and_test(data, kept, 0, num_test=100)
    actions = {"CartPole-v1": 2, "Acrobot-v1": 3}[env_id]
    return f"{env_id}, {kept} trajector{'y' if kept == 1 else 'ies'}", train, actions, \
        PRESETS[env_id].model


def run(data, actions, model, sampler, budget):
    warmup, samples = budget
    start = time.perf_counter()
    posterior, _ = sample_continuous(
        data, actions, model, vw.ChainConfig(num_chains=CHAINS, num_warmup=warmup,
                                             num_samples=samples, seed=0, progress=False),
        sampler)
    return posterior, time.perf_counter() - start


def gaps(posterior, reference) -> dict[str, float]:
    """Largest gap (in combined MCSEs) and bias (in reference sds) over the rewards."""
    rewards = [data.posterior["reward"] for data in (posterior, reference)]
    means = [r.mean(("chain", "draw")).values for r in rewards]
    sds = [r.std(("chain", "draw")).values for r in rewards]
    mcse_mean = [az.mcse(d, var_names=["reward"], method="mean")["reward"].values
                 for d in (posterior, reference)]
    mcse_sd = [az.mcse(d, var_names=["reward"], method="sd")["reward"].values
               for d in (posterior, reference)]
    return {
        "gap_mean": float(np.max(np.abs(means[0] - means[1]) / np.hypot(*mcse_mean))),
        "gap_sd": float(np.max(np.abs(sds[0] - sds[1]) / np.hypot(*mcse_sd))),
        "bias_mean_sd": float(np.max(np.abs(means[0] - means[1]) / sds[1])),
        "bias_sd_sd": float(np.max(np.abs(sds[0] - sds[1]) / sds[1])),
    }


def row_of(problem_name, sampler_name, budget, posterior, seconds, reference=None) -> dict:
    rhat, ess = rhat_and_ess(posterior)
    stats = posterior.sample_stats
    per_step = 1 if sampler_name == "NUTS" else 2
    row = {"problem": problem_name, "sampler": sampler_name, "budget": f"{budget[0]} + "
           f"{budget[1]}", "ess": ess, "rhat": rhat, "seconds": seconds,
           "s_per_ess": seconds / max(ess, 1e-9),
           "gradients": float(stats["n_steps"].mean()) * per_step}
    if "energy_variance" in stats:
        row["energy_variance"] = float(np.median(stats["energy_variance"].values))
    if reference is not None:
        row.update(gaps(posterior, reference))
    return row


def section(rows, args) -> str:
    lines = [
        "## Unadjusted MCLMC: bias against a long NUTS run (`python benchmarks/mclmc_bias.py`)",
        "",
        f"Machine: {machine()}. Date: {time.strftime('%Y-%m-%d')}. Command: `python "
        f"benchmarks/mclmc_bias.py --problems {args.problems} --reference {args.reference} "
        f"--mclmc {args.mclmc} --mams {args.mams} --energy-variances {args.energy_variances}`. "
        f"{CHAINS} chains from the same MAP starts, "
        "seed 0, the rewards at the stored evaluation points. Gap: largest |difference from "
        "the NUTS reference| of a reward's posterior mean (sd) over the combined MCSE; bias: "
        "the same difference in reference posterior sds. Negligible: gap <= 4 and bias < 0.1 "
        "sd for both. Wall seconds include the MAP fits, warmup and draws.",
        "",
        "| problem | sampler | warmup + draws | gradients / draw | min ESS | max R-hat | "
        "wall s | s / ESS | gap mean | gap sd | bias mean (sd) | bias sd (sd) | "
        "energy var | bias negligible |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        reference = "gap_mean" not in row
        negligible = "reference" if reference else (
            "yes" if max(row["gap_mean"], row["gap_sd"]) <= MAX_GAP
            and max(row["bias_mean_sd"], row["bias_sd_sd"]) < MAX_BIAS_SD else "**no**")
        if reference and (row["rhat"] > 1.01 or row["ess"] < 400):
            negligible = "reference **NOT CONVERGED**"
        cells = ["—"] * 4 if reference else [
            f"{row['gap_mean']:.1f}", f"{row['gap_sd']:.1f}", f"{row['bias_mean_sd']:.3f}",
            f"{row['bias_sd_sd']:.3f}"]
        energy = f"{row['energy_variance']:.1e}" if "energy_variance" in row else "—"
        lines.append(
            f"| {row['problem']} | {row['sampler']} | {row['budget']} | {row['gradients']:.0f} "
            f"| {row['ess']:.0f} | {row['rhat']:.3f} | {row['seconds']:.0f} | "
            f"{row['s_per_ess']:.3f} | {' | '.join(cells)} | {energy} | {negligible} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="cartpole,acrobot")
    parser.add_argument("--reference", default="500,3000", help="NUTS warmup,draws per chain")
    parser.add_argument("--mclmc", default="200,3000", help="MCLMC warmup,draws per chain")
    parser.add_argument("--mams", default="1000,2000", help="MAMS warmup,draws per chain")
    parser.add_argument("--energy-variances", default="5e-4",
                        help="MCLMC rows, one per desired energy variance per dimension")
    parser.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "RESULTS.md"))
    args = parser.parse_args(argv)
    vw.enable_x64()

    def budget(text):
        return tuple(int(x) for x in text.split(","))

    rows = []
    for name in args.problems.split(","):
        title, data, actions, model = problem(name)
        reference, seconds = run(data, actions, model, vw.NUTSConfig(), budget(args.reference))
        rows.append(row_of(title, "NUTS", budget(args.reference), reference, seconds))
        mclmc = [(f"MCLMC, unadjusted, energy var {variance:g}",
                  MCLMCConfig(desired_energy_variance=variance), args.mclmc)
                 for variance in (float(v) for v in args.energy_variances.split(","))]
        for label, sampler, spec in (*mclmc, ("MAMS", MAMSConfig(), args.mams)):
            posterior, seconds = run(data, actions, model, sampler, budget(spec))
            rows.append(row_of(title, label, budget(spec), posterior, seconds, reference))
            print(rows[-1], flush=True)
        if args.out:
            write_section(args.out, "mclmc bias", section(rows, args))
    print(section(rows, args))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
