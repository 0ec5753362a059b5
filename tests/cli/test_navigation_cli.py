"""``valuewalk navigation``, ``valuewalk reward predict`` and Box actions in ``control run``."""

import json
import pathlib

import numpy as np
import pytest

from valuewalk.cli import main

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_navigation_cli")

TINY = ["--trajectories", "2", "--chains", "2", "--warmup", "20", "--samples", "20",
        "--max-tree-depth", "4", "--episodes", "3", "--grid-spacing", "2.0",
        "--normaliser-size", "32", "--value-size", "16", "--max-minutes", "0.05",
        "--no-progress", "--broil-coverage", "0"]  # BROIL's start is the environment's:
# the optimality check below holds for the programme's own start distribution (with
# coverage: tests/continuous/test_navigation.py)


@pytest.fixture(scope="module")
def navigation_output(tmp_path_factory):
    """The run's directory and what it printed (stdout, stderr)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("navigation")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["navigation", "--out", str(out), *TINY])
    assert code == 0, stderr.getvalue()
    return out, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def navigation_run(navigation_output):
    return navigation_output[0]


def test_navigation_says_what_it_fits_and_that_it_did_not_converge(navigation_output):
    _, stdout, stderr = navigation_output
    assert stdout.startswith("navigation on valuewalk/SafeNavigation-v0: 2 training "
                             "trajectories (")
    assert "NUTS, 2 chains, warmup 20, 20 draws at least, then on until ESS 400" in stdout
    assert "valuewalk: warning: NOT CONVERGED: stopped after" in stderr
    # it ends with the held-out fit, the seconds and the files, and keeps no checkpoint
    last = stdout.strip().splitlines()[-3:]
    assert last[0].startswith("held-out log-likelihood") and "in all" in last[1]
    assert last[2].startswith("wrote") and "posterior.nc" in last[2]
    assert not any(path.name.endswith(".ckpt.npz") for path in
                   pathlib.Path(last[2].split()[1].rstrip(",")).parent.iterdir())


def test_navigation_writes_its_report_figure_and_posterior(navigation_run, capsys):
    report = json.loads((navigation_run / "report.json").read_text())
    assert (navigation_run / "navigation.png").stat().st_size > 10_000
    assert (navigation_run / "posterior.nc").exists()
    # the default model (NAVIGATION_MODEL), recorded in the report
    assert (report["q_model"], report["rationality"]) == ("last-layer", 5.0)
    assert set(report["apprentices"]) == {"q_median", "rl_mean_reward", "rl_risk_averse",
                                          "rl_broil", "rl_true_reward", "expert"}
    for row in report["apprentices"].values():
        assert row["episodes"] == 3 and 0 <= row["hazard_rate"] <= 1
    grid = {name: report["apprentices"][name] for name in ("rl_mean_reward", "rl_risk_averse",
                                                          "rl_broil", "rl_true_reward")}
    for row in grid.values():  # the CVaR is the mean of the worst 5%: below the mean
        assert row["posterior_cvar_0.95"] <= row["posterior_expected_return"] + 1e-9
    # BROIL maximises 0.5 E + 0.5 CVaR over every policy of the grid, greedy ones included
    objective = {name: 0.5 * row["posterior_expected_return"] + 0.5 * row["posterior_cvar_0.95"]
                 for name, row in grid.items()}
    assert objective["rl_broil"] >= max(objective.values()) - 1e-6 * abs(objective["rl_broil"])
    assert report["converged"] is False  # 20 + 20 draws: reported as not converged
    assert 0 <= report["reward_gp"]["coverage_50"] <= report["reward_gp"]["coverage_90"] <= 1
    assert report["reward_gp"]["far_prior"] == "pessimistic"  # the default since issue 58
    assert report["broil"]["coverage"] == 0.0
    assert report["normaliser_error"]["normaliser_size"] == 32
    assert "normaliser" in report["test_log_likelihood_note"]


def test_reward_predict_from_the_navigation_posterior(navigation_run, tmp_path, capsys):
    inputs = tmp_path / "inputs.npz"
    np.savez(inputs, states=np.array([[0.0, 0.0], [5.0, 5.0]]),
             actions=np.array([[1.0, 1.0], [0.0, 0.0]]))
    out = tmp_path / "predicted.npz"
    code = main(["reward", "predict", "--posterior", str(navigation_run / "posterior.nc"),
                 "--inputs", str(inputs), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "posterior.nc did NOT CONVERGE" in err  # a 20 + 20 draw run, said in one line
    predicted = np.load(out)
    assert predicted["mean"].shape == (2,) and predicted["quantiles"].shape == (5, 2)
    assert np.all(np.diff(predicted["quantiles"], axis=0) >= 0)
    bad = tmp_path / "bad.npz"
    np.savez(bad, states=np.array([[0.0, 0.0]]), actions=np.array([1]))
    code = main(["reward", "predict", "--posterior", str(navigation_run / "posterior.nc"),
                 "--inputs", str(bad), "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 2 and "NOT CONVERGE" in lines[0] and "actions" in lines[1]
    figure = tmp_path / "slice.png"
    code = main(["reward", "slice", "--posterior", str(navigation_run / "posterior.nc"),
                 "--action", "0.5,0.5", "--resolution", "10", "--out", str(figure)])
    assert code == 0, capsys.readouterr().err
    assert figure.stat().st_size > 5_000


@pytest.mark.parametrize("arguments, message", [
    (["--normaliser-size", "0"], "normaliser size must be a positive integer"),
    (["--normaliser-size", "ten"], "invalid int value"),
    (["--value-size", "600"], "at most the normaliser size"),
    (["--risk-quantile", "1.5"], "risk-quantile"),
    (["--alpha", "-1"], "--alpha must be positive")])  # the flag the user typed
def test_navigation_refuses_bad_settings(tmp_path, capsys, arguments, message):
    try:
        code = main(["navigation", "--out", str(tmp_path / "x"), *arguments])
    except SystemExit as exit_:  # argparse's own usage errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


# make test-slow; fast: test_box_actions.py (the model) and navigation's CLI runs above
@pytest.mark.slow
def test_control_run_with_box_actions(tmp_path, capsys):
    demos = tmp_path / "navigation.npz"
    assert main(["demos", "generate", "--env", "valuewalk/SafeNavigation-v0", "--trajectories",
                 "3", "--out", str(demos), "--no-progress"]) == 0
    common = ["--env", "valuewalk/SafeNavigation-v0", "--demos", str(demos), "--trajectories",
              "1", "--held-out", "1", "--episodes", "2", "--feature-lengthscale", "1.0",
              "--no-progress"]
    code = main(["control", "run", "--method", "valuewalk", "--out", str(tmp_path / "vw"),
                 "--chains", "2", "--warmup", "5", "--samples", "5", "--max-tree-depth", "3",
                 "--max-minutes", "0.05", "--successors", "importance", "--num-successors", "2",
                 *common])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((tmp_path / "vw" / "metrics.json").read_text())
    assert np.isfinite(metrics["test_log_likelihood"]) and metrics["successors"] == "importance"
    assert "normaliser" in metrics["test_log_likelihood_note"]
    code = main(["control", "run", "--method", "bc", "--out", str(tmp_path / "bc"), *common])
    err = capsys.readouterr().err
    assert code == 2 and "Discrete actions" in err


def test_other_action_spaces_are_refused():
    from types import SimpleNamespace

    import gymnasium as gym

    from valuewalk.continuous.environments import action_space_kind, make_env
    from valuewalk.core.errors import InputError

    assert action_space_kind(SimpleNamespace(action_space=gym.spaces.Discrete(3)), "e") == \
        "discrete"
    with pytest.raises(InputError, match="MultiDiscrete action space"):
        action_space_kind(SimpleNamespace(action_space=gym.spaces.MultiDiscrete([2, 3])), "e")
    with pytest.raises(InputError, match="cannot make environment"):
        make_env("valuewalk/NoSuchTask-v0")
