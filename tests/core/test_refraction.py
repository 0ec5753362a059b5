"""The refractive leapfrog (valuewalk.core.kernels.refraction) on toy piecewise densities.

The toys: ``z [2]`` standard normal times ``exp(sum_s table[s, argmax_a (W z + b)[s, a]])``, two
rows of three actions, with boundaries in general position (``GENERAL``) and with the two
rows' boundaries on the same lines (``SHARED``, as for two states with mirrored transitions:
one boundary that changes two rows at once). Their cell probabilities and means come from iid
normal draws, which share no code with the sampler. The integrator's invariants (energy kept
across every boundary, reversibility, unit volume) are checked to rounding; NUTS with it must
match the iid reference within Monte Carlo error, and the same NUTS without the jumps (the
negative control) must not.
"""

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from blackjax.mcmc import metrics
from blackjax.mcmc.integrators import IntegratorState

from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.kernels.nuts import build_kernel
from valuewalk.core.kernels.refraction import CellJump, crossings_fn, refractive_leapfrog

K = 4.0
WEIGHTS = jnp.array([[[1.0, 0.0], [-0.5, 0.9], [-0.5, -0.9]],
                     [[0.3, 1.0], [0.2, -1.0], [-1.2, 0.1]]])  # [S, A, D]
OFFSETS = jnp.array([[0.0, 0.2, -0.1], [0.3, 0.0, 0.0]])
TABLE = jnp.array([[0.0, -1.5, 1.0], [0.5, -2.0, 0.0]])  # the jump's value per (row, action)


def jump_value(policy):
    return jnp.sum(TABLE[jnp.arange(2), policy])


def smooth(position):
    return -0.5 * jnp.sum(position**2)


class Toy:
    """The toy density for logits ``weights [S, A, D] z + offsets [S, A]``."""

    def __init__(self, weights, offsets):
        self.weights, self.offsets = np.asarray(weights), np.asarray(offsets)
        self.jump = CellJump(
            logits_fn=self.logits,
            init_fn=lambda policy: (jump_value(policy), jnp.zeros(())),
            change_fn=lambda cache, policy, row, action: (
                TABLE[row, action] - TABLE[row, policy[row]], cache))

    def logits(self, position):
        return jnp.einsum("sad,d->sa", self.weights, position) + self.offsets

    def exact(self, position):
        return smooth(position) + jump_value(jnp.argmax(self.logits(position), axis=-1))

    def cells(self, draws):  # NumPy, draws [..., 2] -> int [..., S]
        return np.argmax(np.einsum("sad,...d->...sa", self.weights, draws) + self.offsets, -1)


GENERAL = Toy(WEIGHTS, OFFSETS)
# row 1's logits are twice row 0's: both rows change their argmax on the same lines
SHARED = Toy(np.stack([WEIGHTS[0], 2 * WEIGHTS[0]]), np.stack([OFFSETS[0], 2 * OFFSETS[0]]))
TOYS = {"general": GENERAL, "shared": SHARED}
INVERSE_MASS = jnp.array([0.7, 1.6])
KINETIC = metrics.default_metric(INVERSE_MASS).kinetic_energy


def _random_drifts(count, seed=0, scale=2.0):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.normal(size=(count, 2)) * scale),
            jnp.asarray(rng.normal(size=(count, 2)) * scale / np.sqrt(INVERSE_MASS)))


@pytest.mark.parametrize("name", TOYS)
def test_a_drift_keeps_the_energy_across_every_boundary(name):
    toy = TOYS[name]
    drift = jax.jit(jax.vmap(crossings_fn(toy.jump, KINETIC), in_axes=(0, 0, None)))
    positions, momenta = _random_drifts(200)
    end = drift(positions, momenta, 1.5)
    assert int(jnp.sum(end.crossings > 0)) > 50  # the check can fail: boundaries are met
    start_energy = jax.vmap(KINETIC)(momenta) - jax.vmap(
        lambda z: toy.exact(z) - smooth(z))(positions)
    end_energy = jax.vmap(KINETIC)(end.momentum) - end.value
    np.testing.assert_allclose(end_energy, start_energy, atol=1e-10)
    # the carried value and cell are those of the end position
    np.testing.assert_array_equal(end.policy, toy.cells(np.asarray(end.position)))
    np.testing.assert_allclose(end.value, jax.vmap(jump_value)(end.policy), atol=1e-12)
    # some boundaries refract: the kinetic energy changes (a reflection keeps it)
    kinetic_change = jax.vmap(KINETIC)(end.momentum) - jax.vmap(KINETIC)(momenta)
    assert int(jnp.sum(jnp.abs(kinetic_change) > 1e-6)) > 20


