"""Gridworld figures from saved posteriors; nothing here runs inference."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from valuewalk.core.atomic import replacing
from valuewalk.core.posterior import inference_data_of

__all__ = [
    "MAX_PAIRWISE_STATES", "true_reward_figure", "reward_histograms", "pairwise_histograms",
    "comparison_figure", "gridworld_figures", "DYNAMICS_STYLES", "dynamics_histograms",
    "transition_posterior_figure",
]

MAX_PAIRWISE_STATES = 36


def _draws(posterior) -> np.ndarray:
    """``[draws, S]`` posterior reward draws, chains stacked (``posterior``: a
    :class:`~valuewalk.core.posterior.Posterior` or an InferenceData)."""
    reward = inference_data_of(posterior).posterior["reward"].values
    return reward.reshape(-1, *reward.shape[2:])


def true_reward_figure(reward: np.ndarray, size: int, path: str, demos=None) -> str:
    """The true reward as a grid image, the demonstrated states marked."""
    fig, ax = plt.subplots(figsize=(4, 4))
    image = ax.imshow(reward.reshape(size, size), cmap="viridis")
    fig.colorbar(image, ax=ax, shrink=0.8, label="reward")
    if demos is not None:
        visits = np.bincount(demos.states, minlength=size * size).reshape(size, size)
        rows, cols = np.nonzero(visits)
        ax.scatter(cols, rows, s=8 + 4 * visits[rows, cols], c="white", marker="o",
                   edgecolors="black", linewidths=0.5, label="demonstrated")
        ax.legend(loc="lower right", fontsize=7)
    ax.set_title("true reward")
    ax.set_xticks([])
    ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def panel_range(samples: list[np.ndarray], marks=()) -> tuple[float, float]:
    """``(low, high)`` of one state's panel: everything its draws reach (the 0.1 and 99.9
    percentiles of each method's draws, so one wild draw does not squash the panel) and the
    marked values (the true reward), padded by 5%."""
    lows = [np.percentile(values, 0.1) for values in samples] + list(marks)
    highs = [np.percentile(values, 99.9) for values in samples] + list(marks)
    low, high = min(lows), max(highs)
    pad = 0.05 * (high - low) or 0.5
    return low - pad, high + pad


def _state_panels(size: int, width: float, height: float):
    """A ``size x size`` grid of per-state panels, each with its own x-range, titled by the
    state index, the bottom row labelled ``reward``."""
    fig, axes = plt.subplots(size, size, figsize=(width * size + 1, height * size + 1),
                             squeeze=False)
    for state in range(size * size):
        ax = axes[state // size, state % size]
        ax.set_title(f"state {state}", fontsize=7, pad=2)
        ax.set_yticks([])
        ax.tick_params(labelsize=6)
        if state // size == size - 1:
            ax.set_xlabel("reward", fontsize=7)
    return fig, axes


def reward_histograms(posterior, size: int, path: str,
                      true_reward: np.ndarray | None = None) -> str:
    """One histogram of posterior rewards per state, laid out as the grid, mean marked; each
    panel's range holds its own state's draws."""
    draws = _draws(posterior)
    fig, axes = _state_panels(size, 1.7, 1.4)
    for state in range(size * size):
        ax = axes[state // size, state % size]
        marks = () if true_reward is None else (true_reward[state],)
        bins = np.linspace(*panel_range([draws[:, state]], marks), 40)
        ax.hist(np.clip(draws[:, state], bins[0], bins[-1]), bins=bins, color="tab:blue",
                alpha=0.8)
        ax.axvline(draws[:, state].mean(), color="black", lw=1.2, label="posterior mean")
        if true_reward is not None:
            ax.axvline(true_reward[state], color="tab:red", lw=1, ls="--", label="true")
    axes[0, 0].legend(fontsize=5, loc="upper left")
    fig.suptitle("posterior reward per state (ValueWalk, exact target)\n"
                 "each panel its own range; the outermost 0.1% of draws in the end bins",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pairwise_histograms(posterior, path: str, max_states: int = MAX_PAIRWISE_STATES) -> str:
    """2-D histograms of every pair of states (the appendix figure), first ``max_states``
    states: the lower triangle (the upper one would mirror it), the marginals on the diagonal,
    each state's own range on its row and column, with ticks on the outer panels."""
    draws = _draws(posterior)[:, :max_states]
    num = draws.shape[1]
    ranges = [panel_range([draws[:, i]]) for i in range(num)]
    fig, axes = plt.subplots(num, num, figsize=(1.2 * num + 1, 1.2 * num + 1), squeeze=False)
    for i in range(num):
        for j in range(num):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(draws[:, i], bins=np.linspace(*ranges[i], 30), color="tab:blue")
                ax.set_yticks([])
            else:
                ax.hist2d(draws[:, j], draws[:, i], bins=30, range=[ranges[j], ranges[i]],
                          cmap="Blues")
            ax.set_xlim(ranges[j])
            ax.tick_params(labelsize=5)
            if i < num - 1:
                ax.set_xticklabels([])
            else:
                ax.set_xlabel(f"R(state {j})", fontsize=6)
            if j > 0 and i != j:
                ax.set_yticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(f"R(state {i})", fontsize=6)
    fig.suptitle("pairwise posterior of state rewards")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def comparison_figure(posterior, others: dict, size: int, path: str,
                      true_reward: np.ndarray | None = None) -> str:
    """Figure 1 complete: per state, ValueWalk's histogram, PolicyWalk's (outline) and the
    AVRIL / MB-AVRIL Gaussian densities, on the same axes, laid out as the grid.

    ``others`` maps method names (``policywalk``, ``avril``, ``mb-avril``) to their results.
    """
    import json

    from scipy.stats import norm

    draws = _draws(posterior)
    walked = _draws(others["policywalk"]) if "policywalk" in others else None
    styles = {"avril": ("tab:orange", "-"), "mb-avril": ("tab:green", "--")}
    fig, axes = _state_panels(size, 1.9, 1.5)
    for state in range(size * size):
        ax = axes[state // size, state % size]
        samples = [draws[:, state]] + ([] if walked is None else [walked[:, state]])
        marks = () if true_reward is None else (true_reward[state],)
        low, high = panel_range(samples, marks)
        bins, grid = np.linspace(low, high, 40), np.linspace(low, high, 200)
        ax.hist(draws[:, state], bins=bins, density=True, color="tab:blue", alpha=0.6,
                label="ValueWalk")
        if walked is not None:
            ax.hist(walked[:, state], bins=bins, density=True,
                    histtype="step", color="black", lw=0.8, label="PolicyWalk")
        for method, (color, style) in styles.items():
            if method in others:
                attrs = inference_data_of(others[method]).posterior.attrs
                mean = np.ravel(json.loads(attrs["variational_mean"]))[state]
                std = np.ravel(json.loads(attrs["variational_std"]))[state]
                ax.plot(grid, norm.pdf(grid, mean, std), color=color, ls=style, lw=1.1,
                        label=method.upper())
        if true_reward is not None:
            ax.axvline(true_reward[state], color="tab:red", lw=1, ls=":", label="true")
        ax.set_xlim(low, high)
        top = np.histogram(draws[:, state], bins=bins, density=True)[0].max()
        ax.set_ylim(0, 1.6 * top)  # a collapsed AVRIL density would flatten the histogram
    axes[0, 0].legend(fontsize=5, loc="upper left")
    fig.suptitle("posterior reward per state: ValueWalk, PolicyWalk, AVRIL, MB-AVRIL")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def gridworld_figures(posterior, true_reward: np.ndarray, size: int, demos,
                      prefix: str) -> list[str]:
    """All gridworld figures; returns the paths written."""
    return [
        true_reward_figure(true_reward, size, f"{prefix}_true_reward.png", demos),
        reward_histograms(posterior, size, f"{prefix}_reward_histograms.png", true_reward),
        pairwise_histograms(posterior, f"{prefix}_pairwise.png"),
    ]


DYNAMICS_STYLES = {"known": "tab:blue", "empirical": "tab:orange", "bayesian": "tab:green"}


def dynamics_histograms(posteriors: dict, size: int, path: str,
                        true_reward: np.ndarray | None = None) -> str:
    """Per state, the reward histograms of the known, empirical and bayesian dynamics
    posteriors on the same axes, laid out as the grid (``posteriors``: mode -> result)."""
    draws = {mode: _draws(result) for mode, result in posteriors.items()}
    fig, axes = _state_panels(size, 1.9, 1.5)
    for state in range(size * size):
        ax = axes[state // size, state % size]
        marks = () if true_reward is None else (true_reward[state],)
        bins = np.linspace(*panel_range([values[:, state] for values in draws.values()],
                                        marks), 40)
        for mode, values in draws.items():
            ax.hist(values[:, state], bins=bins, density=True, histtype="step", lw=1.1,
                    color=DYNAMICS_STYLES.get(mode), label=f"{mode} dynamics")
        if true_reward is not None:
            ax.axvline(true_reward[state], color="tab:red", lw=1, ls=":", label="true")
    axes[0, 0].legend(fontsize=5, loc="upper left")
    fig.suptitle("posterior reward per state with known, empirical and bayesian dynamics")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def transition_posterior_figure(bayesian, true_transitions: np.ndarray, path: str,
                                max_pairs: int = 12) -> str:
    """For the most demonstrated (s, a) pairs: the true ``P(.|s,a)`` beside the bayesian
    posterior mean with +-1 sd, over the states that either puts mass on."""
    from valuewalk.tabular.inference.bayesian_dynamics import dense_transitions

    transitions = dense_transitions(bayesian)
    draws = transitions.reshape(-1, *transitions.shape[2:])  # [N, S, A, S]
    observed = bayesian.constant_data["observed_pairs"].values  # [S, A]
    order = np.argsort(observed, axis=None)[::-1]
    pairs = [np.unravel_index(i, observed.shape) for i in order[:max_pairs] if observed.flat[i]]
    columns = min(4, len(pairs))
    rows = int(np.ceil(len(pairs) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.3 * rows), squeeze=False)
    for ax, (s, a) in zip(axes.flat, pairs):
        mean, sd = draws[:, s, a].mean(axis=0), draws[:, s, a].std(axis=0)
        shown = np.nonzero((true_transitions[s, a] > 0) | (mean > 0.02))[0]
        x = np.arange(shown.size)
        ax.bar(x - 0.2, true_transitions[s, a, shown], 0.4, color="0.7", label="true")
        ax.errorbar(x + 0.2, mean[shown], yerr=sd[shown], fmt="o", color="tab:green", ms=3,
                    label="bayesian mean ± sd")
        ax.set_xticks(x, [str(t) for t in shown], fontsize=6)
        ax.set_title(f"P(. | s={s}, a={a}), {int(observed[s, a])} observed", fontsize=7)
        ax.set_ylim(0, 1)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(pairs):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("transition posterior of the most demonstrated pairs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# the acquisition heat map's side: at an inch a cell a 100 x 100 grid drew 11,000 pixels a side
# and took 4 GB
ACQUISITION_FIGURE_MAX_INCHES = 12.0


def acquisition_figure(table, size: int, path: str, acquisition: str) -> str:
    """A gridworld heat map of an acquisition's value per state (``table``: the DataFrame of
    :func:`valuewalk.tabular.decisions.active.rank`; terminal states blank), the best marked."""
    grid = np.full(size * size, np.nan)
    grid[table["state"].to_numpy()] = table["value"].to_numpy()
    side = min(1.0 * size, ACQUISITION_FIGURE_MAX_INCHES)  # an inch a cell, up to a cap
    fig, ax = plt.subplots(figsize=(side + 2, side + 1))
    image = ax.imshow(grid.reshape(size, size), cmap="magma")
    fig.colorbar(image, ax=ax, shrink=0.8, label=f"{acquisition} (nats)")
    best = int(table["state"].iloc[0])
    ax.scatter([best % size], [best // size], marker="*", s=120, c="cyan", edgecolors="black",
               label=f"best query: state {best}")
    ax.legend(loc="lower right", fontsize=7)
    if size <= ACQUISITION_FIGURE_MAX_INCHES:  # a tick a cell where the cells are an inch
        ax.set_xticks(range(size))
        ax.set_yticks(range(size))
    ax.set_title(f"where to ask next: {acquisition}")
    fig.tight_layout()
    with replacing(path, ".png") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    return path


def active_figure(runs: dict, path: str) -> str:
    """Regret of the mean-reward apprentice and the posterior's summed reward variance against
    the number of queries; ``runs``: acquisition -> list of per-seed tables of
    :func:`valuewalk.experiments.active.run_active` (mean +- standard error over seeds)."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for acquisition, tables in runs.items():
        for ax, column in zip(axes, ("regret_mean_reward", "reward_variance")):
            values = np.stack([table[column].to_numpy() for table in tables])
            mean = values.mean(axis=0)
            error = (values.std(axis=0, ddof=1) / np.sqrt(len(values)) if len(values) > 1
                     else np.zeros_like(mean))
            rounds = np.arange(values.shape[1])
            ax.plot(rounds, mean, label=f"{acquisition} ({len(values)} seed"
                    f"{'s' if len(values) > 1 else ''})")
            ax.fill_between(rounds, mean - error, mean + error, alpha=0.2)
    axes[0].set_ylabel("regret of the mean-reward apprentice")
    axes[1].set_ylabel("sum of posterior reward variances")
    for ax in axes:
        ax.set_xlabel("queries")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    with replacing(path, ".png") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    return path
