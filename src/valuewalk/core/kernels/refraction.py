"""A leapfrog integrator that crosses the jumps of a piecewise-constant log density exactly.

For a log density ``smooth(z) + jump(cell(z))`` whose second term is constant on cells and jumps
between them, plain leapfrog sees each jump as an energy error; NUTS then either shrinks its
step size until few trajectory points straddle a jump, or loses most of its trajectory's
weight to them. This integrator follows the smooth part by leapfrog kicks and, during each
drift, stops at every cell boundary the straight line crosses and *refracts or reflects* the
momentum there (Afshar & Domke 2015, "Reflection, refraction, and Hamiltonian Monte Carlo";
the reflection is also that of Pakman & Paninski's exact HMC for truncated Gaussians): with
``kappa`` the
momentum's component along the boundary's normal, in the metric of the mass matrix, and
``delta = jump(new cell) - jump(old cell)``,

* ``kappa^2 / 2 > -delta``: the chain enters the new cell and ``kappa`` becomes
  ``sign(kappa) sqrt(kappa^2 + 2 delta)``;
* otherwise it reflects: ``kappa -> -kappa``, and stays in its cell.

Either way the total energy ``-smooth - jump + kinetic`` is unchanged by the boundary, and the
drift map stays volume-preserving and reversible (ibid.; ``tests/core/test_refraction.py``
checks all three to rounding), so NUTS (BlackJAX's, with this ``integrator``) and its step-size
adaptation see the energy error of the smooth part only.

Cells here are those of a greedy policy: ``cell(z) = argmax_a logits(z)[s, a]`` at every row
``s``, with ``logits`` *affine* in ``z``. Boundaries are then hyperplanes and the first one on a
drift is found exactly by a minimum over ``S x A`` linear equations; a :class:`CellJump` gives
the jump's value at a cell and its change when one row's argmax changes (for ValueWalk the
log determinant and its rank-one update,
:func:`valuewalk.tabular.inference.valuewalk.jumps.greedy_log_det_jump`).

The smooth part must be continuous across the boundaries (the ValueWalk density without its
Jacobian is: the greedy max is continuous); its gradient may jump (a kick is volume-preserving
for any force). BlackJAX's states keep the cell, the jump's value and its cache beside the
gradient, in their ``logdensity_grad`` slot (:class:`JumpCarry`), so a drift starts from them
instead of recomputing them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from blackjax.mcmc.hmc import HMCState
from blackjax.mcmc.integrators import IntegratorState

__all__ = [
    "MAX_CROSSINGS", "COINCIDENT", "CellJump", "JumpCarry", "DriftState", "RefractiveLeapfrog",
    "refractive_leapfrog", "crossings_fn",
]

MAX_CROSSINGS = 100_000  # per drift; a drift that reaches it stops early (see crossings_fn)
COINCIDENT = 1e-10  # boundaries met within this relative time are one boundary


class CellJump(NamedTuple):
    """The piecewise-constant part of a log density, on the cells of a greedy policy.

    Attributes
    ----------
    logits_fn : position ``[D]`` -> ``[S, A]``, affine in the position; the cell is its
        argmax over the last axis, a policy ``int [S]``.
    init_fn : policy ``int [S]`` -> ``(value, cache)``: the jump's value at that cell and
        whatever makes a change cheap (a pytree of arrays of fixed shape).
    change_fn : ``(cache, policy, row, action)`` -> ``(delta, cache')``: the change of the
        value when ``policy[row]`` becomes ``action``, and the cache of that new cell (one
        function, so that what the two share, e.g. a solve, is computed once; called also
        where the momentum then reflects, and the new cache dropped). Several rows whose
        boundaries coincide change one after another, each by ``change_fn``.
    logit_gradients : optional ``[S, A, D]``, the gradient of each logit in the position
        (constant, the map being affine): a boundary's normal is then a difference of two
        rows; None: a VJP of ``logits_fn`` at every boundary.
    logit_rates_fn : optional velocity ``[D]`` -> ``[S, A]``, the logits' derivative along a
        velocity (linear; e.g. a JVP of ``logits_fn``, which costs what the map costs);
        None: a product with ``logit_gradients`` where given (``S A D`` multiply-adds), else
        a JVP of ``logits_fn``.
    room_fn : optional cache -> int, how many more rows ``change_fn`` can change before the
        cache must be rebuilt by ``init_fn`` at the current cell (a low-rank cache); None:
        unlimited. A drift that meets a boundary with fewer rows of room than rows to change
        rebuilds the cache there first (once for all rows of the boundary; a boundary with
        more rows than a fresh cache takes ends the drift as ``max_crossings`` does). The
        values must not depend on when the cache is rebuilt (to rounding), only the cost.
    """

    logits_fn: Callable[[jax.Array], jax.Array]
    init_fn: Callable[[jax.Array], tuple[jax.Array, Any]]
    change_fn: Callable[[Any, jax.Array, jax.Array, jax.Array], tuple[jax.Array, Any]]
    logit_gradients: jax.Array | None = None
    logit_rates_fn: Callable[[jax.Array], jax.Array] | None = None
    room_fn: Callable[[Any], jax.Array] | None = None


class JumpCarry(NamedTuple):
    """What the integrator keeps in the ``logdensity_grad`` slot of BlackJAX's states: the
    smooth part's gradient, and the cell with the jump's value and cache there (so that a
    drift starts without recomputing them; all are functions of the position), and two
    records that do not act on the dynamics: whether the drift into the state was truncated,
    and the boundaries met on the way from the trajectory's start (``init`` sets 0), so that
    a NUTS trajectory's boundaries are its two ends' counts added."""

    gradient: jax.Array
    policy: jax.Array
    value: jax.Array
    cache: Any
    truncated: jax.Array = False  # bool: the drift into this state met max_crossings
    crossings: jax.Array = 0  # int: boundaries met from the draw's start to this state


class DriftState(NamedTuple):
    position: jax.Array
    momentum: jax.Array
    velocity: jax.Array
    logits: jax.Array  # [S, A] at position
    logit_rates: jax.Array  # [S, A], d logits / dt along the velocity
    remaining: jax.Array  # time left in this drift
    policy: jax.Array  # int [S], the cell
    value: jax.Array  # the jump at the cell
    cache: Any
    crossings: jax.Array  # boundaries met so far (refracted or reflected)
    rebuild: jax.Array  # bool: the next boundary needs a rebuilt cache (room_fn)
    fresh: jax.Array  # bool: the cache was rebuilt and has changed no row since


class RefractiveLeapfrog(NamedTuple):
    """The integrator and the state it needs, for :func:`valuewalk.core.kernels.nuts.build_kernel`.

    Attributes
    ----------
    integrator : BlackJAX integrator factory ``(logdensity_fn, kinetic_energy_fn) ->
        one_step(state, step_size)``; the ``logdensity_fn`` passed is not used.
    init : position ``[D]`` -> ``blackjax.mcmc.hmc.HMCState`` whose ``logdensity`` is
        ``smooth + jump`` and whose ``logdensity_grad`` is a :class:`JumpCarry`, the only
        states ``one_step`` takes. (The kernel rebuilds the state from its position at every
        draw, so rounding in the carried cache never accumulates beyond one trajectory.)
    """

    integrator: Callable
    init: Callable[[jax.Array], Any]


def refractive_leapfrog(smooth_logdensity_fn: Callable[[jax.Array], jax.Array],
                        jump: CellJump, max_crossings: int = MAX_CROSSINGS
                        ) -> RefractiveLeapfrog:
    """Leapfrog on ``smooth`` with every jump of ``jump`` crossed exactly (module docstring),
    for the density ``smooth + jump``.

    ``max_crossings`` bounds the boundaries met in one drift. A drift that meets more would
    break reversibility if it stopped where it is, so its end state gets log density ``-inf``:
    NUTS ends the trajectory there as a divergence and never draws that state, and the state's
    carry says ``truncated`` (the kernel records it per draw as ``truncated_drift``, and the
    run warns).
    """
    smooth_value_and_grad = jax.value_and_grad(smooth_logdensity_fn)

    def init(position):
        smooth, gradient = smooth_value_and_grad(position)
        policy = jnp.argmax(jump.logits_fn(position), axis=-1)
        value, cache = jump.init_fn(policy)
        return HMCState(position, smooth + value,
                        JumpCarry(gradient, policy, value, cache, jnp.zeros((), bool),
                                  jnp.zeros((), jnp.int32)))

    def integrator(logdensity_fn, kinetic_energy_fn):
        del logdensity_fn
        drift = _drift_fn(jump, kinetic_energy_fn, max_crossings)

        def one_step(state: IntegratorState, step_size) -> IntegratorState:
            carry = state.logdensity_grad
            momentum = state.momentum + 0.5 * step_size * carry.gradient
            end = drift(state.position, momentum, step_size, carry.policy, carry.value,
                        carry.cache)
            smooth, gradient = smooth_value_and_grad(end.position)
            momentum = end.momentum + 0.5 * step_size * gradient
            truncated = end.remaining > 0  # stopped by max_crossings, not by the duration
            logdensity = jnp.where(truncated, -jnp.inf, smooth + end.value)
            return IntegratorState(end.position, momentum, logdensity,
                                   JumpCarry(gradient, end.policy, end.value, end.cache,
                                             truncated,
                                             carry.crossings + end.crossings.astype(jnp.int32)))

        return one_step

    return RefractiveLeapfrog(integrator, init)


def crossings_fn(jump: CellJump, kinetic_energy_fn, max_crossings: int = MAX_CROSSINGS):
    """``(position, momentum, duration)`` -> the final :class:`DriftState` of one drift from
    ``position``'s cell (for tests and benchmarks: its ``crossings`` counts the boundaries
    met)."""
    drift = _drift_fn(jump, kinetic_energy_fn, max_crossings)

    def crossings(position, momentum, duration):
        policy = jnp.argmax(jump.logits_fn(position), axis=-1)
        return drift(position, momentum, duration, policy, *jump.init_fn(policy))

    return crossings


def _logit_rates(jump: CellJump, position: jax.Array, velocity: jax.Array) -> jax.Array:
    """``[S, A]``: d logits / dt along ``velocity`` (the logits are affine in the position)."""
    if jump.logit_rates_fn is not None:
        return jump.logit_rates_fn(velocity)
    if jump.logit_gradients is not None:
        return jnp.einsum("sad,d->sa", jump.logit_gradients, velocity)
    return jax.jvp(jump.logits_fn, (position,), (velocity,))[1]


def _next_boundaries(state: DriftState) -> tuple[jax.Array, jax.Array]:
    """``(row_times [S], row_actions [S])``: for each row, the time along the drift at which
    its first other action's logit reaches the chosen one's, and that action (``inf`` where
    none closes in)."""
    num_actions = state.logits.shape[-1]
    rows = jnp.arange(state.logits.shape[0])
    chosen = state.logits[rows, state.policy]
    chosen_rate = state.logit_rates[rows, state.policy]
    gap = chosen[:, None] - state.logits  # >= 0 inside the cell
    closing = state.logit_rates - chosen_rate[:, None]  # > 0: the gap shrinks
    other = jnp.arange(num_actions)[None, :] != state.policy[:, None]
    times = jnp.where(other & (closing > 0),
                      jnp.maximum(gap, 0.0) / jnp.where(closing > 0, closing, 1.0),
                      jnp.inf)
    return jnp.min(times, axis=-1), jnp.argmin(times, axis=-1)


def _change_together(jump: CellJump, state: DriftState, row, action, together, row_actions):
    """``(policy, delta, cache)`` of the cell across the boundary: ``row`` takes ``action`` and
    every other row in ``together`` its ``row_actions`` entry, one rank-one change after
    another (the first outside the loop, so that the loop, when it runs at all, carries a
    fresh cache rather than a copy of the state's)."""
    delta, cache = jump.change_fn(state.cache, state.policy, row, action)
    policy = state.policy.at[row].set(action)

    def change_one(carry):
        rows_left, policy, delta, cache = carry
        row = jnp.argmax(rows_left)
        action = row_actions[row]
        change, cache = jump.change_fn(cache, policy, row, action)
        delta = delta + change
        return rows_left.at[row].set(False), policy.at[row].set(action), delta, cache

    _, policy, delta, cache = jax.lax.while_loop(
        lambda carry: jnp.any(carry[0]), change_one,
        (together.at[row].set(False), policy, delta, cache))
    return policy, delta, cache


def _boundary_normal(jump: CellJump, state: DriftState, row, action) -> jax.Array:
    """``[D]``: the gradient of ``logits[row, action] - logits[row, policy[row]]``."""
    if jump.logit_gradients is None:
        cotangent = jnp.zeros_like(state.logits).at[row, action].add(1.0).at[
            row, state.policy[row]].add(-1.0)
        return jax.vjp(jump.logits_fn, state.position)[1](cotangent)[0]
    return jump.logit_gradients[row, action] - jump.logit_gradients[row, state.policy[row]]


def _at_boundary(jump: CellJump, velocity_of, state: DriftState, row, action, together,
                 row_actions) -> DriftState:
    """The drift at a boundary: refracted into the cell across it when the momentum along the
    normal pays for the jump ``delta``, reflected otherwise."""
    normal = _boundary_normal(jump, state, row, action)
    normal_norm = jnp.sqrt(jnp.vdot(normal, velocity_of(normal)))  # in M^-1
    kappa = jnp.vdot(state.velocity, normal) / normal_norm  # > 0: towards it
    policy, delta, cache = _change_together(jump, state, row, action, together, row_actions)
    squared = kappa**2 + 2.0 * delta
    enters = squared > 0
    new_kappa = jnp.where(enters, jnp.sqrt(jnp.where(enters, squared, 1.0)), -kappa)
    momentum = state.momentum + (new_kappa - kappa) * normal / normal_norm
    velocity = velocity_of(momentum)
    # a select rather than a branch: it fuses with the update instead of copying
    state = state._replace(
        policy=jnp.where(enters, policy, state.policy),
        value=jnp.where(enters, state.value + delta, state.value),
        cache=jax.tree.map(lambda new, old: jnp.where(enters, new, old), cache, state.cache),
        fresh=state.fresh & ~enters)
    return state._replace(momentum=momentum, velocity=velocity,
                          logit_rates=_logit_rates(jump, state.position, velocity),
                          crossings=state.crossings + 1)


def _drift_fn(jump: CellJump, kinetic_energy_fn, max_crossings: int):
    velocity_of = jax.grad(kinetic_energy_fn)

    def at_boundary(state: DriftState, *args) -> DriftState:
        return _at_boundary(jump, velocity_of, state, *args)

    def drift(position, momentum, duration, policy, value, cache) -> DriftState:
        # NUTS integrates backwards with a negative step size: drift forwards for |duration|
        # with the momentum reversed, and reverse it again at the end.
        sign = jnp.where(duration < 0, -1.0, 1.0)
        end = forward(position, sign * momentum, jnp.abs(duration), policy, value, cache)
        return end._replace(momentum=sign * end.momentum, velocity=sign * end.velocity,
                            logit_rates=sign * end.logit_rates)

    def forward(position, momentum, duration, policy, value, cache) -> DriftState:
        logits = jump.logits_fn(position)
        velocity = velocity_of(momentum)
        start = DriftState(position, momentum, velocity, logits,
                           _logit_rates(jump, position, velocity),
                           jnp.asarray(duration, position.dtype), policy, value, cache,
                           jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.zeros((), bool))

        def not_done(state: DriftState):
            return (state.remaining > 0) & (state.crossings < max_crossings)

        def crossing_loop(state: DriftState) -> DriftState:
            return jax.lax.while_loop(lambda state: not_done(state) & ~state.rebuild, advance,
                                      state)

        def rebuilt(state: DriftState) -> DriftState:
            return state._replace(cache=jump.init_fn(state.policy)[1],
                                  rebuild=jnp.zeros((), bool), fresh=jnp.ones((), bool))

        def advance(state: DriftState) -> DriftState:
            row_times, row_actions = _next_boundaries(state)
            row = jnp.argmin(row_times)
            time = row_times[row]
            hit = time < state.remaining
            step = jnp.where(hit, time, state.remaining)
            moved = state._replace(position=state.position + step * state.velocity,
                                   logits=state.logits + step * state.logit_rates,
                                   remaining=state.remaining - step)
            # Rows whose boundaries coincide with this one change together: one hyperplane,
            # one jump (common on gridworlds, where a state and its diagonal neighbour choose
            # between the same two successors; RESULTS.md, section "convergence").
            together = row_times <= time + COINCIDENT * (1.0 + time)
            if jump.room_fn is None:
                return jax.lax.cond(hit, at_boundary, lambda state, *_: state, moved, row,
                                    row_actions[row], together, row_actions)
            # Too little room in the cache: stay where the drift is and let the outer loop
            # rebuild the cache (a fresh cache too small for the boundary: give up, as at
            # max_crossings).
            full = hit & (jump.room_fn(state.cache) < jnp.sum(together))
            stopped = state._replace(rebuild=~state.fresh, crossings=jnp.where(
                state.fresh, max_crossings, state.crossings))
            branch = jnp.where(full, 2, jnp.where(hit, 1, 0))
            return jax.lax.switch(branch, [
                lambda *_: moved, lambda *args: at_boundary(moved, *args),
                lambda *_: stopped], row, row_actions[row], together, row_actions)

        end = crossing_loop(start)
        if jump.room_fn is not None:  # runs only where some drift ran out of room
            end = jax.lax.while_loop(lambda state: not_done(state) & state.rebuild,
                                     lambda state: crossing_loop(rebuilt(state)), end)
        return end

    return drift