@pytest.mark.parametrize("name", TOYS)
def test_a_drift_is_reversible(name):
    drift = jax.jit(jax.vmap(crossings_fn(TOYS[name].jump, KINETIC), in_axes=(0, 0, None)))
    positions, momenta = _random_drifts(200, seed=1)
    forward = drift(positions, momenta, 1.5)
    back = drift(forward.position, -forward.momentum, 1.5)
    np.testing.assert_allclose(back.position, positions, atol=1e-9)
    np.testing.assert_allclose(-back.momentum, momenta, atol=1e-9)
    # and a negative duration (NUTS's backward steps) runs the same path backwards
    backwards = drift(forward.position, forward.momentum, -1.5)
    np.testing.assert_allclose(backwards.position, positions, atol=1e-9)
    np.testing.assert_allclose(backwards.momentum, momenta, atol=1e-9)


@pytest.mark.parametrize("name", TOYS)
def test_a_leapfrog_step_preserves_volume(name):
    leapfrog = refractive_leapfrog(smooth, TOYS[name].jump)
    one_step = leapfrog.integrator(None, KINETIC)

    def phase_map(phase):
        state = leapfrog.init(phase[:2])
        end = one_step(IntegratorState(phase[:2], phase[2:], state.logdensity,
                                       state.logdensity_grad), 0.8)
        return jnp.concatenate([end.position, end.momentum])

    positions, momenta = _random_drifts(50, seed=2)
    phases = jnp.concatenate([positions, momenta], axis=1)
    determinants = jax.vmap(lambda x: jnp.linalg.det(jax.jacfwd(phase_map)(x)))(phases)
    np.testing.assert_allclose(determinants, 1.0, atol=1e-8)


def test_a_drift_stopped_by_max_crossings_is_never_drawn_and_is_counted():
    """With ``max_crossings`` 1 a long drift meets more boundaries than it may cross: its end
    state has log density -inf (NUTS ends the trajectory there as a divergence), and the
    kernel records ``truncated_drift``; with the default bound no drift is truncated."""
    leapfrog = refractive_leapfrog(smooth, GENERAL.jump, max_crossings=1)
    one_step = leapfrog.integrator(None, KINETIC)
    positions, momenta = _random_drifts(100, seed=3)

    def end_of(position, momentum):
        state = leapfrog.init(position)
        end = one_step(IntegratorState(position, momentum, state.logdensity,
                                       state.logdensity_grad), 3.0)
        return end.logdensity, end.logdensity_grad.truncated

    logdensity, truncated = jax.vmap(end_of)(positions, momenta)
    assert 10 < int(truncated.sum()) < 100  # some drifts meet a second boundary, some do not
    assert bool(jnp.all(jnp.isneginf(logdensity[truncated])))
    assert bool(jnp.all(jnp.isfinite(logdensity[~truncated])))
    config = ChainConfig(num_chains=2, num_warmup=0, num_samples=100, seed=0, progress=False)
    start = np.zeros((2, 2))
    for max_crossings, some in ((1, True), (100_000, False)):
        kernel = build_kernel(GENERAL.exact, integrator=refractive_leapfrog(
            smooth, GENERAL.jump, max_crossings=max_crossings))
        draws = run_chains(kernel, start, config).draws
        assert bool(draws["truncated_drift"].any()) == some
        assert np.all(draws["diverging"][draws["truncated_drift"]])
        assert np.all(np.isfinite(draws["lp"]))  # a truncated state is never drawn
        # boundaries met along the trajectory: at least one where a drift was truncated
        assert np.all(draws["boundaries"][draws["truncated_drift"]] >= 1)
    assert 0.5 < draws["boundaries"].mean() < draws["n_steps"].mean() * 10  # met, and bounded


