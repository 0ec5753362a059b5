"""Simulator successors (the model-based successor set)."""


import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.cli import main
from valuewalk.continuous.config import ContinuousConfig
from valuewalk.core.errors import InputError
from valuewalk.data.transitions import (
    KEYS,
    Transitions,
)


def test_simulator_successors_reproduce_the_recorded_ones_and_cover_every_action(cartpole):
    from valuewalk.continuous.successors import simulator_successor_set
    from valuewalk.continuous.target import ContinuousTarget

    data = Transitions(*(getattr(cartpole, key)[:60] for key in KEYS[:-1]),
                       cartpole.returns[:1])
    successors = simulator_successor_set("CartPole-v1", data, 2)
    assert successors.next_observations.shape == (120, 1, 4)
    taken = successors.next_observations[2 * np.arange(60) + data.actions, 0]
    np.testing.assert_allclose(taken, data.next_observations, atol=1e-6)  # float32 records
    # Rewards at every (state, action) against a plain loop over the simulator's successors.
    config = ContinuousConfig(hidden_sizes=(4,))
    target = ContinuousTarget(data, 2, config, successors)
    flat = jnp.asarray(target.map_fits(1, 0)[0])
    rewards = np.asarray(target.reward_fn(flat))
    params = target.unravel(flat)
    for m in (0, 1, 57, 119):
        state = data.observations[successors.state_index[m]]
        q_now = np.asarray(target.q_values_fn(params, jnp.asarray(state)))
        q_next = np.asarray(target.q_values_fn(
            params, jnp.asarray(successors.next_observations[m, 0])))
        expected = q_now[successors.actions[m]] - 0.95 * successors.continues[m, 0] * q_next.max()
        assert rewards[m] == pytest.approx(expected, rel=1e-9, abs=1e-12)


CONTROL_TINY = ["--env", "CartPole-v1", "--episodes", "2", "--chains", "2", "--warmup", "5",
                "--samples", "5", "--max-tree-depth", "3", "--training-steps", "50",
                "--max-minutes", "0.05", "--no-progress"]


def test_simulator_successors_refuse_environments_that_cannot_be_set():
    from valuewalk.continuous.simulators import simulator_successors

    with pytest.raises(InputError, match="state can be set"):
        simulator_successors("LunarLander-v3", np.zeros((1, 8)), 4)


@pytest.mark.slow  # make test-slow; fast: the set itself (the first test), the CLI's control runs
def test_control_run_samples_with_the_simulator_set(tmp_path, capsys, cartpole_file):
    out = tmp_path / "simulator"
    code = main(["control", "run", "--method", "valuewalk", "--successors", "simulator",
                 "--demos", str(cartpole_file), "--trajectories", "1", "--split", "2",
                 "--out", str(out), *CONTROL_TINY])
    assert code == 0, capsys.readouterr().err
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    # the simulator set was built and sampled with: every demonstrated state with each of
    # CartPole's 2 actions (the empirical set has the demonstrated pairs alone)
    assert metrics["successor_points"] == 2 * metrics["train_pairs"] > 0
