"""The block-tridiagonal log determinant against NumPy's dense one: values and gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_mdp

import valuewalk as vw
from valuewalk.tabular.inference.valuewalk import (
    BANDED_MIN_STATES,
    DENSE_DETERMINANT_MAX_STATES,
    ValueWalkConfig,
    build_target,
)
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.banded import (
    block_factor,
    block_layout,
    block_log_abs_det,
    block_matrix,
    block_solve,
    block_tridiagonal_log_abs_det,
)
from valuewalk.tabular.mdp.bellman import SparseMDP, log_abs_det_jacobian


def layout_of(mdp, block_size=None):
    indices, probabilities = mdp.successors
    return block_layout(indices, probabilities > 0, block_size)


def numpy_log_abs_det(mdp, weights):
    policy_transitions = np.einsum("sa,sat->st", weights, mdp.transitions)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * policy_transitions
    return np.linalg.slogdet(matrix)[1]


def permuted(mdp, permutation):
    """The same MDP with state ``s`` renamed ``permutation[s]``."""
    inverse = np.argsort(permutation)
    transitions = mdp.transitions[inverse][:, :, inverse]
    return TabularMDP(transitions, mdp.discount, mdp.terminal[inverse])


@pytest.mark.parametrize("case", ["gridworld", "shuffled gridworld", "random"])
def test_blocks_match_dense_slogdet_for_hard_and_soft_policies(case, rng):
    if case == "random":
        mdp = random_mdp(rng, 40, 3, num_terminal=2, sparsity=0.9)
    else:
        mdp = vw.tabular.gridworld(7)[0]  # self-loops, a terminal state, 49 states in 7 blocks
        if case == "shuffled gridworld":
            mdp = permuted(mdp, rng.permutation(49))
    layout = layout_of(mdp)
    model = SparseMDP.from_mdp(mdp)
    determinant = jax.jit(lambda weights: block_log_abs_det(
        layout, model.successor_probabilities, model.continuation, weights))
    for _ in range(4):
        hard = np.eye(mdp.num_actions)[rng.integers(0, mdp.num_actions, mdp.num_states)]
        soft = np.asarray(jax.nn.softmax(rng.normal(size=(mdp.num_states, mdp.num_actions)) * 3))
        for weights in (hard, soft):
            assert np.isclose(determinant(jnp.asarray(weights)),
                              numpy_log_abs_det(mdp, weights), atol=1e-10)


def test_reverse_cuthill_mckee_recovers_a_shuffled_grids_band(rng):
    """A 12 x 12 gridworld has bandwidth 12 in row-major order; shuffled, its natural order
    has a band of almost the whole matrix, and the ordering must find a narrow one again."""
    grid = vw.tabular.gridworld(12)[0]
    assert layout_of(grid).block_size == 12
    shuffled = layout_of(permuted(grid, rng.permutation(144)))
    assert shuffled.block_size <= 24
    assert shuffled.num_blocks * shuffled.block_size >= 144


def test_gradients_match_the_dense_lu(rng):
    """In the policy weights and the transition probabilities (the Bayesian-dynamics path)."""
    mdp = vw.tabular.gridworld(6)[0]
    layout = layout_of(mdp)
    model = SparseMDP.from_mdp(mdp)
    weights = jax.nn.softmax(jnp.asarray(rng.normal(size=(36, 5))), axis=-1)

    def with_probabilities(probabilities, weights, use_layout):
        changed = model._replace(successor_probabilities=probabilities)
        return log_abs_det_jacobian(changed, weights, layout if use_layout else None)

    blocks = jax.grad(with_probabilities, argnums=(0, 1))(
        model.successor_probabilities, weights, True)
    dense = jax.grad(with_probabilities, argnums=(0, 1))(
        model.successor_probabilities, weights, False)
    present = np.asarray(model.successor_probabilities) > 0
    np.testing.assert_allclose(np.asarray(blocks[0])[present], np.asarray(dense[0])[present],
                               atol=1e-10)
    np.testing.assert_allclose(blocks[1], dense[1], atol=1e-10)



def test_selected_inversion_gradient_is_the_inverse_transpose_on_the_blocks(rng):
    """The hand-written reverse rule against ``slogdet``'s on a random non-symmetric
    block-tridiagonal matrix (5 blocks of 3), under vmap; the first row's left and the last
    row's right blocks are not part of the matrix and get no gradient."""
    count, size = 5, 3
    blocks = 0.3 * rng.normal(size=(2, count, 3, size, size))
    blocks[:, :, 1] += 2 * np.eye(size)

    def dense_log_det(blocks):
        matrix = jnp.zeros((count * size, count * size))
        for i in range(count):
            for offset, column in ((0, i - 1), (1, i), (2, i + 1)):
                if 0 <= column < count:
                    matrix = matrix.at[i * size:(i + 1) * size,
                                       column * size:(column + 1) * size].set(blocks[i, offset])
        return jnp.linalg.slogdet(matrix)[1]

    blocks = jnp.asarray(blocks)
    ours = jax.vmap(jax.value_and_grad(block_tridiagonal_log_abs_det))(blocks)
    dense = jax.vmap(jax.value_and_grad(dense_log_det))(blocks)
    np.testing.assert_allclose(ours[0], dense[0], rtol=1e-12)
    np.testing.assert_allclose(ours[1], dense[1], atol=1e-12)
    assert float(jnp.abs(ours[1][:, 0, 0]).max()) == 0 == float(jnp.abs(ours[1][:, -1, 2]).max())