def test_the_trajectory_boundaries_add_the_steps_crossings():
    """A trajectory's count adds each step's crossings from its start: two leapfrog steps
    forward from a state count what the two drifts met, and a smooth NUTS kernel counts 0."""
    leapfrog = refractive_leapfrog(smooth, GENERAL.jump)
    one_step = leapfrog.integrator(None, KINETIC)
    count = jax.vmap(crossings_fn(GENERAL.jump, KINETIC), in_axes=(0, 0, None))
    positions, momenta = _random_drifts(100, seed=3)

    def two_steps(position, momentum):
        state = leapfrog.init(position)
        first = one_step(IntegratorState(position, momentum, state.logdensity,
                                         state.logdensity_grad), 0.7)
        return first, one_step(first, 0.7)

    first, second = jax.vmap(two_steps)(positions, momenta)
    kicked = momenta + 0.35 * jax.vmap(jax.grad(smooth))(positions)  # the first half kick
    np.testing.assert_array_equal(first.logdensity_grad.crossings,
                                  count(positions, kicked, 0.7).crossings)
    again = first.momentum + 0.35 * jax.vmap(jax.grad(smooth))(first.position)
    np.testing.assert_array_equal(second.logdensity_grad.crossings,
                                  first.logdensity_grad.crossings
                                  + count(first.position, again, 0.7).crossings)
    assert int(second.logdensity_grad.crossings.sum()) > 50  # boundaries are met
    plain = build_kernel(smooth)
    config = ChainConfig(num_chains=2, num_warmup=0, num_samples=20, seed=0, progress=False)
    assert not run_chains(plain, np.zeros((2, 2)), config).draws["boundaries"].any()


def iid_reference(toy):
    """Row 0's cell probabilities and the mean of ``z`` under the toy density, by weighting
    4 million iid standard normal draws by ``exp(jump)`` (self-normalised; its error is far
    below the sampler's)."""
    draws = np.random.default_rng(7).normal(size=(4_000_000, 2))
    cells = toy.cells(draws)
    weights = np.exp(np.asarray(TABLE)[np.arange(2), cells].sum(axis=1))
    weights /= weights.sum()
    first_row = np.stack([np.sum(weights * (cells[:, 0] == a)) for a in range(3)])
    return np.concatenate([weights @ draws, first_row])


def _gap(toy, logdensity_fn, jump):
    """Largest |NUTS with ``jump`` refracted on ``logdensity_fn`` - iid reference| over the
    moments, in MCSEs of the sampler's draws."""
    kernel = build_kernel(logdensity_fn, integrator=refractive_leapfrog(smooth, jump))
    config = ChainConfig(num_chains=4, num_warmup=300, num_samples=2000, seed=0, progress=False)
    start = np.random.default_rng(0).normal(size=(4, 2))
    draws = run_chains(kernel, start, config).draws["position"]
    moments = np.concatenate([draws, (toy.cells(draws)[..., :1] == np.arange(3)).astype(float)],
                             axis=-1)
    data = az.convert_to_dataset({"m": moments})
    assert float(az.ess(data)["m"].min()) > 400
    error = az.mcse(data)["m"].values
    return float(np.max(np.abs(moments.mean((0, 1)) - iid_reference(toy)) / error))


@pytest.mark.parametrize("name", TOYS)
def test_nuts_with_refraction_samples_the_piecewise_density(name):
    toy = TOYS[name]
    exact_logdensity = lambda z: smooth(z) + jax.lax.stop_gradient(  # noqa: E731
        toy.exact(z) - smooth(z))
    assert _gap(toy, exact_logdensity, toy.jump) < K


def test_negative_control_without_the_jumps_fails():
    no_jump = GENERAL.jump._replace(init_fn=lambda policy: (jnp.zeros(()), jnp.zeros(())),
                                    change_fn=lambda cache, policy, row, action: (
                                        jnp.zeros(()), cache))
    assert _gap(GENERAL, smooth, no_jump) > K
