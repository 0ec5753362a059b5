"""The exact target's log Jacobian as a cell jump (valuewalk.tabular.jumps) against dense LUs,
and the ValueWalk target's refraction pieces against its exact density."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import valuewalk as vw
from valuewalk.core.errors import InputError
from valuewalk.tabular.bellman import SparseMDP
from valuewalk.tabular.jumps import greedy_log_det_jump
from valuewalk.tabular.valuewalk import ValueWalkConfig, build_target


def _dense_log_det(mdp, policy):
    states = np.arange(mdp.num_states)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * mdp.transitions[states, policy]
    return np.linalg.slogdet(matrix)[1], np.linalg.inv(matrix)


def test_a_chain_of_greedy_changes_tracks_the_dense_determinant_and_inverse():
    mdp, _ = vw.gridworld(4)
    jump = greedy_log_det_jump(SparseMDP.from_mdp(mdp), lambda z: z)
    rng = np.random.default_rng(0)
    policy = rng.integers(0, mdp.num_actions, mdp.num_states)
    value, inverse = jump.init_fn(jnp.asarray(policy))
    np.testing.assert_allclose(value, _dense_log_det(mdp, policy)[0], atol=1e-12)
    moved = 0.0
    for _ in range(40):  # 40 one-state changes in a row, each by the rank-one update
        state, action = int(rng.integers(mdp.num_states)), int(rng.integers(mdp.num_actions))
        delta = jump.delta_fn(inverse, jnp.asarray(policy), state, action)
        inverse = jump.update_fn(inverse, jnp.asarray(policy), state, action)
        before = _dense_log_det(mdp, policy)[0]
        policy[state] = action
        after, dense_inverse = _dense_log_det(mdp, policy)
        np.testing.assert_allclose(delta, after - before, atol=1e-10)
        np.testing.assert_allclose(inverse, dense_inverse, atol=1e-9)
        moved += abs(after - before)
    assert moved > 0.1  # the check can fail: the changes move the determinant


def test_refraction_pieces_add_up_to_the_exact_density():
    mdp, reward = vw.gridworld(3)
    demos = vw.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    model = vw.ModelConfig(rationality=1.0)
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


def test_a_whitening_without_forward_mode_takes_its_rates_from_the_tabulated_gradients(
        monkeypatch):
    # the bellman-diagonal whitening of large state-value chains (forced at 9 states) solves by
    # a sparse LU whose custom VJP has no forward mode
    from valuewalk.tabular import valuewalk

    monkeypatch.setattr(valuewalk, "DENSE_WHITENING_MAX_DIMENSION", 2)
    monkeypatch.setattr(valuewalk, "band_whitening_affordable", lambda *args: False)
    mdp, reward = vw.gridworld(3)
    demos = vw.boltzmann_demonstrations(mdp, reward, 60, 1.0, seed=0)
    target = build_target(mdp, demos, vw.ModelConfig(rationality=1.0),
                          ValueWalkConfig(correction="refraction"))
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


def test_refraction_refuses_mdps_beyond_its_dense_inverse(monkeypatch):
    from valuewalk.tabular import valuewalk

    monkeypatch.setattr(valuewalk, "REFRACTION_MAX_STATES", 4)
    mdp, reward = vw.gridworld(3)
    demos = vw.boltzmann_demonstrations(mdp, reward, 20, 1.0, seed=0)
    with pytest.raises(InputError, match="takes up to 4 states"):
        build_target(mdp, demos, vw.ModelConfig(), ValueWalkConfig(correction="refraction"))


def test_auto_correction_is_refraction_up_to_its_limit_unless_a_guide_is_asked_for():
    from valuewalk.tabular.valuewalk import REFRACTION_AUTO_MAX_STATES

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
