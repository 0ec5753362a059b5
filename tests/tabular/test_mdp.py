"""TabularMDP from successor lists: the same MDP as from the dense array, one-line errors, files,
and policy evaluation above the dense-solve limit."""

import numpy as np
import pytest
from conftest import random_mdp

import valuewalk as vw
from valuewalk.core.errors import InputError
from valuewalk.tabular.mdp import TabularMDP, optimal_q_values, policy_q_values
from valuewalk.tabular.mdp import core as mdp_module
from valuewalk.tabular.mdp.io import load_mdp, save_mdp
from valuewalk.tabular.mdp.random_mdp import random_mdp as sparse_random_mdp
from valuewalk.tabular.model import ModelConfig, fingerprint


def _shuffled_successors(rng, mdp):
    """The dense MDP's non-zeros as successor lists in random order, with a zero entry and one
    probability split over two repeated entries (all of which must merge away)."""
    num_states, num_actions, _ = mdp.transitions.shape
    width = int((mdp.transitions > 0).sum(axis=2).max()) + 2
    indices = np.zeros((num_states, num_actions, width), dtype=np.int64)
    probabilities = np.zeros((num_states, num_actions, width))
    for s in range(num_states):
        for a in range(num_actions):
            support = np.flatnonzero(mdp.transitions[s, a])
            order = rng.permutation(len(support))
            indices[s, a, :len(support)] = support[order]
            probabilities[s, a, :len(support)] = mdp.transitions[s, a, support[order]]
            half = probabilities[s, a, 0] / 2
            probabilities[s, a, 0] = half
            indices[s, a, len(support)] = indices[s, a, 0]
            probabilities[s, a, len(support)] = half
            indices[s, a, len(support) + 1] = rng.integers(num_states)  # probability 0
    return indices, probabilities


def test_successor_lists_give_the_same_mdp_as_the_dense_array(rng):
    dense = random_mdp(rng, 8, 3, num_terminal=1, sparsity=0.6)
    sparse = TabularMDP.from_successors(*_shuffled_successors(rng, dense), dense.discount,
                                        dense.terminal)
    np.testing.assert_allclose(sparse.transitions, dense.transitions, atol=1e-15)
    assert sparse.successor_indices.shape == dense.successor_indices.shape
    np.testing.assert_array_equal(sparse.successor_indices, dense.successor_indices)
    np.testing.assert_allclose(sparse.successor_probabilities, dense.successor_probabilities,
                               atol=1e-15)
    assert sparse.num_nonzero == int(np.count_nonzero(dense.transitions))


def test_fingerprint_does_not_depend_on_how_the_mdp_was_given():
    mdp, reward = vw.tabular.gridworld(3)
    again = TabularMDP(np.array(mdp.transitions), mdp.discount, mdp.terminal)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    model = ModelConfig()
    assert fingerprint(mdp, demos, model, None) == fingerprint(again, demos, model, None)
    other = TabularMDP(np.array(mdp.transitions)[::-1, :, ::-1], mdp.discount, mdp.terminal)
    assert fingerprint(other, demos, model, None) != fingerprint(mdp, demos, model, None)


def test_mdp_is_immutable():
    mdp, _ = vw.tabular.gridworld(2)
    with pytest.raises(AttributeError, match="immutable"):
        mdp.discount = 0.5
    with pytest.raises(ValueError):
        mdp.successor_probabilities[0, 0, 0] = 1.0


BAD_SUCCESSORS = {
    "shape": (lambda i, p: (i[..., :2], p), "both have shape (S, A, K)"),
    "float indices": (lambda i, p: (i.astype(float), p), "must be integers"),
    "out of range": (lambda i, p: (np.where(i == 2, 7, i), p), "out of range [0, 4)"),
    "negative": (lambda i, p: (i, p * np.r_[-1.0, 1.0, 1.0]), "negative probability"),
    "nan": (lambda i, p: (i, np.where(p > 0.5, np.nan, p)), "NaN"),
    "row sum": (lambda i, p: (i, p * 0.9), "sums to"),
}


