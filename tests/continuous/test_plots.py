"""Figures 2 and 3 say which of their points come from chains that did not converge."""

import numpy as np
import pandas as pd

from valuewalk.continuous.plots import control_figures, unconverged_cells


def _results(converged: list) -> pd.DataFrame:
    rows = len(converged)
    return pd.DataFrame({
        "env_id": ["CartPole-v1"] * rows,
        "method": ["valuewalk", "valuewalk", "valuewalk", "bc"][:rows],
        "trajectories": [1, 3, 3, 3][:rows],
        "split": [0, 0, 1, 0][:rows],
        "mean_return": np.linspace(100.0, 400.0, rows),
        "expert_train_return": [500.0] * rows,
        "converged": converged,
        **{f"{metric}{suffix}": np.linspace(-1.0, -0.5, rows)
           for metric in ("test_log_likelihood", "predictive_entropy")
           for suffix in ("", "_ci_low", "_ci_high")},
    })


def test_a_cell_with_one_unconverged_job_is_flagged_and_baselines_are_not():
    table = _results([True, True, False, np.nan])
    assert unconverged_cells(table) == {("CartPole-v1", "valuewalk", 3)}
    assert unconverged_cells(_results([True, True, True, np.nan])) == set()
    assert unconverged_cells(table.drop(columns="converged")) == set()


def test_the_figures_label_unconverged_points_in_their_legend(tmp_path, monkeypatch):
    import matplotlib.axes

    labels = []
    original = matplotlib.axes.Axes.legend

    def record(ax, *args, **kwargs):
        labels.append(ax.get_legend_handles_labels()[1])
        return original(ax, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "legend", record)
    control_figures(_results([True, True, False, np.nan]), str(tmp_path))
    assert all("NOT CONVERGED (a job)" in figure for figure in labels) and len(labels) == 2
    labels.clear()
    control_figures(_results([True, True, True, np.nan]), str(tmp_path))
    assert not any("NOT CONVERGED (a job)" in figure for figure in labels)
    assert (tmp_path / "CartPole-v1_returns.png").exists()
