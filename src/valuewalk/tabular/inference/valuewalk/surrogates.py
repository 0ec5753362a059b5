"""Smooth surrogates of the exact target's piecewise-constant Jacobian, the guide NUTS integrates
(self-loop terms, or the soft policy's log determinant), and their temperatures.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.tabular.inference.valuewalk.config import SURROGATE_TEMPERATURES, ValueWalkConfig
from valuewalk.tabular.inference.valuewalk.whitening import WHITENING_BLOCK
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.banded import BlockLayout
from valuewalk.tabular.mdp.bellman import (
    SparseMDP,
    expected_next,
    log_abs_det_jacobian,
    reward_from_transition_values,
    support_entries,
)
from valuewalk.tabular.model import ModelConfig

__all__ = [
    "surrogate_logits_fn", "logit_spread", "logit_gap_product", "surrogate_temperatures",
    "self_loop_mass", "jacobian_surrogate",
]


def surrogate_logits_fn(sparse: SparseMDP, model: ModelConfig, entries=None):
    """Chain variable -> ``[S, A]`` logits of the surrogate's softmax policy (before its
    inverse temperature): ``c(s) EV(s, a)`` for state values, ``Q(s, a)`` otherwise (for state
    rewards both give the same policy). Linear in the chain variable. ``entries``: the
    support entries of state-action-state rewards (default: from ``sparse``, on the host)."""
    if model.reward_type == "state":
        return lambda values: sparse.continuation[:, None] * expected_next(sparse, values)
    if model.reward_type == "state-action":
        return lambda q_values: q_values
    entries = support_entries(sparse) if entries is None else entries
    return lambda transition_values: reward_from_transition_values(
        sparse, transition_values, entries)[1]


def logit_spread(logits_fn, chain_variable_fn, shape: tuple[int, ...],
                 reference_policy: np.ndarray, products=None) -> np.ndarray:
    """``[S]``: the standard deviation, under the chain's whitening (``z`` standard normal, the
    Laplace approximation for ``laplace``), of each state's logit gaps
    ``logit(s, a) - logit(s, pi0(s))`` to the reference action, root mean square over the
    other actions (0 for a state whose gaps are fixed). ``logits_fn`` must be linear, so the
    gaps' gradients in ``z`` are the same everywhere; they are taken ``WHITENING_BLOCK``
    Jacobian-vector products at a time at ``z = 0`` (``shape``: the position's), by
    ``products(directions [B, D]) -> [B, S, A]`` where given (a compiled function of the
    model's data), else compiled here."""
    zero = jnp.zeros(shape)
    dimension = zero.size
    if products is None:
        products = jax.jit(jax.vmap(lambda direction: logit_gap_product(
            logits_fn, chain_variable_fn, jnp.asarray(reference_policy), direction, shape)))
    squares = 0.0
    for begin in range(0, dimension, WHITENING_BLOCK):
        end = min(begin + WHITENING_BLOCK, dimension)
        directions = np.zeros((end - begin, dimension))
        directions[np.arange(end - begin), np.arange(begin, end)] = 1.0
        squares = squares + np.sum(np.asarray(products(jnp.asarray(directions))) ** 2, axis=0)
    num_actions = squares.shape[-1]
    return np.sqrt(np.sum(squares, axis=-1) / max(num_actions - 1, 1))


def logit_gap_product(logits_fn, chain_variable_fn, reference_policy, direction, shape):
    """``[S, A]``: the derivative of the logit gaps to ``reference_policy`` at ``z = 0`` along
    ``direction [D]`` (a Jacobian-vector product)."""

    def gaps(z):
        logits = logits_fn(chain_variable_fn(z))
        return logits - jnp.take_along_axis(logits, reference_policy[:, None], axis=-1)

    return jax.jvp(gaps, (jnp.zeros(shape),), (direction.reshape(shape),))[1]


def surrogate_temperatures(config: ValueWalkConfig, name: str, spread_fn) -> jax.Array | float:
    """The surrogate's inverse temperature: ``config.surrogate_temperature`` (one for all
    states), else ``config.surrogate_sharpness / spread(s)`` per state (``[S]``, from
    ``spread_fn()``, see :func:`logit_spread`; a state with fixed gaps gets the largest
    temperature of the others), else ``SURROGATE_TEMPERATURES[name]``."""
    if config.surrogate_temperature is not None:
        return config.surrogate_temperature
    if config.surrogate_sharpness is None:
        return SURROGATE_TEMPERATURES[name]
    spread = spread_fn()
    moving = spread > 1e-9 * max(float(np.max(spread)), 1e-300)
    floor = float(np.min(spread[moving])) if np.any(moving) else 1.0
    return jnp.asarray(config.surrogate_sharpness / np.maximum(spread, floor))[:, None]


def self_loop_mass(mdp: TabularMDP) -> jax.Array:
    """``[S, A]``: the continuation times the probability of staying (the self-loop
    surrogate's array)."""
    indices, probabilities = mdp.successors
    stays = indices == np.arange(mdp.num_states)[:, None, None]
    return jnp.asarray(np.sum(np.where(stays, probabilities, 0.0), axis=-1)
                       * mdp.continuation[:, None])


def jacobian_surrogate(sparse: SparseMDP, name: str, logits_fn, beta, self_loop=None,
                       layout: BlockLayout | None = None):
    """Smooth approximation ``name`` of the log Jacobian under a softmax policy (chain variable
    -> scalar; see ``ValueWalkConfig.surrogate``; ``name`` is the resolved one, ``self-loop``
    or ``soft-determinant``). The policy is ``softmax(beta * logits_fn(variable))``, ``beta``
    a scalar or ``[S, 1]`` (:func:`surrogate_temperatures`).

    ``self-loop``: ``sum_s log(1 - c(s) sum_a pi(a|s) P(s|s,a))``, the exact log determinant of
    the diagonal, i.e. of the self-loops ("stay"), which carry most of the variation of the
    Jacobian on gridworlds; O(S A); ``self_loop`` is :func:`self_loop_mass`. (The 2x2 blocks
    of two-cycles were tried and not kept: little gain for their cost; the figures are in
    ``benchmarks/RESULTS.md``.)
    ``soft-determinant``: ``log|det(I - diag(c) P_pi)|`` for the softmax policy, by ``layout``
    (block-tridiagonal) or a dense LU. Pure JAX: traceable with its arrays as arguments.
    """

    def log_det_approximation(weights):
        if name == "soft-determinant":
            return log_abs_det_jacobian(sparse, weights, layout)
        return jnp.sum(jnp.log1p(-jnp.sum(weights * self_loop, axis=-1)))

    return lambda variable: log_det_approximation(
        jax.nn.softmax(beta * logits_fn(variable), axis=-1))
