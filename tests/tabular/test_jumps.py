"""The exact target's log Jacobian as a cell jump (valuewalk.tabular.inference.valuewalk.jumps)
against dense LUs, and the ValueWalk target's refraction pieces against its exact density."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import valuewalk as vw
from valuewalk.core.errors import InputError
from valuewalk.tabular.inference.valuewalk import ValueWalkConfig, build_target
from valuewalk.tabular.inference.valuewalk.jumps import greedy_log_det_jump
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp.bellman import SparseMDP


def _dense_log_det(mdp, policy):
    states = np.arange(mdp.num_states)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * mdp.transitions[states, policy]
    return np.linalg.slogdet(matrix)[1], np.linalg.inv(matrix)


def test_a_chain_of_greedy_changes_tracks_the_dense_determinant_and_inverse():
    mdp, _ = vw.tabular.gridworld(4)
    jump = greedy_log_det_jump(SparseMDP.from_mdp(mdp), lambda z: z)
    rng = np.random.default_rng(0)
    policy = rng.integers(0, mdp.num_actions, mdp.num_states)
    value, inverse = jump.init_fn(jnp.asarray(policy))
    np.testing.assert_allclose(value, _dense_log_det(mdp, policy)[0], atol=1e-12)
    moved = 0.0
    for _ in range(40):  # 40 one-state changes in a row, each by the rank-one update
        state, action = int(rng.integers(mdp.num_states)), int(rng.integers(mdp.num_actions))
        current = jnp.asarray(policy.copy())  # JAX may alias a NumPy buffer; policy changes
        delta, inverse = jump.change_fn(inverse, current, state, action)
        before = _dense_log_det(mdp, policy)[0]
        policy[state] = action
        after, dense_inverse = _dense_log_det(mdp, policy)
        np.testing.assert_allclose(delta, after - before, atol=1e-10)
        np.testing.assert_allclose(inverse, dense_inverse, atol=1e-9)
        moved += abs(after - before)
    assert moved > 0.1  # the check can fail: the changes move the determinant


@pytest.mark.parametrize("rank", [3, 32])
def test_the_banded_cache_tracks_the_dense_determinant_through_its_rebuilds(rank):
    from valuewalk.tabular.mdp.banded import block_layout

    mdp, _ = vw.tabular.gridworld(6)
    indices, probabilities = mdp.successors
    jump = greedy_log_det_jump(SparseMDP.from_mdp(mdp), lambda z: z,
                               layout=block_layout(indices, probabilities > 0), rank=rank)
    change_fn = jax.jit(jump.change_fn)
    rng = np.random.default_rng(0)
    policy = rng.integers(0, mdp.num_actions, mdp.num_states)
    value, cache = jump.init_fn(jnp.asarray(policy))
    np.testing.assert_allclose(value, _dense_log_det(mdp, policy)[0], atol=1e-12)
    moved, rebuilds = 0.0, 0
    for _ in range(60):  # more changes than the rank: the cache is rebuilt on the way
        if int(jump.room_fn(cache)) == 0:
            cache, rebuilds = jump.init_fn(jnp.asarray(policy.copy()))[1], rebuilds + 1
        state, action = int(rng.integers(mdp.num_states)), int(rng.integers(mdp.num_actions))
        current = jnp.asarray(policy.copy())  # JAX may alias a NumPy buffer; policy changes
        delta, cache = change_fn(cache, current, state, action)
        before = _dense_log_det(mdp, policy)[0]
        policy[state] = action
        after = _dense_log_det(mdp, policy)[0]
        np.testing.assert_allclose(delta, after - before, atol=1e-10)
        moved += abs(after - before)
    assert moved > 0.1 and rebuilds == (60 - 1) // rank


def _drift_ends(jump, positions, momenta, duration):
    from blackjax.mcmc import metrics

    from valuewalk.core.kernels.refraction import crossings_fn

    kinetic = metrics.default_metric(jnp.ones(positions.shape[-1])).kinetic_energy
    return jax.jit(jax.vmap(crossings_fn(jump, kinetic), in_axes=(0, 0, None)))(
        positions, momenta, duration)


def test_refraction_with_the_banded_cache_drifts_as_with_the_dense_inverse():
    # exact target on a 6x6 gridworld: the same drifts (vmapped, so that the rebuild loop runs
    # for some chains and not others) with the dense inverse and with a banded cache of rank 2,
    # rebuilt many times a drift
    from valuewalk.tabular.mdp.banded import block_layout

    mdp, reward = vw.tabular.gridworld(6)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    target = build_target(mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
                          ValueWalkConfig(correction="refraction"))
    indices, probabilities = mdp.successors
    banded = greedy_log_det_jump(SparseMDP.from_mdp(mdp), target.jump.logits_fn,
                                 dimension=mdp.num_states,
                                 layout=block_layout(indices, probabilities > 0), rank=2)
    rng = np.random.default_rng(3)
    positions = jnp.asarray(target.map_variable.reshape(1, -1)
                            + rng.normal(size=(4, mdp.num_states)))
    momenta = jnp.asarray(rng.normal(size=(4, mdp.num_states)) * 3)
    dense_end = _drift_ends(target.jump, positions, momenta, 2.0)
    banded_end = _drift_ends(banded, positions, momenta, 2.0)
    assert int(dense_end.crossings.min()) > 4  # every drift rebuilds the rank-2 cache
    np.testing.assert_array_equal(banded_end.crossings, dense_end.crossings)
    np.testing.assert_array_equal(banded_end.policy, dense_end.policy)
    np.testing.assert_allclose(banded_end.position, dense_end.position, atol=1e-9)
    np.testing.assert_allclose(banded_end.momentum, dense_end.momentum, atol=1e-9)
    np.testing.assert_allclose(banded_end.value, dense_end.value, atol=1e-9)


@pytest.mark.slow  # two samplers' compilations, about a minute
def test_the_sampler_with_the_banded_cache_draws_what_it_draws_with_the_dense_inverse():
    # the exact target on the 6x6 gridworld, the banded cache forced (it is taken above
    # banded_jump_min_states states): same seed, same draws to rounding over a few draws
    # (over many, rounding differences grow through the trajectories' reflect-or-refract
    # decisions, as between any two floating-point paths of the same chain)
    mdp, reward = vw.tabular.gridworld(6)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    chains = vw.ChainConfig(num_chains=2, num_warmup=2, num_samples=3, seed=0,
                            progress=False)
    config = ValueWalkConfig(correction="refraction", determinant="banded")

    def draws():
        posterior = sample_posterior(mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
                                                valuewalk=config, chains=chains)
        return posterior.posterior["reward"].values

    dense = draws()
    # the banded cache from 0 states on; the dense inverse refused
    config = dataclasses.replace(config, banded_jump_min_states=0, refraction_max_states=4)
    np.testing.assert_allclose(draws(), dense, atol=1e-6)


def test_refraction_pieces_add_up_to_the_exact_density():
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    model = vw.tabular.ModelConfig(rationality=1.0)
    target = build_target(mdp, demos, model, ValueWalkConfig(correction="refraction"))
    assert target.surrogate == "none" and target.jump is not None
    rng = np.random.default_rng(1)
    for _ in range(10):
        z = jnp.asarray(rng.normal(size=mdp.num_states) * 2)
        policy = jnp.argmax(target.jump.logits_fn(z), axis=-1)
        pieces = target.smooth_logdensity_fn(z) + target.jump.init_fn(policy)[0]
        np.testing.assert_allclose(pieces, target.logdensity_fn(z), atol=1e-9)
        # the tabulated normals are the logits' gradients
        gradient = jax.jacfwd(target.jump.logits_fn)(z)
        np.testing.assert_allclose(target.jump.logit_gradients, gradient, atol=1e-12)
        # and the rates along a velocity are the product with them
        velocity = jnp.asarray(rng.normal(size=mdp.num_states))
        np.testing.assert_allclose(target.jump.logit_rates_fn(velocity),
                                   jnp.einsum("sad,d->sa", gradient, velocity), atol=1e-12)
    default = build_target(mdp, demos, model)
    np.testing.assert_allclose(default.logdensity_fn(z), target.logdensity_fn(z), atol=1e-9)


def test_a_whitening_without_forward_mode_takes_its_rates_from_the_tabulated_gradients():
    # the bellman-diagonal whitening of large state-value chains (forced at 9 states) solves by
    # a sparse LU whose custom VJP has no forward mode
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    target = build_target(mdp, demos, vw.tabular.ModelConfig(rationality=1.0),
                          ValueWalkConfig(correction="refraction",
                                          dense_whitening_max_dimension=2, band_whitening=False))
    assert target.whitening == "bellman-diagonal"
    assert target.jump.logit_rates_fn is None and target.jump.logit_gradients is not None
    z = jnp.ones(mdp.num_states)
    np.testing.assert_allclose(target.jump.logit_gradients,
                               jax.jacrev(target.jump.logits_fn)(z), atol=1e-12)


@pytest.mark.parametrize("options, message", [
    (dict(surrogate="self-loop"), "takes no surrogate"),
    (dict(guide_temperature=3.0), "has no guide"),
    (dict(surrogate_sharpness=10.0), "has no guide"),
])
def test_refraction_refuses_guide_options(options, message):
    with pytest.raises(InputError, match=message):
        ValueWalkConfig(correction="refraction", **options)


def test_refraction_refuses_mdps_beyond_its_dense_inverse():
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    with pytest.raises(InputError, match="takes up to 4 states then"):
        build_target(mdp, demos, vw.tabular.ModelConfig(),
                     ValueWalkConfig(correction="refraction", refraction_max_states=4))


def test_auto_correction_is_refraction_up_to_its_limit_unless_a_guide_is_asked_for():
    from valuewalk.tabular.inference.valuewalk import REFRACTION_AUTO_MAX_STATES

    config = ValueWalkConfig()
    assert config.correction == "auto"
    assert config.correction_for(9) == config.correction_for(REFRACTION_AUTO_MAX_STATES) \
        == "refraction"
    assert config.correction_for(REFRACTION_AUTO_MAX_STATES + 1) == "trajectory"
    for guided in (dict(surrogate="self-loop"), dict(surrogate="none"),
                   dict(surrogate_sharpness=10.0), dict(guide_temperature=3.0)):
        assert ValueWalkConfig(**guided).correction_for(144) == "trajectory"
    assert ValueWalkConfig(policy="soft", jacobian=False).correction_for(144) == "trajectory"
    assert ValueWalkConfig(correction="draw").correction_for(144) == "draw"
