"""The Q-models of continuous ValueWalk side by side (issue 40): one table per environment.

Each row is one ``control run`` job (``valuewalk.experiments.control.run_job``): ValueWalk with the
row's Q-model on the first N trajectories of split 0 of the grid's demonstrations
(``demos generate --trajectories 1000 --seed 0``, the last 100 held out), 4 chains of NUTS
drawn until max rank-normalised split R-hat <= 1.01 and min bulk ESS >= 400 on the rewards at
the evaluation points, within ``--max-minutes`` (warmup included); then the apprentice (the
posterior-median Q) over 300 episodes and the held-out log-likelihood. A row stopped by the
budget is NOT CONVERGED.

The ``mlp`` rows (the paper's network) are not rerun here: they are read from the grid's
committed ``experiments/grid/ENV/results.csv`` (the same demonstrations, split and evaluation;
MAMS on CartPole and Acrobot, NUTS on LunarLander; their rule was R-hat <= 1.05 and ESS >= 100
within 45 minutes, looser than these rows'), and labelled so.

Rows are kept in ``benchmarks/continuous_models.json`` (by name) and skipped on the next run,
so the table is built in pieces; the section "continuous models" of RESULTS.md is rewritten
after every row. Job directories go to ``--work`` (not committed).

Usage: python benchmarks/continuous_models.py [--envs CartPole-v1,Acrobot-v1,LunarLander-v3]
       [--models features,last-layer] [--counts 1,3,7,15] [--max-minutes 20] [--rerun]
       [--sampler nuts|mams] [--weight-prior-std SD] [--splits 0,1,2,3,4]

``--splits`` runs the rows on other training splits too (split 0 is the table's; the grid,
``experiments/grid``, has the default's, the network's and the baselines' rows on all 5).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pandas as pd
from records import load_records, record_row
from speed import machine

import valuewalk as vw
from valuewalk.continuous.presets import CONVERGE_MIN_SAMPLES, CONVERGE_WARMUP, ModelChoice
from valuewalk.core.driver import ChainConfig
from valuewalk.core.sections import write_section

vw.enable_x64()

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDS = os.path.join(HERE, "continuous_models.json")
GRID = {"CartPole-v1": "cartpole", "Acrobot-v1": "acrobot", "LunarLander-v3": "lunarlander"}
WARMUP, MIN_SAMPLES = CONVERGE_WARMUP, CONVERGE_MIN_SAMPLES  # control run's --budget converge


def demonstrations(env_id: str, work: str) -> str:
    """The grid's demonstrations file for ``env_id`` (generated once into ``work``)."""
    from valuewalk.continuous.experts import generate_demonstrations
    from valuewalk.data.transitions import save_transitions

    path = os.path.join(work, f"{env_id}.npz")
    if not os.path.exists(path):
        episodes = generate_demonstrations(env_id, 1000, 0, None, progress=False)
        save_transitions(path, episodes)
    return path


