"""``valuewalk demos generate`` and ``valuewalk control run|sweep``."""


import numpy as np
import pytest

from valuewalk.cli import main
from valuewalk.data.transitions import (
    load_transitions,
)


def test_demos_generate_command(tmp_path, capsys):
    out = tmp_path / "cartpole.npz"
    code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "2", "--seed",
                 "0", "--out", str(out), "--no-progress"])
    assert code == 0
    assert "expert return" in capsys.readouterr().out
    data = load_transitions(out)
    assert data.num_episodes == 2 and data.observation_dim == 4
    code = main(["demos", "generate", "--env", "MountainCarContinuous-v0", "--trajectories",
                 "2", "--out", str(tmp_path / "x.npz"), "--no-progress"])
    captured = capsys.readouterr()
    assert code == 2 and "no scripted expert" in captured.err
    assert len(captured.err.strip().splitlines()) == 1


CONTROL_TINY = ["--env", "CartPole-v1", "--episodes", "2", "--chains", "2", "--warmup", "5",
                "--samples", "5", "--max-tree-depth", "3", "--training-steps", "50",
                "--max-minutes", "0.05", "--no-progress"]


@pytest.mark.parametrize("method", ["valuewalk", "avril", "bc", "edm"])
def test_control_run_writes_metrics(tmp_path, capsys, cartpole_file, method):
    import json

    out = tmp_path / method
    code = main(["control", "run", "--method", method, "--demos", str(cartpole_file),
                 "--trajectories", "1", "--split", "2", "--out", str(out), *CONTROL_TINY])
    printed = capsys.readouterr()
    assert code == 0, printed.err
    # it ends with a summary, not the JSON (which stays in metrics.json), and keeps no checkpoint
    summary = printed.out.strip().splitlines()[-(5 if method == "valuewalk" else 4):]
    assert summary[0].startswith("apprentice return") and "the expert's" in summary[0]
    assert summary[1].startswith("held-out log-likelihood") and "{" not in printed.out
    assert summary[-2].startswith("fit ") and " in all " in summary[-2]
    assert summary[-1].startswith("wrote") and "metrics.json" in summary[-1]
    assert ("posterior NOT CONVERGED" in summary[2]) == (method == "valuewalk")
    assert not (out / "posterior.ckpt.npz").exists()
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mean_return", "std_return", "test_log_likelihood", "test_log_likelihood_ci",
                "predictive_entropy", "predictive_entropy_ci", "wall_time_s"):
        assert key in metrics
    low, high = metrics["test_log_likelihood_ci"]
    assert low <= metrics["test_log_likelihood"] <= high <= 0
    assert 0 <= metrics["predictive_entropy"] <= np.log(2) + 1e-9
    assert (out / "posterior.nc").exists() == (method == "valuewalk")
    if method == "valuewalk":  # 5 + 5 draws cannot reach ESS 400: stopped at the budget
        assert metrics["converged"] is False and metrics["target_ess"] == 400
        assert metrics["q_model"] == "last-layer"  # no --q-model: CartPole's preset
        # which the run says, with or without progress bars
        assert printed.out.splitlines()[1].startswith(
            "Q-model last-layer: the default for CartPole-v1")
        assert metrics["num_draws"] >= 5 and metrics["gradient_evaluations_sampling"] > 0
        assert metrics["max_rhat_reward"] > 1 and metrics["min_ess_reward"] < 100
        # a 3-second budget may end the warmup after its first chunk; nothing was resumed
        assert 1 <= metrics["warmup_done"] <= metrics["num_warmup"] == 5
        assert metrics["resumed_time_s"] == 0
        assert 1 <= metrics["chain_devices"] <= metrics["num_chains"]
        # the reward GP on Discrete actions: a 2-D slice of CartPole and its calibration
        figure = tmp_path / "slice.png"
        code = main(["reward", "slice", "--posterior", str(out / "posterior.nc"), "--dims",
                     "2,3", "--action", "1", "--resolution", "12", "--out", str(figure)])
        captured = capsys.readouterr()
        assert code == 0, captured.err
        assert figure.stat().st_size > 5_000 and "coverage_90" in captured.out
        # drawn from a run cut short: said in one line
        assert "posterior.nc did NOT CONVERGE (max R-hat" in captured.err
        code = main(["reward", "slice", "--posterior", str(out / "posterior.nc"), "--dims",
                     "2,4", "--out", str(figure)])
        err = capsys.readouterr().err
        assert code == 2 and "two different state dimensions in [0, 4)" in err.splitlines()[-1]


