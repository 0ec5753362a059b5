"""Figures from results: the control sweep (Figures 2 and 3), the navigation heat maps and
reward slices. Nothing here runs inference."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from valuewalk.core.atomic import replacing

__all__ = [
    "unconverged_jobs", "unconverged_cells", "control_figures", "navigation_figure",
    "reward_slice_figure",
]


def _save_atomically(fig, path: str, dpi: int) -> None:
    """Two sweeps collecting into one directory never leave a half-written figure."""
    with replacing(path, ".png") as temporary:
        fig.savefig(temporary, dpi=dpi)


def unconverged_jobs(table):
    """Boolean mask (one per row) of a ``results.csv`` table's jobs whose chains did not
    converge; rows without ``converged``, the baselines, count as converged."""
    if "converged" not in table:
        return np.zeros(len(table), dtype=bool)
    return ~table["converged"].fillna(True).astype(bool).to_numpy()


def unconverged_cells(table) -> set[tuple[str, str, int]]:
    """The (env id, method, trajectories) cells of a ``results.csv`` table that hold at least
    one job whose chains did not converge (``unconverged_jobs``)."""
    flagged = table[unconverged_jobs(table)]
    return {(env_id, method, int(count)) for env_id, method, count in
            zip(flagged["env_id"], flagged["method"], flagged["trajectories"])}


def _mark_unconverged(ax, env_id: str, method: str, counts, values, color,
                      unconverged: set) -> None:
    """Draw hollow markers over the points whose cell holds an unconverged job."""
    hollow = [(count, value) for count, value in zip(counts, values)
              if (env_id, method, int(count)) in unconverged]
    if hollow:
        x, y = zip(*hollow)
        ax.plot(x, y, "o", mfc="white", mec=color, mew=1.5)


def _legend(ax, flags_unconverged: bool) -> None:
    """The legend, with an entry for the hollow markers when the figure has any."""
    if flags_unconverged:
        ax.plot([], [], "o", mfc="white", mec="black", label="NOT CONVERGED (a job)")
    ax.legend(fontsize=7)


def control_figures(table, out_dir: str, random_returns: dict | None = None,
                    colors: dict | None = None) -> list[str]:
    """The paper's Figures 2 and 3 from a sweep's ``results.csv`` table, one file per env.

    Figure 2: mean return against the number of trajectories per method (mean +- sd over
    splits), with the expert's (the training demonstrations' mean return) and, when
    ``random_returns`` (env id -> return) gives one, a random policy's return. Figure 3:
    held-out log-likelihood and predictive entropy with their 90% bootstrap intervals
    (averaged over splits). A hollow marker is a point averaged over a job whose chains did
    not converge; the legend says so. ``colors`` (method -> matplotlib colour) adds to or
    overrides the methods' colours.
    """
    paths = []
    unconverged = unconverged_cells(table)
    colors = {"valuewalk": "tab:blue", "avril": "tab:orange", "bc": "tab:green", "edm": "tab:red",
              **(colors or {})}
    for env_id, env_rows in table.groupby("env_id"):
        grouped = env_rows.groupby(["method", "trajectories"])
        flags_unconverged = any(cell[0] == env_id for cell in unconverged)
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for method, rows in grouped["mean_return"].agg(["mean", "std"]).groupby(level=0):
            counts = rows.index.get_level_values(1).to_numpy()
            mean, spread = rows["mean"].to_numpy(), np.nan_to_num(rows["std"].to_numpy())
            ax.plot(counts, mean, "o-", color=colors.get(method), label=method)
            _mark_unconverged(ax, env_id, method, counts, mean, colors.get(method), unconverged)
            ax.fill_between(counts, mean - spread, mean + spread, color=colors.get(method),
                            alpha=0.2)
        ax.axhline(float(env_rows["expert_train_return"].mean()), color="black", ls="--", lw=1,
                   label="expert")
        if random_returns and env_id in random_returns:
            ax.axhline(random_returns[env_id], color="grey", ls=":", lw=1, label="random")
        ax.set_xlabel("number of expert trajectories")
        ax.set_ylabel("apprentice return")
        ax.set_title(env_id)
        _legend(ax, flags_unconverged)
        fig.tight_layout()
        path = os.path.join(out_dir, f"{env_id}_returns.png")
        _save_atomically(fig, path, dpi=120)
        plt.close(fig)
        paths.append(path)

        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
        for ax, metric, label in ((axes[0], "test_log_likelihood", "held-out log-likelihood"),
                                  (axes[1], "predictive_entropy", "predictive entropy")):
            means = grouped[[metric, f"{metric}_ci_low", f"{metric}_ci_high"]].mean()
            for method, rows in means.groupby(level=0):
                counts = rows.index.get_level_values(1).to_numpy()
                ax.plot(counts, rows[metric], "o-", color=colors.get(method), label=method)
                _mark_unconverged(ax, env_id, method, counts, rows[metric],
                                  colors.get(method), unconverged)
                ax.fill_between(counts, rows[f"{metric}_ci_low"], rows[f"{metric}_ci_high"],
                                color=colors.get(method), alpha=0.2)
            ax.set_xlabel("number of expert trajectories")
            ax.set_ylabel(label)
        _legend(axes[0], flags_unconverged)
        fig.suptitle(f"{env_id}: held-out metrics (90% bootstrap intervals)")
        fig.tight_layout()
        path = os.path.join(out_dir, f"{env_id}_held_out.png")
        _save_atomically(fig, path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def _outline_navigation(ax) -> None:
    from matplotlib.patches import Rectangle

    from valuewalk.continuous import navigation

    low, high = navigation.HAZARD
    ax.add_patch(Rectangle((low, low), high - low, high - low, fill=False, ec="red", lw=1.5,
                           label="hazard"))
    ax.add_patch(Rectangle((navigation.GOAL_LOW, navigation.GOAL_LOW),
                           navigation.BOUND - navigation.GOAL_LOW,
                           navigation.BOUND - navigation.GOAL_LOW, fill=False, ec="lime", lw=1.5,
                           label="goal"))
    ax.set_xlim(-navigation.BOUND, navigation.BOUND)
    ax.set_ylim(-navigation.BOUND, navigation.BOUND)
    ax.set_aspect("equal")


def navigation_figure(mean: np.ndarray, sd: np.ndarray, grid, paths: dict, train,
                      path: str, converged: bool, max_paths: int = 15) -> str:
    """Heat maps of the predicted reward's posterior mean and sd over the state space
    (``mean, sd [per_axis, per_axis]``, row = first coordinate, each averaged over the grid
    actions), hazard and goal outlined, the demonstrations on the mean and up to
    ``max_paths`` trajectories of each apprentice (``paths``: name -> list of ``[T, 2]``)."""
    extent = (-grid.bound, grid.bound, -grid.bound, grid.bound)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    for ax, values, title in ((axes[0], mean, "reward posterior mean"),
                              (axes[1], sd, "reward posterior sd")):
        image = ax.imshow(values.T, origin="lower", extent=extent, cmap="viridis")
        fig.colorbar(image, ax=ax, shrink=0.8)
        _outline_navigation(ax)
        ax.set_title(title)
    for episode in range(train.num_episodes):
        states = train.observations[train.episode == episode]
        axes[0].plot(states[:, 0], states[:, 1], color="white", lw=0.6, alpha=0.7)
    colors = {"q_median": "tab:blue", "rl_mean_reward": "tab:orange",
              "rl_risk_averse": "tab:green", "rl_broil": "tab:red", "rl_true_reward": "tab:grey"}
    ax = axes[2]
    _outline_navigation(ax)
    for name, trajectories in paths.items():
        for index, states in enumerate(trajectories[:max_paths]):
            ax.plot(states[:, 0], states[:, 1], color=colors.get(name, "grey"), lw=0.8,
                    alpha=0.7, label=name if index == 0 else None)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("apprentice trajectories")
    status = "" if converged else "  (NOT CONVERGED: see report.json)"
    fig.suptitle(f"SafeNavigation: reward posterior (GP over the evaluation points){status}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def reward_slice_figure(grid_x: np.ndarray, grid_y: np.ndarray, mean: np.ndarray,
                        sd: np.ndarray, points: np.ndarray, labels: tuple[str, str],
                        title: str, path: str) -> str:
    """Posterior mean and sd of the predicted reward on a 2-D slice (``mean, sd [Y, X]`` over
    ``grid_x [X]``, ``grid_y [Y]``), with the evaluation points' projections ``points [M, 2]``."""
    extent = (grid_x[0], grid_x[-1], grid_y[0], grid_y[-1])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, values, name in ((axes[0], mean, "posterior mean"), (axes[1], sd, "posterior sd")):
        image = ax.imshow(values, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        fig.colorbar(image, ax=ax, shrink=0.85)
        ax.scatter(points[:, 0], points[:, 1], s=3, c="white", alpha=0.5,
                   label="evaluation points")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_title(f"reward {name}")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