@pytest.mark.parametrize("case", ["gridworld", "shuffled gridworld"])
def test_the_block_factor_solves_like_numpy_in_elimination_order(case, rng):
    mdp = vw.tabular.gridworld(6)[0]
    if case == "shuffled gridworld":
        mdp = permuted(mdp, rng.permutation(36))
    layout = layout_of(mdp)
    assert layout.num_blocks > 2  # the sweeps cross several blocks
    model = SparseMDP.from_mdp(mdp)
    weights = np.eye(mdp.num_actions)[rng.integers(0, mdp.num_actions, mdp.num_states)]
    factor = jax.jit(block_factor)(block_matrix(layout, model.successor_probabilities,
                                                model.continuation, jnp.asarray(weights)))
    policy_transitions = np.einsum("sa,sat->st", weights, mdp.transitions)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * policy_transitions
    assert np.isclose(factor.log_abs_det, np.linalg.slogdet(matrix)[1], atol=1e-10)
    padded = layout.num_blocks * layout.block_size
    for _ in range(3):
        rhs = rng.normal(size=mdp.num_states)
        ordered = np.zeros(padded)
        ordered[:mdp.num_states] = rhs[layout.order]  # position i holds state order[i]
        solved = np.asarray(jax.jit(block_solve)(factor, jnp.asarray(ordered)))
        np.testing.assert_allclose(solved[:mdp.num_states], np.linalg.solve(matrix, rhs)[
            layout.order], atol=1e-11)
        np.testing.assert_allclose(solved[mdp.num_states:], 0.0, atol=1e-14)  # padding


def test_absent_slots_are_dropped_and_a_larger_block_changes_nothing(rng):
    mdp = vw.tabular.gridworld(5)[0]
    model = SparseMDP.from_mdp(mdp)
    weights = jnp.asarray(np.eye(5)[rng.integers(0, 5, 25)])
    expected = numpy_log_abs_det(mdp, np.asarray(weights))
    for block_size in (None, 7, 25):
        layout = layout_of(mdp, block_size)
        # padding slots point at state 0 with probability 0; give them mass that must vanish
        probabilities = jnp.where(jnp.asarray(mdp.successors[1] > 0),
                                  model.successor_probabilities, 0.3)
        value = block_log_abs_det(layout, probabilities, model.continuation, weights)
        assert np.isclose(value, expected, atol=1e-10)


