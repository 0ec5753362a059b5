"""Figures 2 and 3 from a sweep's results table; nothing here runs inference."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def control_figures(table, out_dir: str, random_returns: dict | None = None) -> list[str]:
    """The paper's Figures 2 and 3 from a sweep's ``results.csv`` table, one file per env.

    Figure 2: mean return against the number of trajectories per method (mean +- sd over
    splits), with the expert's (the training demonstrations' mean return) and, when
    ``random_returns`` (env id -> return) gives one, a random policy's return. Figure 3:
    held-out log-likelihood and predictive entropy with their 90% bootstrap intervals
    (averaged over splits).
    """
    paths = []
    colors = {"valuewalk": "tab:blue", "avril": "tab:orange", "bc": "tab:green"}
    for env_id, env_rows in table.groupby("env_id"):
        grouped = env_rows.groupby(["method", "trajectories"])
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for method, rows in grouped["mean_return"].agg(["mean", "std"]).groupby(level=0):
            counts = rows.index.get_level_values(1).to_numpy()
            mean, spread = rows["mean"].to_numpy(), np.nan_to_num(rows["std"].to_numpy())
            ax.plot(counts, mean, "o-", color=colors.get(method), label=method)
            ax.fill_between(counts, mean - spread, mean + spread, color=colors.get(method),
                            alpha=0.2)
        ax.axhline(float(env_rows["expert_train_return"].mean()), color="black", ls="--", lw=1,
                   label="expert")
        if random_returns and env_id in random_returns:
            ax.axhline(random_returns[env_id], color="grey", ls=":", lw=1, label="random")
        ax.set_xlabel("number of expert trajectories")
        ax.set_ylabel("apprentice return")
        ax.set_title(env_id)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(out_dir, f"{env_id}_returns.png")
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)

        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
        for ax, metric, label in ((axes[0], "test_log_likelihood", "held-out log-likelihood"),
                                  (axes[1], "predictive_entropy", "predictive entropy")):
            means = grouped[[metric, f"{metric}_ci_low", f"{metric}_ci_high"]].mean()
            for method, rows in means.groupby(level=0):
                counts = rows.index.get_level_values(1).to_numpy()
                ax.plot(counts, rows[metric], "o-", color=colors.get(method), label=method)
                ax.fill_between(counts, rows[f"{metric}_ci_low"], rows[f"{metric}_ci_high"],
                                color=colors.get(method), alpha=0.2)
            ax.set_xlabel("number of expert trajectories")
            ax.set_ylabel(label)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{env_id}: held-out metrics (90% bootstrap intervals)")
        fig.tight_layout()
        path = os.path.join(out_dir, f"{env_id}_held_out.png")
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths
