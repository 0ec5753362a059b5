"""The command line: every malformed input exits 2 with one line; smoke runs; reproducibility."""

import os
import re
import subprocess
import sys

import numpy as np
import pytest

import valuewalk as vw
from valuewalk.cli import main
from valuewalk.core.results import load_posterior
from valuewalk.data.demonstrations import save_demonstrations
from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld
from valuewalk.tabular.mdp.io import save_mdp

# shallow trees: these tests check files, layouts and messages, not the draws' quality
TINY = ["--chains", "2", "--warmup", "30", "--samples", "20", "--max-tree-depth", "5",
        "--no-progress"]


@pytest.fixture
def files(tmp_path):
    mdp, reward = gridworld(3)
    demos = boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    save_mdp(tmp_path / "mdp.npz", mdp)
    save_demonstrations(tmp_path / "demos.npz", demos)
    return tmp_path, mdp


def _mdp_arrays(mdp):
    return {"transitions": mdp.transitions.copy(), "gamma": mdp.discount, "terminal": mdp.terminal}


def _run_sample(tmp_path, capsys, mdp_path=None, demos_path=None, extra=()):
    out = tmp_path / "post.nc"
    code = main(["sample", "--mdp", str(mdp_path or tmp_path / "mdp.npz"),
                 "--demos", str(demos_path or tmp_path / "demos.npz"),
                 "--out", str(out), *TINY, *extra])
    captured = capsys.readouterr()
    return code, captured, out


def _bad_mdp(mdp, change):
    arrays = _mdp_arrays(mdp)
    change(arrays)
    return arrays


MDP_CASES = {
    "missing transitions": (lambda a: a.pop("transitions"), "lacks key(s) transitions"),
    "missing gamma": (lambda a: a.pop("gamma"), "lacks key(s) gamma"),
    "2-D transitions": (lambda a: a.update(transitions=a["transitions"][:, 0]), "shape (S, A, S)"),
    "row sum": (lambda a: a["transitions"].__setitem__((0, 0, 0), 0.5), "sums to"),
    "negative": (lambda a: a["transitions"].__setitem__((1, 1), np.r_[-0.1, 1.1, np.zeros(7)]),
                 "negative probability"),
    "nan": (lambda a: a["transitions"].__setitem__((2, 2, 2), np.nan), "NaN"),
    "gamma one": (lambda a: a.update(gamma=1.0), "gamma must lie strictly between 0 and 1"),
    "gamma negative": (lambda a: a.update(gamma=-0.5), "gamma must lie strictly between 0 and 1"),
    "gamma array": (lambda a: a.update(gamma=np.array([0.9, 0.9])), "gamma must be a scalar"),
    "terminal shape": (lambda a: a.update(terminal=np.zeros(4, bool)), "terminal must have shape"),
    "string transitions": (lambda a: a.update(transitions=np.array(["a", "b"])), "transitions"),
}


@pytest.mark.parametrize("case", sorted(MDP_CASES))
def test_bad_mdp_file_exits_2_with_one_line(files, capsys, case):
    tmp_path, mdp = files
    change, message = MDP_CASES[case]
    np.savez(tmp_path / "bad.npz", **_bad_mdp(mdp, change))
    code, captured, out = _run_sample(tmp_path, capsys, mdp_path=tmp_path / "bad.npz")
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("valuewalk: error:"), captured.err
    assert message in lines[0]
    assert not out.exists()


DEMO_CASES = {
    "missing actions": ({"states": np.array([0, 1])}, "lacks key(s) actions"),
    "state out of range": ({"states": np.array([0, 9]), "actions": np.array([0, 1])},
                           "state index 9 out of range"),
    "action out of range": ({"states": np.array([0, 1]), "actions": np.array([0, 5])},
                            "action index 5 out of range"),
    "negative state": ({"states": np.array([-1, 1]), "actions": np.array([0, 1])},
                       "state index -1 out of range"),
    "non-integer": ({"states": np.array([0.5, 1.0]), "actions": np.array([0, 1])},
                    "must hold integers"),
    "length mismatch": ({"states": np.array([0, 1, 2]), "actions": np.array([0, 1])},
                        "differ in length"),
    "empty": ({"states": np.array([], int), "actions": np.array([], int)}, "empty"),
    "nan": ({"states": np.array([0.0, np.nan]), "actions": np.array([0, 1])}, "NaN"),
    "2-D states": ({"states": np.zeros((2, 2), int), "actions": np.array([0, 1])},
                   "one-dimensional"),
}