def test_auto_takes_blocks_on_narrow_bands_only():
    config = ValueWalkConfig()
    assert config.determinant_for(144, 12) == "banded"
    assert config.determinant_for(BANDED_MIN_STATES - 1, 2) == "dense"
    assert config.determinant_for(2000, 1000) == "sparse"  # a random MDP's band
    assert config.determinant_for(DENSE_DETERMINANT_MAX_STATES, 200) == "dense"
    grid = vw.tabular.gridworld(12)[0]
    indices, probabilities = grid.successors
    assert config.determinant_layout(indices, probabilities > 0)[0] == "banded"
    expander = vw.tabular.random_mdp(400, seed=0)[0]
    indices, probabilities = expander.successors
    assert config.determinant_layout(indices, probabilities > 0) == ("sparse", None)
    assert ValueWalkConfig(jacobian=False).determinant_layout(
        *grid.successors[:1], grid.successors[1] > 0)[1] is None


@pytest.mark.parametrize("policy", ["hard", "soft"])
def test_banded_and_dense_targets_give_the_same_density_and_gradient(policy, rng):
    mdp, reward = vw.tabular.gridworld(4)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    targets = [build_target(mdp, demos, model, ValueWalkConfig(policy=policy, determinant=mode))
               for mode in ("dense", "banded")]
    positions = jnp.asarray(rng.normal(size=(6, 16)) * 2)
    (dense_value, dense_grad), (banded_value, banded_grad) = (
        jax.jit(jax.vmap(jax.value_and_grad(t.logdensity_fn)))(positions) for t in targets)
    np.testing.assert_allclose(banded_value, dense_value, atol=1e-9)
    np.testing.assert_allclose(banded_grad, dense_grad, atol=1e-9)


def test_the_surrogate_changes_the_guide_never_the_target(rng):
    """The exact density is the same whatever smooth surrogate the guide carries."""
    mdp, reward = vw.tabular.gridworld(4)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    configs = [dict(surrogate="self-loop"), dict(surrogate="soft-determinant"),
               dict(surrogate="none"), dict(surrogate="self-loop", surrogate_sharpness=5.0),
               dict(surrogate="soft-determinant", surrogate_sharpness=5.0),
               dict(surrogate="self-loop", guide_temperature=3.0)]
    targets = [build_target(mdp, demos, model, ValueWalkConfig(**options))
               for options in configs]
    positions = jnp.asarray(rng.normal(size=(6, 16)) * 2)
    exact = [jax.vmap(t.logdensity_fn)(positions) for t in targets]
    guides = [np.asarray(jax.vmap(t.guide_logdensity_fn)(positions)) for t in targets]
    for other in exact[1:]:
        np.testing.assert_allclose(other, exact[0], atol=1e-9)
    for other in guides[1:]:
        assert np.max(np.abs(other - guides[0])) > 1e-3
    with pytest.raises(vw.InputError, match="surrogate"):
        ValueWalkConfig(surrogate="two-cycles")


def test_auto_surrogate_is_the_soft_determinant_on_large_mdps_unless_the_lu_is_sparse():
    config = ValueWalkConfig(correction="trajectory")  # the guide's (auto: refraction to 300)
    assert config.surrogate == "auto"
    assert config.surrogate_for("dense", 144) == config.surrogate_for("banded", 576) \
        == "soft-determinant"
    assert config.surrogate_for("sparse", 10_000) == config.surrogate_for("dense", 36) \
        == "self-loop"
    assert ValueWalkConfig(surrogate="none").surrogate_for("banded", 576) == "none"
    mdp, reward = vw.tabular.gridworld(10)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    target = build_target(mdp, demos, model, config)
    assert (target.determinant, target.surrogate) == ("banded", "soft-determinant")
    default = build_target(mdp, demos, model)
    assert (default.correction, default.surrogate) == ("refraction", "none")
    paper = ValueWalkConfig(policy="soft", jacobian=False)
    paper_target = build_target(mdp, demos, model, paper)
    assert (paper_target.determinant, paper_target.surrogate) == ("none", "none")


def test_soft_determinant_guide_with_the_sparse_lu_is_refused():
    mdp, reward = vw.tabular.gridworld(4)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    config = ValueWalkConfig(surrogate="soft-determinant", determinant="sparse")
    with pytest.raises(vw.InputError, match="needs a banded or dense determinant"):
        build_target(mdp, demos, vw.tabular.ModelConfig(rationality=1.0), config)
