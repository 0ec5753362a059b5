"""Tables of issue 10's grid and issue 40's rerun, next to the paper's numbers.

Reads ``experiments/grid/<env>/results.csv`` (AVRIL, BC, EDM and ValueWalk with the paper's
network, written by ``valuewalk control sweep``) and ``experiments/grid/<env>/default/results.csv``
(ValueWalk with the default Q-model of the environment's preset, issue 40), rewrites the section
between the markers of ``experiments/grid/README.md`` and redraws ``<env>/<env>_returns.png``
(Figure 2) and ``<env>/<env>_held_out.png`` (Figure 3) from both: per environment the return,
held-out log-likelihood and entropy (5-split means ± sd, with the number of splits in), every
ValueWalk job's convergence, the goals and speed targets, and the compute spent.

Usage: python experiments/grid/summarize.py
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pandas as pd

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
from summarize import COUNTS, ENVIRONMENTS, PAPER, cell, read_results  # noqa: E402

from valuewalk.continuous.plots import control_figures, unconverged_jobs  # noqa: E402
from valuewalk.core.sections import write_section  # noqa: E402

# "valuewalk": the default Q-model (issue 40's rerun, ENV/default/); the paper's network is the
# row of issue 10's grid
NETWORK = "valuewalk, paper's network"
METHODS = ("valuewalk", NETWORK, "avril", "bc", "edm")
NUM_SPLITS = 5
JOBS = len(ENVIRONMENTS) * len(COUNTS) * NUM_SPLITS * len(METHODS)
# speed targets: fit seconds of one converged ValueWalk job, per trajectory count; the default
# Q-model's are issue 40's (at R-hat <= 1.01, ESS >= 400), the network's issue 10's (1.05, 100)
TARGET_SECONDS = {
    "valuewalk": {"Acrobot-v1": dict.fromkeys(COUNTS, 60), "CartPole-v1": {15: 300},
                  "LunarLander-v3": {15: 900}},
    NETWORK: {"Acrobot-v1": dict.fromkeys(COUNTS, 120), "CartPole-v1": {15: 600},
              "LunarLander-v3": {15: 2700}}}
RULES = {"valuewalk": "R-hat ≤ 1.01 and ESS ≥ 400, at most 30 minutes a job",
         NETWORK: "R-hat ≤ 1.05 and ESS ≥ 100, at most 45 minutes a job"}
COLORS = {NETWORK: "tab:purple"}


def grid_results(directory: str) -> pd.DataFrame | None:
    """Issue 10's results of ``directory`` with its ValueWalk rows renamed ``NETWORK``, and
    the default Q-model's rows (``directory/default``) as ``valuewalk``; None if neither."""
    tables = []
    path = os.path.join(HERE, directory, "results.csv")
    if os.path.exists(path):
        grid = read_results(path)
        grid["method"] = grid["method"].replace({"valuewalk": NETWORK})
        tables.append(grid)
    path = os.path.join(HERE, directory, "default", "results.csv")
    if os.path.exists(path):
        tables.append(read_results(path))
    return pd.concat(tables, ignore_index=True) if tables else None


def count_unconverged(jobs: pd.DataFrame) -> int:
    """How many of ``jobs`` stopped at their budget unconverged (rows without the column,
    the baselines, count as converged)."""
    return int(unconverged_jobs(jobs).sum())


def table(results: pd.DataFrame, column: str, digits: int, paper: dict | None) -> list[str]:
    lines = ["| method | " + " | ".join(f"n = {n}" for n in COUNTS) + " |",
             "|---|" + "---|" * len(COUNTS)]
    for method in METHODS:
        rows = results[results["method"] == method]
        cells = []
        for n in COUNTS:
            jobs = rows[rows["trajectories"] == n]
            values = jobs[column]
            text = cell(values, digits)
            if len(values) not in (0, NUM_SPLITS):
                text += f" ({len(values)} split{'s' if len(values) > 1 else ''})"
            unconverged = count_unconverged(jobs)
            if unconverged:
                text += f" **({unconverged} NOT CONVERGED)**"
            cells.append(text)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
        if paper is not None and method in paper:
            lines.append(f"| {method}, paper | " + " | ".join(str(v) for v in paper[method])
                         + " |")
    return lines