def run_row(env_id: str, model: str, count: int, work: str, max_minutes: float,
            gp_lengthscale: float | None = None, sampler: str = "nuts",
            weight_prior_std: float | None = None, split: int = 0) -> dict:
    from valuewalk.experiments.control import JobConfig, run_job

    chains = ChainConfig(num_chains=4, num_warmup=WARMUP, num_samples=MIN_SAMPLES, seed=0,
                         progress=False, target_ess=400.0, max_rhat=1.01,
                         max_minutes=max_minutes)
    suffix = row_suffix(gp_lengthscale, sampler, weight_prior_std)
    out = os.path.join(work, f"{env_id}_{model}_n{count}_split{split}{suffix}")
    start = time.perf_counter()
    metrics = run_job(JobConfig(env_id=env_id, method="valuewalk",
                                demos_path=demonstrations(env_id, work), trajectories=count,
                                split=split, out_dir=out, episodes=300, seed=0,
                                chains=chains,
                                model=ModelChoice(q_model=model,
                                                  gp_lengthscale=gp_lengthscale,
                                                  weight_prior_std=weight_prior_std),
                                sampler=sampler, progress=False))
    import json

    import arviz as az

    description = json.loads(az.from_netcdf(os.path.join(out, "posterior.nc"))
                             .posterior.attrs["q_model"])
    label = model if model != "features" else (
        f"features ({description['num_features']}, l = {description['feature_lengthscale']:g})")
    if metrics.get("weight_prior_std", 1.0) != 1.0:
        label += f", weight prior sd {metrics['weight_prior_std']:g}"
    if gp_lengthscale is not None:
        label += f", GP length-scale {gp_lengthscale:g}"
    if sampler != "nuts":
        label += f" ({sampler.upper()})"
    if split:
        label += f" (split {split})"
    return {"name": row_name(env_id, model, count, suffix, split), "env_id": env_id,
            "q_model": label, "split": split,
            "gp_lengthscale": metrics["gp_lengthscale"],
            "description": description,
            "trajectories": count, "converged": metrics["converged"],
            "max_rhat": metrics["max_rhat_reward"], "min_ess": metrics["min_ess_reward"],
            "fit_s": metrics["fit_time_s"], "wall_s": time.perf_counter() - start,
            "draws_per_chain": metrics["num_draws"],
            "gradient_evaluations": metrics["gradient_evaluations_sampling"],
            "leapfrog_per_draw": metrics["leapfrog_per_draw"],
            "divergences": metrics["divergences"],
            "test_log_likelihood": metrics["test_log_likelihood"],
            "mean_return": metrics["mean_return"], "std_return": metrics["std_return"],
            "sampler": sampler,
            "rule": "R-hat <= 1.01, ESS >= 400", "budget_minutes": max_minutes,
            "against_mlp": None if (model == "mlp" or gp_lengthscale or sampler != "nuts"
                                    or weight_prior_std is not None or split)
            else against_mlp(env_id, model, count, work),
            "machine": machine()}


def row_name(env_id: str, model: str, count: int, suffix: str, split: int) -> str:
    """A row's name in the records: ``ENV:MODEL:N{suffix}``, and ``:splitK`` for K > 0."""
    return f"{env_id}:{model}:{count}{suffix}" + (f":split{split}" if split else "")


def row_suffix(gp_lengthscale: float | None, sampler: str,
               weight_prior_std: float | None = None) -> str:
    """The part of a row's name (and job directory) after ``ENV:MODEL:N`` (``_split0``)."""
    return ("" if gp_lengthscale is None else f"_gp{gp_lengthscale:g}") + (
        "" if sampler == "nuts" else f"_{sampler}") + (
        "" if weight_prior_std is None else f"_sd{weight_prior_std:g}")


def against_mlp(env_id: str, model: str, count: int, work: str) -> dict | None:
    """The row's reward posterior against the ``mlp`` row's (same points): the largest
    standardised mean difference ``|mean - mean_mlp| / sd_mlp``, the range of the sd ratios
    ``sd / sd_mlp``, and the share of the model's posterior means inside the ``mlp`` 90%
    intervals; None while no converged ``mlp`` posterior of that job is in ``work`` (the NUTS
    row's or, where NUTS did not converge, the MAMS row's: the sampler does not change the
    posterior)."""
    import arviz as az

    def rewards(name, suffix=""):
        path = os.path.join(work, f"{env_id}_{name}_n{count}_split0{suffix}", "posterior.nc")
        if not os.path.exists(path):
            return None
        posterior = az.from_netcdf(path)
        if not posterior.posterior.attrs["converged"]:
            return None
        return posterior.posterior["reward"].values.reshape(-1, posterior.posterior.sizes[
            "point"])

    reference = rewards("mlp")
    if reference is None:
        reference = rewards("mlp", "_mams")
    draws = rewards(model)
    if reference is None or draws is None:
        return None
    sd = reference.std(axis=0)
    low, high = np.quantile(reference, [0.05, 0.95], axis=0)
    mean = draws.mean(axis=0)
    ratio = draws.std(axis=0) / sd
    return {"max_standardised_mean_difference": float(np.max(np.abs(mean - reference.mean(0))
                                                             / sd)),
            "sd_ratio_min": float(ratio.min()), "sd_ratio_median": float(np.median(ratio)),
            "sd_ratio_max": float(ratio.max()),
            "mean_inside_mlp_90": float(np.mean((mean >= low) & (mean <= high)))}