def test_control_sweep_skips_finished_jobs_and_collects(tmp_path, capsys, cartpole_file):
    arguments = ["control", "sweep", "--methods", "bc,avril", "--trajectories", "1,2",
                 "--splits", "1", "--demos", str(cartpole_file), "--out", str(tmp_path),
                 *CONTROL_TINY]
    assert main(arguments) == 0
    assert "4 job(s) to run" in capsys.readouterr().out
    import pandas as pd

    table = pd.read_csv(tmp_path / "results.csv")
    assert len(table) == 4 and set(table["method"]) == {"bc", "avril"}
    assert set(table["trajectories"]) == {1, 2}
    assert (tmp_path / "CartPole-v1_returns.png").exists()
    assert (tmp_path / "CartPole-v1_held_out.png").exists()
    assert main(arguments) == 0
    assert "0 job(s) to run, 4 already finished" in capsys.readouterr().out


def test_control_run_rejects_bad_input(tmp_path, capsys, cartpole_file):
    code = main(["control", "run", "--method", "bc", "--demos", str(cartpole_file),
                 "--trajectories", "50", "--out", str(tmp_path), *CONTROL_TINY])
    assert code == 2 and "--trajectories must lie in" in capsys.readouterr().err
    code = main(["control", "run", "--method", "bc", "--demos", str(cartpole_file),
                 "--trajectories", "1", "--out", str(tmp_path), "--env", "Acrobot-v1",
                 "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "4-dimensional observations" in err


def test_control_run_refuses_bad_mams_settings(tmp_path, capsys, cartpole_file):
    code = main(["control", "run", "--method", "valuewalk", "--sampler", "mams", "--mams-steps",
                 "1", "--demos", str(cartpole_file), "--trajectories", "1", "--out",
                 str(tmp_path / "mams"), *CONTROL_TINY])
    err = capsys.readouterr().err
    assert code == 2 and "integration steps" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_control_run_on_unadjusted_mclmc(tmp_path, capsys, cartpole_file):
    """Slow (27 s, MCLMC's tuning compiles for 15 s); the fast cover: a sampler of KERNELS
    through ``control run``, its first line and the not-converged warning
    (``tests/cli/test_registries.py``), MCLMC itself (``tests/core/test_mclmc.py``) and its
    bad setting (below)."""
    import json

    out = tmp_path / "mclmc"
    code = main(["control", "run", "--method", "valuewalk", "--sampler", "mclmc",
                 "--demos", str(cartpole_file), "--trajectories", "1", "--out", str(out),
                 *CONTROL_TINY])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["sampler"] == "mclmc"
    assert "MCLMC, 2 chains" in captured.out.splitlines()[0]
    assert not metrics["converged"]
    assert "valuewalk: warning: NOT CONVERGED: stopped after" in captured.err


def test_control_run_refuses_a_bad_mclmc_setting_in_one_line(tmp_path, capsys, cartpole_file):
    code = main(["control", "run", "--method", "valuewalk", "--sampler", "mclmc",
                 "--mclmc-energy-variance", "0", "--demos", str(cartpole_file),
                 "--trajectories", "1", "--out", str(tmp_path / "bad"), *CONTROL_TINY])
    err = capsys.readouterr().err
    assert code == 2 and "energy variance" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad" / "metrics.json").exists()


@pytest.mark.parametrize("q_model", ["features", "last-layer"])
def test_control_run_with_a_linear_q_model(tmp_path, capsys, cartpole_file, q_model):
    """``--q-model``: the metrics and the posterior file say which model was fitted, and
    ``last-layer``'s frozen network is stored with the posterior."""
    import json

    import arviz as az

    out = tmp_path / q_model
    # a given feature length-scale skips the held-out rule (tests/continuous/test_q_models.py)
    code = main(["control", "run", "--method", "valuewalk", "--q-model", q_model,
                 "--num-features", "8", "--feature-lengthscale", "0.7", "--demos",
                 str(cartpole_file), "--trajectories", "1", "--out", str(out), *CONTROL_TINY])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["q_model"] == q_model
    posterior = az.from_netcdf(out / "posterior.nc")
    description = json.loads(posterior.posterior.attrs["q_model"])
    assert description["name"] == q_model
    if q_model == "features":
        assert description["feature_lengthscale"] == 0.7
        assert "lengthscale_scores" not in description
    assert ("frozen_layers" in posterior.constant_data) == (q_model == "last-layer")
    # features: w [8, 2] and c [2]; last-layer: the output layer of the 8-unit preset network
    assert posterior.posterior.sizes["weight"] == (18 if q_model == "features" else 9)
    # the file rebuilds the run's Q: the rewards it gives at the stored points are the draws'
    import jax
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    from valuewalk.continuous.valuewalk import q_model_from_posterior
    from valuewalk.data.transitions import load_transitions, training_and_test

    train, _ = training_and_test(load_transitions(cartpole_file), 1, 0)
    points = np.asarray(json.loads(posterior.posterior.attrs["reward_points"]))
    model, theta, action_inputs = q_model_from_posterior(posterior)
    params = ravel_pytree(model.init(jax.random.key(0)))[1](jnp.asarray(theta[0, -1]))
    both = action_inputs(np.arange(2))
    q_now = np.asarray(model.on_set(params, jnp.asarray(train.observations[points]), both))
    q_next = np.asarray(model.on_set(params, jnp.asarray(train.next_observations[points]), both))
    rewards = (q_now[np.arange(points.size), train.actions[points]]
               - 0.95 * np.where(train.terminated[points], 0.0, q_next.max(1)))
    np.testing.assert_allclose(rewards, posterior.posterior["reward"].values[0, -1], rtol=1e-9,
                               atol=1e-12)


@pytest.mark.parametrize("options, message", [
    (["--q-model", "spline"], "invalid choice: 'spline'"),
    (["--q-model", "features", "--num-features", "0"], "--num-features must be a positive"),
    (["--q-model", "features", "--num-features", "two"], "invalid int value: 'two'"),
    (["--q-model", "features", "--feature-lengthscale", "-1"],
     "--feature-lengthscale must be positive"),
])
def test_control_run_rejects_bad_q_model_options(tmp_path, capsys, cartpole_file, options,
                                                 message):
    arguments = ["control", "run", "--method", "valuewalk", *options, "--demos",
                 str(cartpole_file), "--trajectories", "1", "--out", str(tmp_path / "bad"),
                 *CONTROL_TINY]
    try:
        code = main(arguments)
    except SystemExit as stop:  # argparse's own checks (choices, types)
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_a_file_too_small_for_the_held_out_trajectories_is_caught_early(tmp_path, capsys):
    """``demos generate`` warns when the file leaves nothing to train on after the default
    held-out trajectories; ``control run`` says what to pass, and runs with ``--held-out``."""
    import json

    small = tmp_path / "small.npz"
    code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "20", "--out",
                 str(small), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 0 and ("valuewalk: warning: 20 trajectories: control run holds out the last "
                          "100 for testing by default; pass it --held-out N") in err
    arguments = ["control", "run", "--method", "bc", "--demos", str(small), "--trajectories",
                 "1", "--out", str(tmp_path / "bc"), *CONTROL_TINY]
    assert main(arguments) == 2
    assert ("20 trajectories: need more than the 100 held out for testing (set --held-out "
            "below 20, or generate more)") in capsys.readouterr().err
    assert main([*arguments, "--held-out", "10"]) == 0
    metrics = json.loads((tmp_path / "bc" / "metrics.json").read_text())
    assert metrics["held_out"] == 10


def test_an_unknown_environment_gets_gymnasiums_own_message(tmp_path, capsys, cartpole_file):
    code = main(["control", "run", "--method", "bc", "--demos", str(cartpole_file),
                 "--trajectories", "1", "--out", str(tmp_path), "--env", "MountainCar-v9",
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.strip() == (
        "valuewalk: error: cannot make environment 'MountainCar-v9': Environment version `v9` "
        "for environment `MountainCar` doesn't exist. It provides versioned environments: "
        "[ `v0` ].")