def warmup_note(job: pd.Series) -> str:
    """" (warmup cut at k of N)" where the time budget ended the job's warmup, else "" (jobs
    from before ``warmup_done`` was recorded ran whole warmups)."""
    done = job.get("warmup_done")
    if done is None or pd.isna(done) or int(done) >= int(job["num_warmup"]):
        return ""
    return f" (warmup cut at {int(done)} of {int(job['num_warmup'])})"


def chain_devices(job: pd.Series) -> int:
    """The CPU devices the job's chains were split over (jobs from before ``chain_devices``
    was recorded, 2026-12-18, ran every chain on one device)."""
    devices = job.get("chain_devices")
    return 1 if devices is None or pd.isna(devices) else int(devices)


def pieces_note(job: pd.Series) -> str:
    """" (in pieces)" where the job was resumed from its checkpoint (its fit seconds then add
    the earlier invocations'), else ""."""
    resumed = job.get("resumed_time_s")
    return "" if resumed is None or pd.isna(resumed) or resumed <= 0 else " (in pieces)"


def convergence(results: pd.DataFrame, method: str) -> list[str]:
    jobs = results[results["method"] == method].sort_values(["split", "trajectories"])
    lines = ["| n | split | Q-model | sampler | converged | max R-hat | min ESS | "
             "draws per chain | gradients | devices | fit s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, job in jobs.iterrows():
        q_model = job.get("q_model")
        lines.append(
            f"| {int(job['trajectories'])} | {int(job['split'])} | "
            f"{'mlp' if q_model is None or pd.isna(q_model) else q_model} | {job['sampler']} | "
            f"{'yes' if job['converged'] else '**NOT CONVERGED**'}{warmup_note(job)} | "
            f"{job['max_rhat_reward']:.3f} | {job['min_ess_reward']:.0f} | "
            f"{int(job['num_draws'])} | {int(job['gradient_evaluations_sampling']):,} | "
            f"{chain_devices(job)} | {job['fit_time_s']:.0f}{pieces_note(job)} |")
    return lines


def goals(env_id: str, results: pd.DataFrame) -> list[str]:
    """The issue's goals, checked on the counts whose 5 splits are all in."""
    lines = []
    for n, paper_value in zip(COUNTS, PAPER[env_id]["valuewalk"], strict=True):
        at_n = results[results["trajectories"] == n]
        per_method = {m: at_n[at_n["method"] == m] for m in METHODS}
        if any(len(rows) < NUM_SPLITS for rows in per_method.values()):
            lines.append(f"- n = {n}: not all splits of every method are in yet.")
            continue
        vw = per_method["valuewalk"]  # the default Q-model
        returns = vw["mean_return"].to_numpy()
        standard_error = returns.std(ddof=1) / np.sqrt(len(returns))
        at_paper = returns.mean() >= paper_value - 2 * max(standard_error, 1e-9)
        likelihoods = {m: rows["test_log_likelihood"].mean() for m, rows in per_method.items()}
        best = max(likelihoods, key=likelihoods.get)
        line = (f"- n = {n}: ValueWalk return {returns.mean():.1f} ± {standard_error:.1f} (SE) "
                f"against the paper's {paper_value}: "
                f"{'at or above' if at_paper else '**below**'} within 2 SE; the best held-out "
                f"log-likelihood is {best}'s ({likelihoods[best]:.3f})")
        if best != "valuewalk":
            vw_likelihood = vw["test_log_likelihood"].to_numpy()
            best_likelihood = per_method[best]["test_log_likelihood"].to_numpy()
            gap = likelihoods[best] - likelihoods["valuewalk"]
            gap_error = np.sqrt(vw_likelihood.var(ddof=1) / len(vw_likelihood)
                                + best_likelihood.var(ddof=1) / len(best_likelihood))
            line += (f" (**not ValueWalk**: {likelihoods['valuewalk']:.4f}, behind by {gap:.4f}, "
                     f"{gap / max(gap_error, 1e-12):.1f} SE of the difference)")
        if env_id == "LunarLander-v3" and n >= 3:
            bc = per_method["bc"]["mean_return"].mean()
            level = returns.mean() >= bc - 2 * standard_error
            line += f"; against BC ({bc:.1f}): {'level or ahead' if level else '**behind**'}"
        unconverged = count_unconverged(vw)
        if unconverged:  # its splits' means include chains that stopped at the budget
            line += f" ({unconverged} of {len(vw)} ValueWalk jobs **NOT CONVERGED**)"
        lines.append(line + ".")
    return lines


def speed_targets(env_id: str, results: pd.DataFrame, method: str) -> list[str]:
    """The speed targets of ``method`` on ``env_id``: per count with a target, how many jobs
    converged, how many within the target, and the fastest converged job's fit seconds over
    the target and the slowest's."""
    lines = ["| n | target | converged | fit s, converged jobs | met by | fastest converged / "
             "target |", "|---|---|---|---|---|---|"]
    for n, seconds in TARGET_SECONDS[method][env_id].items():
        jobs = results[(results["method"] == method) & (results["trajectories"] == n)]
        converged = jobs[~unconverged_jobs(jobs)]
        fit = converged["fit_time_s"]
        span = f"{fit.min():.0f}–{fit.max():.0f}" if len(fit) else "—"
        ratio = f"{fit.min() / seconds:.2f}x" if len(fit) else "none converged"
        lines.append(f"| {n} | {seconds / 60:.0f} min | {len(converged)} of {len(jobs)} | {span} "
                     f"| {int((fit <= seconds).sum())} of {len(jobs)} | {ratio} |")
    return lines


def section() -> str:
    lines = []
    total_seconds, finished = 0.0, 0
    for env_id, directory in ENVIRONMENTS:
        results = grid_results(directory)
        if results is None:
            lines += [f"### {env_id}\n", "Not started.\n"]
            continue
        draw_figures(results, directory)
        finished += len(results)
        total_seconds += results["wall_time_s"].sum()
        expert = results["expert_train_return"].mean()
        lines += [f"### {env_id} ({results['split'].nunique()} of {NUM_SPLITS} splits in; "
                  "mean ± sd over splits)\n",
                  f"Mean return of the apprentice over {int(results['episodes'].iloc[0])} "
                  f"episodes (expert's training trajectories: {expert:.1f} on average):\n"]
        lines += table(results, "mean_return", 1, PAPER[env_id])
        lines += ["", "Held-out log-likelihood of the expert's actions (higher is better):\n"]
        lines += table(results, "test_log_likelihood", 3, None)
        lines += ["", "Predictive entropy on the held-out states:\n"]
        lines += table(results, "predictive_entropy", 3, None)
        for method in ("valuewalk", NETWORK):
            label = "the default Q-model" if method == "valuewalk" else "the paper's network"
            lines += ["", f"ValueWalk with {label}, convergence job by job (rewards at the "
                          f"evaluation points; the rule is {RULES[method]}):\n"]
            lines += convergence(results, method)
            lines += ["", f"Speed target of ValueWalk with {label} (a converged job's fit "
                          "seconds on a 2-core machine; jobs with 1 device ran pinned to one "
                          "core, two at a time):\n"]
            lines += speed_targets(env_id, results, method)
        lines += ["", "Goals (5-split means; ValueWalk with the default Q-model):\n"]
        lines += goals(env_id, results)
        lines.append("")
    lines.insert(0, f"{finished} of {JOBS} jobs finished; compute "
                    f"{'so far ' if finished < JOBS else ''}{total_seconds / 3600:.1f} h (the sum "
                    "of the jobs' wall times on a 2-core machine; until 2026-12-18 two jobs ran "
                    "at a time, one per core).\n")
    return "\n".join(lines)


def draw_figures(results: pd.DataFrame, directory: str) -> None:
    """Figures 2 and 3 of one environment from every method's rows (the random policy's
    return as the sweep draws it)."""
    from valuewalk.experiments.control import random_policy_return

    random_returns = {env_id: random_policy_return(env_id)
                      for env_id in results["env_id"].unique()}
    control_figures(results, os.path.join(HERE, directory), random_returns, colors=COLORS)


def main() -> None:
    text = section()
    write_section(os.path.join(HERE, "README.md"), "grid", text)
    print(text)


if __name__ == "__main__":
    main()