def grid_rows(env_id: str, counts: list[int]) -> list[dict]:
    """The ``mlp`` rows of split 0 from the grid's committed results."""
    path = os.path.join(ROOT, "experiments", "grid", GRID[env_id], "results.csv")
    if not os.path.exists(path):
        return []
    table = pd.read_csv(path)
    table = table[(table.method == "valuewalk") & (table.split == 0)
                  & table.trajectories.isin(counts)]
    return [{"env_id": env_id, "q_model": f"mlp (grid, {row.sampler})",
             "trajectories": int(row.trajectories), "converged": bool(row.converged),
             "max_rhat": row.max_rhat_reward, "min_ess": row.min_ess_reward,
             "fit_s": row.fit_time_s, "draws_per_chain": int(row.num_draws),
             "gradient_evaluations": int(row.gradient_evaluations_sampling),
             "leapfrog_per_draw": row.leapfrog_per_draw,
             "test_log_likelihood": row.test_log_likelihood, "mean_return": row.mean_return,
             "std_return": row.std_return, "rule": "R-hat <= 1.05, ESS >= 100, 45 min"}
            for row in table.itertuples()]


def table_text(records: dict, envs: list[str], counts: list[int]) -> str:
    lines = []
    for env_id in envs:
        rows = [r for r in records.values() if r["env_id"] == env_id] + grid_rows(env_id,
                                                                                 counts)
        if not rows:
            continue
        rows.sort(key=lambda r: (r["trajectories"], r["q_model"]))
        lines += [f"### {env_id}", "",
                  "| n | Q-model | converged | fit s | max R-hat | min ESS | draws a chain | "
                  "gradient evaluations | leapfrog a draw | held-out log-lik | return (sd) | "
                  "rule |", "|" + "---|" * 12]
        for r in rows:
            status = "yes" if r["converged"] else "**NOT CONVERGED**"
            lines.append(
                f"| {r['trajectories']} | {r['q_model']} | {status} | {r['fit_s']:,.0f} | "
                f"{r['max_rhat']:.3f} | {r['min_ess']:,.0f} | {r['draws_per_chain']:,} | "
                f"{r['gradient_evaluations']:,} | {r['leapfrog_per_draw']:.1f} | "
                f"{r['test_log_likelihood']:.4f} | {r['mean_return']:.1f} "
                f"({r['std_return']:.1f}) | {r['rule']} |")
        lines.append("")
        compared = [r for r in rows if r.get("against_mlp")]
        if compared:
            lines += ["Reward posterior at the stored evaluation points against the `mlp` "
                      "row's (converged, same rule):", "",
                      "| n | Q-model | max standardised mean difference | sd ratio min / "
                      "median / max | means inside the mlp 90% interval |", "|---|---|---|---|---|"]
            for r in compared:
                c = r["against_mlp"]
                lines.append(f"| {r['trajectories']} | {r['q_model']} | "
                             f"{c['max_standardised_mean_difference']:.2f} | "
                             f"{c['sd_ratio_min']:.2f} / {c['sd_ratio_median']:.2f} / "
                             f"{c['sd_ratio_max']:.2f} | {c['mean_inside_mlp_90']:.0%} |")
            lines.append("")
    machines = sorted({r["machine"] for r in records.values()})
    return "\n".join([
        "Issue 40's model table (`python benchmarks/continuous_models.py`): ValueWalk per "
        "Q-model on split 0 of the grid's demonstrations, 4 chains of NUTS, warmup "
        f"{WARMUP}, then at least {MIN_SAMPLES} draws a chain and on until max R-hat <= 1.01 "
        "and min bulk ESS >= 400 on the rewards at the evaluation points, within the row's "
        "budget; return of the posterior-median apprentice over 300 episodes; held-out "
        "log-likelihood per pair on the 100 test trajectories. `fit s` is the whole fit "
        "(the length-scale rule's MAP fits, the MAP, the Laplace factor, compilation, warmup, "
        "draws). `features (F, l = ...)`: F random Fourier features a action, the "
        "length-scale chosen by the held-out rule. The `mlp (grid, ...)` rows are "
        "the grid's jobs of split 0 (`experiments/grid`), at the grid's looser rule; their "
        "posteriors are not kept, so the posterior comparison of issue 40's item 4 uses the "
        "`mlp` rows run here at the strict rule (`--models mlp`; `mlp (MAMS)`: the same "
        "target drawn by MAMS, `--sampler mams`, where NUTS did not converge in its budget). "
        "The comparison tables list each linear row whose `mlp` job converged. A row whose "
        "Q-model names no weight prior ran at sd 1: on LunarLander that was the preset's "
        "prior before issue 54's diagnosis; the preset takes sd 3 since (its `features` rows, "
        "the default's, on all 5 splits are the grid's, `experiments/grid`), and "
        "`--weight-prior-std` sets it for a row. `linearised`: the paper's network linearised "
        "at its MAP, every weight sampled.", "", *lines,
        f"Machine: {'; '.join(machines) or 'none recorded'}."])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="CartPole-v1,Acrobot-v1,LunarLander-v3")
    parser.add_argument("--models", default="features,last-layer",
                        help="Q-models; mlp rows run the paper's network to the same rule (run "
                             "them first: the other rows compare their posteriors with it)")
    parser.add_argument("--counts", default="1,3,7,15")
    parser.add_argument("--max-minutes", type=float, default=20.0)
    parser.add_argument("--work", default=os.path.join(ROOT, "out", "continuous_models"))
    parser.add_argument("--rerun", action="store_true", help="rerun rows already recorded")
    parser.add_argument("--gp-lengthscale", type=float, default=None,
                        help="the GP prior's length-scale of these rows (default: the preset)")
    parser.add_argument("--sampler", default="nuts", choices=("nuts", "mams"),
                        help="the rows' sampler (MAMS rows are named ..._mams; the grid ran "
                             "the paper's network with MAMS on CartPole and Acrobot)")
    parser.add_argument("--weight-prior-std", type=float, default=None,
                        help="the Q-model's weight prior sd of these rows (default: the "
                             "preset's; rows named ..._sdX)")
    parser.add_argument("--splits", default="0",
                        help="training splits of the grid's demonstrations (rows of split K > 0 "
                             "are named ...:splitK and labelled so)")
    parser.add_argument("--out", default=os.path.join(HERE, "RESULTS.md"))
    args = parser.parse_args(argv)
    envs, models = args.envs.split(","), args.models.split(",")
    counts = [int(c) for c in args.counts.split(",")]
    os.makedirs(args.work, exist_ok=True)
    records = load_records(RECORDS, "name")
    jobs = [(env_id, count, model, int(split)) for env_id in envs for count in counts
            for model in models for split in args.splits.split(",")]
    for env_id, count, model, split in jobs:
        suffix = row_suffix(args.gp_lengthscale, args.sampler, args.weight_prior_std)
        name = row_name(env_id, model, count, suffix, split)
        if name in records and not args.rerun:
            continue
        print(f"running {name}", flush=True)
        row = run_row(env_id, model, count, args.work, args.max_minutes,
                      args.gp_lengthscale, args.sampler, args.weight_prior_std, split)
        print({k: v for k, v in row.items() if k != "machine"}, flush=True)
        records = record_row(RECORDS, "name", row)
        write_section(args.out, "continuous models",
                      table_text(records, list(GRID), [1, 3, 7, 10, 15]))
    for row in list(records.values()):  # comparisons whose mlp posterior came later
        if (not row["q_model"].startswith("mlp") and "_gp" not in row["name"]
                and "_sd" not in row["name"] and not row.get("split")
                and not row.get("against_mlp")
                and os.path.isdir(args.work)):
            model = row["name"].split(":")[1]
            comparison = against_mlp(row["env_id"], model, row["trajectories"], args.work)
            if comparison is not None:
                records = record_row(RECORDS, "name", {**row, "against_mlp": comparison})
    text = table_text(records, list(GRID), [1, 3, 7, 10, 15])
    print(text)
    write_section(args.out, "continuous models", text)


if __name__ == "__main__":
    main()