@pytest.mark.parametrize("case", sorted(DEMO_CASES))
def test_bad_demonstrations_exit_2_with_one_line(files, capsys, case):
    tmp_path, _ = files
    arrays, message = DEMO_CASES[case]
    np.savez(tmp_path / "bad_demos.npz", **arrays)
    code, captured, out = _run_sample(tmp_path, capsys, demos_path=tmp_path / "bad_demos.npz")
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert not out.exists()


def test_unreadable_and_missing_files(files, capsys):
    tmp_path, _ = files
    (tmp_path / "garbage.npz").write_bytes(b"this is not a zip file")
    code, captured, _ = _run_sample(tmp_path, capsys, mdp_path=tmp_path / "garbage.npz")
    assert code == 2 and "cannot read MDP file" in captured.err
    code, captured, _ = _run_sample(tmp_path, capsys, demos_path=tmp_path / "none.npz")
    assert code == 2 and "does not exist" in captured.err


@pytest.mark.parametrize("option,message", [
    (["--alpha", "-1"], "alpha must be positive"),
    (["--prior-std", "0"], "prior std must be positive"),
    (["--policy-temperature", "nan"], "--policy-temperature must be positive and finite"),
    (["--surrogate-temperature", "-2"], "--surrogate-temperature must be positive"),
    (["--chains", "0"], "chains must be at least 1"),
])
def test_bad_options(files, capsys, option, message):
    tmp_path, _ = files
    code, captured, out = _run_sample(tmp_path, capsys, extra=option)
    assert code == 2 and message in captured.err
    assert not out.exists()


