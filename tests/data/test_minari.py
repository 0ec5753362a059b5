"""Demonstrations as Minari datasets: written by ``demos generate --format minari``, read by
``control run --demos``, bad datasets refused in one line."""

import json

import gymnasium as gym
import h5py
import numpy as np
import pytest

from valuewalk.cli import main
from valuewalk.continuous.experts import generate_demonstrations
from valuewalk.core.errors import InputError
from valuewalk.data.minari import write_minari
from valuewalk.data.transitions import KEYS, load_transitions, save_transitions


def _one_line_error(capsys, code):
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert len(captured.err.strip().splitlines()) == 1
    return captured.err


@pytest.mark.parametrize("env_id", ["CartPole-v1", "valuewalk/SafeNavigation-v0"])
def test_minari_round_trip_matches_the_npz_file(tmp_path, env_id):
    episodes = generate_demonstrations(env_id, 3, seed=1, progress=False)
    write_minari(tmp_path / "dataset", episodes, env_id, "test/round-trip-v0", "test")
    save_transitions(tmp_path / "d.npz", episodes)
    from_minari = load_transitions(tmp_path / "dataset", env_id)
    from_npz = load_transitions(tmp_path / "d.npz")
    for key in KEYS:
        np.testing.assert_array_equal(getattr(from_minari, key), getattr(from_npz, key), key)
    # the data/ directory itself is a source too, and the returns are the rewards' sums
    again = load_transitions(tmp_path / "dataset" / "data")
    np.testing.assert_allclose(again.returns, [
        episodes.rewards[episodes.episode == e].sum() for e in range(3)])


def test_minari_id_from_the_local_database(tmp_path, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "db"))
    episodes = generate_demonstrations("CartPole-v1", 2, seed=0, progress=False)
    (tmp_path / "db" / "mine").mkdir(parents=True)
    write_minari(tmp_path / "db" / "mine" / "cartpole-v0", episodes, "CartPole-v1",
                 "mine/cartpole-v0", "test")
    assert "mine/cartpole-v0" in minari.list_local_datasets()
    data = load_transitions("minari:mine/cartpole-v0", "CartPole-v1")
    assert data.num_episodes == 2 and len(data) == len(episodes.actions)
    with pytest.raises(InputError, match="cannot read Minari dataset minari:mine/other-v0"):
        load_transitions("minari:mine/other-v0")


def test_generate_minari_then_control_run(tmp_path, capsys):
    dataset = tmp_path / "cartpole"
    code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "106",
                 "--format", "minari", "--out", str(dataset), "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0 and "worst episode" in out and "Minari dataset valuewalk/cartpole" in out
    code = main(["control", "run", "--method", "bc", "--env", "CartPole-v1", "--demos",
                 str(dataset), "--trajectories", "1", "--out", str(tmp_path / "bc"),
                 "--episodes", "2", "--training-steps", "50", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "bc" / "metrics.json").read_text())["method"] == "bc"
    # the same directory again is refused, and a dataset from another environment too
    code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "2",
                 "--format", "minari", "--out", str(dataset), "--no-progress"])
    assert "exists" in _one_line_error(capsys, code)
    code = main(["control", "run", "--method", "bc", "--env", "Acrobot-v1", "--demos",
                 str(dataset), "--trajectories", "1", "--out", str(tmp_path / "x")])
    assert "recorded in CartPole-v1, not Acrobot-v1" in _one_line_error(capsys, code)


def _dataset_with(tmp_path, name, observation_space=None, drop_field=None):
    import minari
    from minari.data_collector import EpisodeBuffer

    monkey_root = tmp_path / f"db-{name}"
    buffers = []
    rng = np.random.default_rng(0)
    for index in range(2):
        steps = 5
        observations = rng.normal(size=(steps + 1, 3)).astype(np.float32)
        if observation_space is not None:
            observations = {"x": observations}
        buffers.append(EpisodeBuffer(id=index, observations=observations,
                                     actions=rng.integers(2, size=steps), rewards=[1.0] * steps,
                                     terminations=[False] * (steps - 1) + [True],
                                     truncations=[False] * steps))
    space = observation_space or gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    import os

    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(monkey_root)
    try:
        minari.create_dataset_from_buffers(f"tests/{name}-v0", buffers, observation_space=space,
                                           action_space=gym.spaces.Discrete(2),
                                           data_format="hdf5")
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous
    path = monkey_root / "tests" / f"{name}-v0"
    if drop_field is not None:
        with h5py.File(path / "data" / "main_data.hdf5", "a") as file:
            del file["episode_1"][drop_field]
    return path


@pytest.mark.filterwarnings("ignore::UserWarning")  # Minari's advice on dataset metadata
def test_bad_minari_datasets_are_refused_in_one_line(tmp_path, capsys):
    good = _dataset_with(tmp_path, "good")
    data = load_transitions(good)  # no env_spec: nothing to compare --env with
    assert data.num_episodes == 2 and data.terminated.sum() == 2
    cases = {
        "observation space Dict": _dataset_with(
            tmp_path, "dict", observation_space=gym.spaces.Dict(
                {"x": gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)})),
        "cannot read the episodes.*rewards": _dataset_with(tmp_path, "norewards",
                                                           drop_field="rewards"),
        "No data found": tmp_path,  # a directory that holds no dataset
    }
    for message, path in cases.items():
        with pytest.raises(InputError, match=message):
            load_transitions(path)
    code = main(["control", "run", "--method", "bc", "--env", "CartPole-v1", "--demos",
                 str(good), "--trajectories", "1", "--out", str(tmp_path / "x")])
    # 2 episodes: fewer than the 100 held out, said in one line
    assert "held out" in _one_line_error(capsys, code)
