"""The sparse log determinant against NumPy's dense one, on every path it takes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_mdp

import valuewalk as vw
from valuewalk.core.errors import InputError
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig, build_target
from valuewalk.tabular.mdp import determinant


def dense_log_abs_det(mdp, policy):
    states = np.arange(mdp.num_states)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * mdp.transitions[states, policy]
    return np.linalg.slogdet(matrix)[1]


@pytest.mark.parametrize("case", ["gridworld", "random"])
def test_sparse_factor_matches_dense_slogdet(case, rng):
    if case == "gridworld":
        mdp = vw.tabular.gridworld(5)[0]  # self-loops merge with the diagonal; a terminal state
    else:
        mdp = random_mdp(rng, 30, 3, num_terminal=2, sparsity=0.8)
    rows = determinant.PolicyRows(mdp)
    for _ in range(5):
        policy = rng.integers(0, mdp.num_actions, mdp.num_states).astype(np.int32)
        assert np.isclose(determinant.sparse_factor(rows, policy)[1],
                          dense_log_abs_det(mdp, policy), atol=1e-10)


def test_the_host_function_is_vmapped_jitted_and_matches_dense(rng):
    """Two vmapped slots under jit, a fresh factorisation a policy, each counted."""
    mdp = vw.tabular.gridworld(6)[0]
    statistics = determinant.DeterminantStatistics(record=3)
    fn = jax.jit(jax.vmap(determinant.policy_log_abs_det_fn(mdp, statistics=statistics)))
    for _ in range(5):
        policies = rng.integers(0, 5, (2, 36)).astype(np.int32)
        values = np.asarray(fn(jnp.asarray(policies)))
        expected = [dense_log_abs_det(mdp, policy) for policy in policies]
        np.testing.assert_allclose(values, expected, atol=1e-9)
    assert statistics.factorizations == 10 and len(statistics.policies) == 3


@pytest.mark.parametrize("reward_type", ["state", "state-action"])
def test_sparse_and_dense_targets_give_the_same_density_and_gradient(reward_type, rng):
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0, reward_type=reward_type)
    targets = [build_target(mdp, demos, model, ValueWalkConfig(determinant=mode))
               for mode in ("dense", "sparse")]
    value_and_grad = [jax.jit(jax.vmap(jax.value_and_grad(t.logdensity_fn))) for t in targets]
    positions = jnp.asarray(rng.normal(size=(6, *targets[0].map_variable.shape)) * 2)
    (dense_value, dense_grad), (sparse_value, sparse_grad) = (f(positions) for f in value_and_grad)
    np.testing.assert_allclose(sparse_value, dense_value, atol=1e-9)
    np.testing.assert_allclose(sparse_grad, dense_grad, atol=1e-9)


def test_an_unknown_determinant_is_refused():
    with pytest.raises(InputError, match="determinant must be one of"):
        ValueWalkConfig(determinant="cholesky")


def test_policy_solve_and_its_gradient_match_dense_solves(rng):
    from valuewalk.tabular.mdp.policy_solve import policy_solve_fn

    mdp = random_mdp(rng, 20, 3, num_terminal=1, sparsity=0.7)
    policy = rng.integers(0, 3, 20)
    matrix = np.eye(20) - mdp.continuation[:, None] * mdp.transitions[np.arange(20), policy]
    solve, host_solve = policy_solve_fn(mdp, policy)
    right = rng.normal(size=(3, 20))
    weights = rng.normal(size=20)
    np.testing.assert_allclose(jax.jit(jax.vmap(solve))(right),
                               np.linalg.solve(matrix, right.T).T, atol=1e-12)
    gradient = jax.jit(jax.vmap(jax.grad(lambda b: jnp.sum(jnp.sin(solve(b)) * weights))))(right)
    expected = [np.linalg.solve(matrix.T, np.cos(np.linalg.solve(matrix, b)) * weights)
                for b in right]
    np.testing.assert_allclose(gradient, expected, atol=1e-12)
    np.testing.assert_allclose(host_solve(np.eye(20)), np.linalg.inv(matrix), atol=1e-12)


def test_auto_determinant_is_dense_small_and_sparse_large():
    from valuewalk.tabular.inference.valuewalk import DENSE_DETERMINANT_MAX_STATES

    config = ValueWalkConfig()
    assert config.determinant == "auto"
    assert config.determinant_for(DENSE_DETERMINANT_MAX_STATES) == "dense"
    assert config.determinant_for(DENSE_DETERMINANT_MAX_STATES + 1) == "sparse"
    assert ValueWalkConfig(determinant="dense").determinant_for(10**6) == "dense"


def test_the_bellman_whitening_is_attempted_on_grids_not_on_expanders():
    """The LU fill bound: a gridworld's Bellman operator has a narrow band after reverse
    Cuthill-McKee; uniform random successors do not (and their LU fills in)."""
    from valuewalk.tabular.inference.valuewalk import bellman_factor_affordable

    grid, _ = vw.tabular.gridworld(64)
    assert bellman_factor_affordable(grid, np.zeros(grid.num_states, dtype=int))
    expander, _ = vw.tabular.random_mdp(4096, seed=0)
    assert not bellman_factor_affordable(expander, np.zeros(4096, dtype=int))