@pytest.mark.parametrize("case", sorted(BAD_SUCCESSORS))
def test_bad_successor_lists_raise_one_line(case):
    rng = np.random.default_rng(0)
    indices = rng.integers(0, 4, size=(4, 2, 3))
    probabilities = rng.dirichlet(np.ones(3), size=(4, 2))
    change, message = BAD_SUCCESSORS[case]
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[")) as error:
        TabularMDP.from_successors(*change(indices, probabilities), 0.9)
    assert "\n" not in str(error.value)


def test_an_index_at_probability_zero_may_be_anything():
    indices = np.array([[[0, 99]], [[1, -5]]])
    probabilities = np.array([[[1.0, 0.0]], [[1.0, 0.0]]])
    mdp = TabularMDP.from_successors(indices, probabilities, 0.9)
    np.testing.assert_array_equal(mdp.transitions[:, 0], np.eye(2))


def test_dense_transitions_of_a_huge_mdp_are_refused_in_one_line():
    mdp, _ = sparse_random_mdp(6000, 4, 3)  # 6000 x 4 x 6000 entries: 1.07 GiB, above the limit
    assert mdp.num_states ** 2 * mdp.num_actions > mdp_module.DENSE_MAX_ENTRIES
    with pytest.raises(InputError, match="dense transitions of a 6000-state MDP"):
        mdp.transitions  # noqa: B018


def test_sparse_file_round_trip(tmp_path):
    mdp, _ = sparse_random_mdp(1100, 3, 4, seed=2)  # above DENSE_FILE_MAX_STATES (1024)
    save_mdp(tmp_path / "mdp.npz", mdp)
    with np.load(tmp_path / "mdp.npz") as data:
        assert "transitions" not in data.files
    again = load_mdp(tmp_path / "mdp.npz")
    np.testing.assert_array_equal(again.successor_indices, mdp.successor_indices)
    np.testing.assert_array_equal(again.successor_probabilities, mdp.successor_probabilities)
    assert again.discount == mdp.discount


def test_policy_evaluation_by_gmres_matches_the_dense_solve():
    mdp, reward = sparse_random_mdp(300, 4, 5, seed=3)
    dense_q, dense_policy = optimal_q_values(mdp, reward, solver="dense")
    sparse_q, sparse_policy = optimal_q_values(mdp, reward, solver="gmres")
    np.testing.assert_array_equal(sparse_policy, dense_policy)
    np.testing.assert_allclose(sparse_q, dense_q, atol=1e-9)
    policy = np.random.default_rng(0).integers(0, 4, size=300)
    np.testing.assert_allclose(policy_q_values(mdp, reward, policy, "gmres"),
                               policy_q_values(mdp, reward, policy, "dense"), atol=1e-9)
    with pytest.raises(InputError, match="solver must be one of"):
        policy_q_values(mdp, reward, policy, "lu")


def test_next_state_draws_follow_the_transitions():
    mdp, _ = sparse_random_mdp(5, 2, 3, seed=4)
    rng = np.random.default_rng(0)
    draws = np.array([mdp.sample_next_state(rng, 1, 0) for _ in range(20000)])
    frequencies = np.bincount(draws, minlength=5) / draws.size
    expected = mdp.transitions[1, 0]
    assert np.all(np.abs(frequencies - expected) <= 4 * np.sqrt(expected * (1 - expected)
                                                                 / draws.size) + 1e-12)


@pytest.mark.parametrize("width", [2, 3, 6])
def test_gridworld_from_successor_lists_is_the_dense_construction_bit_for_bit(width):
    """The gridworld as the authors' code builds it: a dense array, 0.9 to the intended cell and
    0.02 to every action's cell, summed in that order."""
    from valuewalk.tabular.mdp.gridworld import _MOVES, _target

    dense = np.zeros((width * width, len(_MOVES), width * width))
    for row in range(width):
        for col in range(width):
            targets = [_target(row, col, move, width, width) for move in _MOVES]
            for action, target in enumerate(targets):
                dense[row * width + col, action, target] += 0.9
                for other in targets:
                    dense[row * width + col, action, other] += 0.02
    np.testing.assert_array_equal(vw.tabular.gridworld(width)[0].transitions, dense)


def test_the_cell_gridworld_has_a_terminal_goal_a_jail_and_typed_rewards():
    """The PAC-style gridworld: the jail keeps whoever enters it (so its value is its reward
    for ever), the goal is the one terminal state, each cell's reward is its type's, the
    other cells move as the paper's gridworld; a seed is a layout."""
    from valuewalk.tabular.mdp.cell_gridworld import (
        CELL_REWARDS,
        GOAL_REWARD,
        JAIL_REWARD,
        cell_gridworld,
    )

    mdp, reward, cells = cell_gridworld(6, seed=3)
    plain, _ = vw.tabular.gridworld(6)
    jail, goal = int(np.flatnonzero(cells == "jail")[0]), 35
    assert list(cells).count("jail") == 1 and cells[0] == "plain" and cells[goal] == "goal"
    assert np.flatnonzero(mdp.terminal).tolist() == [goal]
    np.testing.assert_array_equal(mdp.transitions[jail, :, jail], 1.0)
    others = np.arange(36) != jail
    np.testing.assert_array_equal(mdp.transitions[others], plain.transitions[others])
    assert reward[jail] == JAIL_REWARD and reward[goal] == GOAL_REWARD
    assert all(reward[s] == CELL_REWARDS[c] for s, c in enumerate(cells)
               if c in CELL_REWARDS)
    optimal, _ = optimal_q_values(mdp, reward)
    np.testing.assert_allclose(optimal[jail], JAIL_REWARD / (1 - mdp.discount))
    again, _, same = cell_gridworld(6, seed=3)
    assert (same == cells).all() and np.array_equal(again.transitions, mdp.transitions)
    assert not (cell_gridworld(6, seed=4)[2] == cells).all()
    with pytest.raises(InputError, match="at least 3x3 cells, got size 2"):
        cell_gridworld(2)
