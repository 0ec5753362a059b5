"""Tables of the continuous-control sweeps, next to the paper's numbers.

Reads ``experiments/<env>/results.csv`` (written by ``valuewalk control sweep``) and rewrites the
section between the markers of ``experiments/README.md``.

Usage: python experiments/summarize.py
"""

from __future__ import annotations

import os

import pandas as pd

from valuewalk.core.sections import write_section

HERE = os.path.dirname(os.path.abspath(__file__))
COUNTS = (1, 3, 7, 10, 15)
ENVIRONMENTS = (("CartPole-v1", "cartpole"), ("Acrobot-v1", "acrobot"),
                ("LunarLander-v3", "lunarlander"))
PAPER = {  # the authors' notebook, trajectories 1 / 3 / 7 / 10 / 15 (their PPO experts)
    "CartPole-v1": {"valuewalk": (467, 493, 500, 500, 495), "avril": (382, 435, 425, 438, 499),
                    "bc": (175, 311, 412, 466, 499)},
    "Acrobot-v1": {"valuewalk": (-88.8, -86.1, -86.7, -85.0, -85.3),
                   "avril": (-296, -149, -97, -91, -90), "bc": (-157, -93, -92, -90, -85)},
    "LunarLander-v3": {"valuewalk": (-171, 136, 255, 262, 263),
                       "avril": (-121, 109, 201, 226, 239), "bc": (-35, 174, 227, 242, 241)},
}
METHODS = ("valuewalk", "avril", "bc")


def read_results(path: str) -> pd.DataFrame:
    """A sweep's results.csv (sweeps before the rename wrote ``min_bulk_ess_reward``)."""
    return pd.read_csv(path).rename(columns={"min_bulk_ess_reward": "min_ess_reward"})


def cell(values: pd.Series, digits: int) -> str:
    if values.empty:
        return "—"
    if len(values) == 1:
        return f"{values.iloc[0]:.{digits}f}"
    return f"{values.mean():.{digits}f} ± {values.std(ddof=1):.{digits}f}"


def table(results: pd.DataFrame, column: str, digits: int, paper: dict | None) -> list[str]:
    lines = ["| method | " + " | ".join(f"n = {n}" for n in COUNTS) + " |",
             "|---|" + "---|" * len(COUNTS)]
    for method in METHODS:
        rows = results[results["method"] == method]
        cells = [cell(rows[rows["trajectories"] == n][column], digits) for n in COUNTS]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
        if paper is not None:
            lines.append(f"| {method}, paper | " + " | ".join(str(v) for v in paper[method])
                         + " |")
    return lines


def section() -> str:
    lines = []
    for env_id, directory in ENVIRONMENTS:
        path = os.path.join(HERE, directory, "results.csv")
        if not os.path.exists(path):
            continue
        results = read_results(path)
        splits = results["split"].nunique()
        expert = results["expert_train_return"].mean()
        lines += [f"### {env_id} ({splits} split{'s' if splits > 1 else ''}; "
                  f"mean ± sd over splits)\n",
                  f"Mean return of the apprentice over {int(results['episodes'].iloc[0])} "
                  f"episodes (expert's training trajectories: {expert:.1f} on average):\n"]
        lines += table(results, "mean_return", 1, PAPER[env_id])
        lines += ["", "Held-out log-likelihood of the expert's actions (higher is better):\n"]
        lines += table(results, "test_log_likelihood", 3, None)
        lines += ["", "Predictive entropy on the held-out states:\n"]
        lines += table(results, "predictive_entropy", 3, None)
        vw = results[results["method"] == "valuewalk"]
        if not vw.empty:
            lines += ["", "ValueWalk sampler diagnostics (median over jobs): "
                      f"leapfrog steps per draw {vw['leapfrog_per_draw'].median():.0f}, "
                      f"min bulk ESS of the rewards {vw['min_ess_reward'].median():.1f}, "
                      f"max R-hat {vw['max_rhat_reward'].median():.2f}, "
                      f"fit time {vw['fit_time_s'].median():.0f} s "
                      f"(longest {vw['fit_time_s'].max():.0f} s), "
                      f"divergences {int(vw['divergences'].sum())} in all."]
        lines.append("")
    return "\n".join(lines)


CHECKS = (("Acrobot-v1", "acrobot", "acrobot_longer"),
          ("LunarLander-v3", "lunarlander", "lunarlander_longer"))


def budget_checks() -> str:
    """ValueWalk jobs rerun with a longer budget next to the sweep's job on the same data."""
    lines = ["### Budget check: the same ValueWalk jobs with a longer budget\n",
             "| environment | n | split | chains x (warmup + draws), max depth | return | "
             "held-out log-lik. | min ESS | max R-hat | fit s |",
             "|---|---|---|---|---|---|---|---|---|"]
    found = False
    for env_id, sweep_dir, check_dir in CHECKS:
        path = os.path.join(HERE, check_dir, "results.csv")
        if not os.path.exists(path):
            continue
        found = True
        checks = read_results(path)
        sweep = read_results(os.path.join(HERE, sweep_dir, "results.csv"))
        sweep = sweep[sweep["method"] == "valuewalk"]
        for _, check in checks.iterrows():
            same = sweep[(sweep["trajectories"] == check["trajectories"])
                         & (sweep["split"] == check["split"])]
            for _, row in pd.concat([same, check.to_frame().T]).iterrows():
                lines.append(
                    f"| {env_id} | {int(row['trajectories'])} | {int(row['split'])} | "
                    f"{int(row['num_chains'])} x ({int(row['num_warmup'])} + "
                    f"{int(row['num_samples'])}), {int(row['max_tree_depth'])} | "
                    f"{float(row['mean_return']):.1f} | "
                    f"{float(row['test_log_likelihood']):.3f} | "
                    f"{float(row['min_ess_reward']):.1f} | "
                    f"{float(row['max_rhat_reward']):.3f} | {float(row['fit_time_s']):.0f} |")
    return "\n".join(lines) + "\n" if found else ""


def main() -> None:
    text = section() + budget_checks()
    write_section(os.path.join(HERE, "README.md"), "results", text)
    print(text)


if __name__ == "__main__":
    main()