def test_errors_name_the_flags_of_the_fields_they_are_about(tmp_path, capsys):
    """The library names config fields (`size`, `num_pairs`); the command line shows their
    flags (`--size`, and `--pairs`, a flag named unlike its field)."""
    from valuewalk.experiments.gridworld import GridworldConfig

    with pytest.raises(vw.InputError, match="^num_pairs must be at least 1"):
        GridworldConfig(size=3, num_pairs=0)
    for option, message in ((["--size", "1"], "--size must be at least 2, got 1"),
                            (["--size", "3", "--pairs", "0"],
                             "--pairs must be at least 1, got 0")):
        code = main(["gridworld", *option, "--out", str(tmp_path / "out"), "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and err.strip() == f"valuewalk: error: {message}", err


def test_demonstrations_in_terminal_states_are_ignored_with_warning(files, capsys):
    tmp_path, mdp = files
    goal = int(np.flatnonzero(mdp.terminal)[0])
    np.savez(tmp_path / "d.npz", states=np.array([0, 0, goal]), actions=np.array([2, 1, 0]))
    code, captured, out = _run_sample(tmp_path, capsys, demos_path=tmp_path / "d.npz")
    assert code == 0 and out.exists()
    warnings = [line for line in captured.err.splitlines() if "terminal" in line]
    assert warnings == ["valuewalk: warning: ignoring 1 demonstration pair(s) in terminal states"]


def test_sample_writes_posterior_with_pinned_layout(files, capsys):
    tmp_path, mdp = files
    code, captured, out = _run_sample(tmp_path, capsys)
    assert code == 0, captured.err
    data = load_posterior(out)
    assert data.posterior["reward"].dims == ("chain", "draw", "state")
    assert data.posterior["value"].shape == (2, 20, 9)
    for name in ("diverging", "tree_depth", "step_size", "energy", "n_steps"):
        assert name in data.sample_stats
    assert data.posterior.attrs["sampling_time"] > 0
    assert "r_hat" in captured.out and "ess_bulk" in captured.out
    # 9 states: the dense LU, its jumps crossed by refraction, no guide (what auto resolves to)
    attrs = data.posterior.attrs
    assert (attrs["determinant_used"], attrs["surrogate_used"], attrs["correction_used"]) \
        == ("dense", "none", "refraction")
    assert "log determinant dense, its jumps crossed by refraction; whitening dense-laplace" \
        in captured.out
    assert data.posterior.attrs["whitening_used"] == "dense-laplace"
    code, _, out = _run_sample(tmp_path, capsys, extra=["--reward", "state-action"])
    assert code == 0
    data = load_posterior(out)
    assert data.posterior["reward"].dims == ("chain", "draw", "state", "action")
    assert data.posterior["q"].shape == (2, 20, 9, 5)


def test_same_seed_same_draws(files, capsys):
    tmp_path, _ = files
    draws = []
    for name in ("a.nc", "b.nc"):
        code = main(["sample", "--mdp", str(tmp_path / "mdp.npz"), "--demos",
                     str(tmp_path / "demos.npz"), "--out", str(tmp_path / name), *TINY])
        assert code == 0
        draws.append(load_posterior(tmp_path / name).posterior["reward"].values)
    np.testing.assert_array_equal(draws[0], draws[1])
    main(["sample", "--mdp", str(tmp_path / "mdp.npz"), "--demos", str(tmp_path / "demos.npz"),
          "--out", str(tmp_path / "c.nc"), *TINY, "--seed", "1"])
    other = load_posterior(tmp_path / "c.nc").posterior["reward"].values
    assert not np.array_equal(draws[0], other)


def test_console_script_help():
    """``python -m valuewalk.cli``; the gridworld's smoke run is tests/cli/test_extras.py's,
    in a process without the control extra."""
    helped = subprocess.run([sys.executable, "-m", "valuewalk.cli", "sample", "--help"],
                            capture_output=True, text=True, check=True)
    for option in ("--mdp", "--demos", "--reward", "--alpha", "--prior", "--prior-mean",
                   "--prior-std", "--policy", "--policy-temperature", "--no-jacobian",
                   "--chains", "--warmup", "--samples", "--seed", "--out"):
        assert option in helped.stdout


PW_TINY = ["--pw-steps", "400", "--pw-thin", "20", "--pw-burn-in", "20", "--avril-steps", "50"]


# make test-slow: PolicyWalk-HMC's runs (make test runs it against Metropolis in
# test_baselines.py) and elliptical slice's state-action run (its state run stays); the other
# methods' runs of both reward types stay in make test
SLOW_LAYOUTS = {("policywalk-hmc", "state"), ("policywalk-hmc", "state-action"),
                ("elliptical-slice", "state-action")}


@pytest.mark.parametrize("method, reward_type", [
    pytest.param(method, reward_type,
                 marks=[pytest.mark.slow] if (method, reward_type) in SLOW_LAYOUTS else [])
    for method in ("valuewalk-dhmc", "policywalk", "policywalk-hmc", "elliptical-slice",
                   "avril", "mb-avril")
    for reward_type in ("state", "state-action")])
def test_every_method_writes_the_same_layout(files, capsys, method, reward_type):
    tmp_path, _ = files
    code, captured, out = _run_sample(
        tmp_path, capsys, extra=["--method", method, "--reward", reward_type, *PW_TINY])
    assert code == 0, captured.err
    data = load_posterior(out)
    reward = data.posterior["reward"]
    assert reward.dims[:2] == ("chain", "draw") and reward.shape[0] == 2
    assert reward.shape[2:] == ((9,) if reward_type == "state" else (9, 5))
    assert data.posterior.attrs["method"] == method
    assert np.all(np.isfinite(reward.values))


@pytest.mark.parametrize("extra, message", [
    (["--method", "policywalk", "--pw-step", "0"], "step must be positive"),
    (["--method", "policywalk", "--pw-steps", "5", "--pw-thin", "10"], "must be at least thin"),
    (["--method", "policywalk-hmc", "--policy", "soft"], "ValueWalk options"),
    (["--method", "avril", "--no-jacobian"], "ValueWalk options"),
    (["--method", "avril", "--avril-learning-rate", "-1"], "learning rate must be positive"),
    (["--method", "valuewalk-dhmc", "--dhmc-path-length", "0"], "path length must be positive"),
    (["--method", "valuewalk-dhmc", "--dhmc-acceptance", "1.5"],
     "acceptance rate must lie in (0, 1)"),
])
def test_method_options_are_checked(files, capsys, extra, message):
    tmp_path, _ = files
    code, captured, out = _run_sample(tmp_path, capsys, extra=extra)
    assert code == 2
    assert message in captured.err and len(captured.err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_method_is_one_registry_entry(files, monkeypatch, capsys):
    """An entry added to METHODS alone is a --method choice, listed in --help, and what
    `valuewalk sample --method NAME` runs (with the configs the flags give), through the same
    file writing as every method."""
    from valuewalk.tabular import methods
    from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior

    tmp_path, _ = files
    calls = []

    def recorded(mdp, demos, configs, log_prior, checkpoint_path):
        calls.append(configs.chains.num_samples)
        return sample_posterior(mdp, demos, configs.model, configs.valuewalk, configs.chains)

    monkeypatch.setitem(methods.METHODS, "recorded",
                        methods.Method(recorded, "a test's method", needs_transitions=False))
    with pytest.raises(SystemExit):
        main(["sample", "--help"])
    assert "recorded: a test's method" in " ".join(capsys.readouterr().out.split())
    out = tmp_path / "recorded.nc"
    code = main(["sample", "--mdp", str(tmp_path / "mdp.npz"), "--demos",
                 str(tmp_path / "demos.npz"), "--out", str(out), "--method", "recorded",
                 *TINY])
    assert code == 0, capsys.readouterr().err
    assert calls == [20]
    assert load_posterior(out).posterior.sizes["draw"] == 20


def test_cli_defaults_come_from_the_library():
    """Every option's default is its dataclass field's."""
    import dataclasses

    from valuewalk.cli import build_parser
    from valuewalk.cli.options import config_from_args
    from valuewalk.tabular.methods import MethodConfigs

    parser = build_parser()
    args = parser.parse_args(["sample", "--mdp", "m", "--demos", "d", "--out", "o.nc"])
    defaults = MethodConfigs()
    for field in dataclasses.fields(MethodConfigs):
        config = getattr(defaults, field.name)
        assert config_from_args(type(config), args) == config, field.name


def test_malformed_input_prints_one_line_and_no_dependency_warning(files):
    """In a fresh process (ArviZ's import-time FutureWarning included): stderr is one line."""
    tmp_path, _ = files
    np.savez(tmp_path / "bad.npz", states=np.array([0, 1]), actions=np.array([0, 5]))
    done = subprocess.run(
        [sys.executable, "-m", "valuewalk", "sample", "--mdp", str(tmp_path / "mdp.npz"),
         "--demos", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "p.nc"), *TINY],
        capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("valuewalk: error:"), done.stderr
    assert "action index 5 out of range" in lines[0]
    usage = subprocess.run([sys.executable, "-m", "valuewalk", "sample", "--chains", "x"],
                           capture_output=True, text=True)
    assert usage.returncode == 2 and len(usage.stderr.strip().splitlines()) == 1, usage.stderr


def test_one_chain_run_is_quiet_and_shows_warmup_progress(files):
    tmp_path, _ = files
    done = subprocess.run(
        [sys.executable, "-m", "valuewalk", "sample", "--mdp", str(tmp_path / "mdp.npz"),
         "--demos", str(tmp_path / "demos.npz"), "--out", str(tmp_path / "p.nc"),
         "--chains", "1", "--warmup", "30", "--samples", "20"],
        capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # the two progress bars: compiling first, then the sampler's state after each chunk
    assert "warmup (compiling):" in done.stderr and "sampling (compiling):" in done.stderr
    assert "step " in done.stderr and re.search(r"\d+ divergences?\]", done.stderr)
    others = [line for line in done.stderr.splitlines()
              if line.strip() and not line.startswith(("warmup", "sampling"))]
    assert all(line.startswith("valuewalk: warning:") for line in others), done.stderr
    assert "Shape validation" not in done.stderr and "Warning" not in done.stderr


def test_target_ess_keeps_drawing_and_says_plainly_when_it_stops_short(files, capsys):
    tmp_path, _ = files
    code, captured, out = _run_sample(tmp_path, capsys, extra=["--target-ess", "300"])
    assert code == 0 and "NOT CONVERGED" not in captured.err, captured.err
    data = load_posterior(out)
    assert data.posterior.sizes["draw"] > 20 and data.posterior.attrs["converged"] == 1
    assert data.posterior.attrs["min_ess"] >= 300
    code, captured, out = _run_sample(tmp_path, capsys,
                                      extra=["--target-ess", "1e9", "--max-minutes", "0.02"])
    assert code == 0
    assert "valuewalk: warning: NOT CONVERGED" in captured.err
    assert load_posterior(out).posterior.attrs["converged"] == 0


def test_second_run_on_the_same_output_is_refused(files, capsys):
    from valuewalk.core.checkpoints import held_lock

    tmp_path, _ = files
    out = tmp_path / "post.nc"
    with open(f"{out}.lock", "w") as handle:  # a live run's lock: this test process holds it
        handle.write(str(os.getppid()))
    code, captured, _ = _run_sample(tmp_path, capsys)
    assert code == 2 and "another run" in captured.err and not out.exists()
    os.remove(f"{out}.lock")
    with held_lock(tmp_path / "other"):
        code, _, _ = _run_sample(tmp_path, capsys)
    assert code == 0 and out.exists() and not os.path.exists(f"{out}.lock")


# make test-slow; fast: each compared method's run (test_every_method_writes_the_same_layout)
@pytest.mark.slow
def test_gridworld_compare_writes_figure_and_ks_table(tmp_path):
    code = main(["gridworld", "--size", "2", "--out", str(tmp_path), "--compare", *TINY,
                 *PW_TINY])
    assert code == 0
    import pandas as pd

    table = pd.read_csv(tmp_path / "gridworld2_ks_valuewalk_vs_policywalk.csv")
    assert list(table.columns) == ["state", "statistic", "p_value", "n_first", "n_second"]
    assert len(table) == 4 and table["p_value"].between(0, 1).all()
    assert (tmp_path / "gridworld2_compare.png").exists()
    for method in ("policywalk", "avril", "mb-avril"):
        assert load_posterior(tmp_path / f"gridworld2_{method}_posterior.nc")


# ---------------------------------------------------------------- unknown dynamics

def _structure_file(tmp_path, mdp, with_transitions=False):
    arrays = {"gamma": mdp.discount, "num_states": mdp.num_states,
              "num_actions": mdp.num_actions, "terminal": mdp.terminal}
    if with_transitions:
        arrays["transitions"] = mdp.transitions
    np.savez(tmp_path / "structure.npz", **arrays)
    return tmp_path / "structure.npz"


@pytest.mark.parametrize("mode", ["bayesian"])  # empirical: the gridworld test below
def test_unknown_dynamics_from_a_file_without_transitions(files, capsys, mode):
    tmp_path, mdp = files
    code, captured, out = _run_sample(tmp_path, capsys, mdp_path=_structure_file(tmp_path, mdp),
                                      extra=["--transitions", mode])
    assert code == 0, captured.err
    assert f"{mode} dynamics from" in captured.out
    data = load_posterior(out)
    assert data.posterior.attrs["transitions"] == mode
    assert data.constant_data["observed_pairs"].shape == (9, 5)
    if mode == "bayesian":
        transitions = data.posterior["transitions"]
        assert transitions.dims[2:] == ("state", "action", "successor")
        np.testing.assert_allclose(transitions.sum("successor"), 1.0, atol=1e-5)


def _demos_with_next_states(tmp_path, next_states):
    np.savez(tmp_path / "triples.npz", states=np.array([0, 1, 4]), actions=np.array([2, 1, 2]),
             next_states=np.array(next_states))
    return tmp_path / "triples.npz"


@pytest.mark.parametrize("extra, next_states, message", [
    (["--transitions", "bayesian"], [1, 9, 5], "next state index 9 out of range"),
    (["--transitions", "bayesian", "--dirichlet-concentration", "-1"], [1, 4, 5],
     "Dirichlet concentration must be positive and finite"),
    (["--transitions", "bayesian", "--dirichlet-concentration", "inf"], [1, 4, 5],
     "Dirichlet concentration must be positive and finite"),
    (["--transitions", "empirical", "--support", "mdp"], [1, 8, 5], "outside the support"),
    (["--transitions", "empirical", "--support", "mdp"], None, "carry no next_states"),
    (["--transitions", "bayesian"], [1, -1, 5], "pair 1 (state 1, action 1) has no next state"),
    (["--method", "policywalk", "--transitions", "bayesian"], [1, 4, 5], "valuewalk"),
    (["--method", "avril", "--reward", "state-action-state"], [1, 4, 5], "valuewalk"),
])
def test_bad_unknown_dynamics_input_exits_2_with_one_line(files, capsys, extra, next_states,
                                                         message):
    tmp_path, mdp = files
    demos = (tmp_path / "demos.npz" if next_states is None
             else _demos_with_next_states(tmp_path, next_states))
    if next_states is None:
        np.savez(demos, states=np.array([0, 1]), actions=np.array([2, 1]))
    code, captured, out = _run_sample(tmp_path, capsys, demos_path=demos, extra=extra,
                                      mdp_path=_structure_file(tmp_path, mdp, True))
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert not out.exists()


def test_known_dynamics_need_transitions_in_the_file(files, capsys):
    tmp_path, mdp = files
    code, captured, _ = _run_sample(tmp_path, capsys, mdp_path=_structure_file(tmp_path, mdp))
    assert code == 2 and "lacks key(s) transitions" in captured.err


# make test-slow; fast: test_unknown_dynamics_from_a_file_without_transitions,
# examples/unknown_dynamics.py
@pytest.mark.slow
def test_gridworld_without_a_model_draws_the_three_modes(tmp_path):
    code = main(["gridworld", "--size", "2", "--out", str(tmp_path), "--transitions",
                 "bayesian", "--support", "mdp", *TINY])
    assert code == 0
    for mode in ("empirical", "bayesian"):
        data = load_posterior(tmp_path / f"gridworld2_{mode}_posterior.nc")
        assert data.posterior.attrs["transitions"] == mode
    assert (tmp_path / "gridworld2_dynamics_histograms.png").exists()
    assert (tmp_path / "gridworld2_transition_posterior.png").exists()
