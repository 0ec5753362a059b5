"""Continuous ValueWalk with continuous (Box) actions.

* ``Q_theta(s, a)``: an MLP on ``standardised state ⊕ action scaled to [-1, 1]^k`` with one
  output.
* The Boltzmann normaliser ``Z(s) = ∫_box exp(alpha Q(s, a)) da`` is estimated on a fixed set of
  ``J`` actions ``ã_j`` spread over the box (a scrambled Sobol set by default, or uniform
  draws): ``log Z(s) ≈ log vol(box) + logmeanexp_j alpha Q(s, ã_j)``. The set is drawn once from
  its seed and fixed for the whole run, so the density is a deterministic function of theta
  inside every NUTS trajectory. :func:`normaliser_error` measures the estimate against a much
  larger set at posterior draws.
* Likelihood: ``sum_n alpha Q(s_n, a_n) - log Z(s_n)``, a density over the action box.
* State values ``V(s') = max_{j <= J_v} Q(s', ã_j)``, the maximum over the first ``J_v``
  actions of the same set (``value_size``, default 64: a lower bound on the maximum over the
  box, tight as ``J_v`` grows; a successor set evaluates V at ``K`` successors of every point,
  so ``J_v`` sets most of its cost); rewards at the evaluation points by the Bellman
  equation, ``R_n = Q(s_n, a_n) - gamma (1 - terminated_n) V(s'_n)``, or with a successor set
  (simulator or importance-weighted, :mod:`valuewalk.continuous.successors`)
  ``R_m = Q(s_m, a_m) - gamma mean_k w_mk continues_mk V(s'_mk)``.
* Prior: the same GP on the rewards over ``state ⊕ action`` (raw units) and the weak Gaussian
  on the weights as with discrete actions (:mod:`valuewalk.continuous.valuewalk`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from valuewalk.continuous.data import Transitions
from valuewalk.continuous.gp import gp_log_density, gp_prior
from valuewalk.continuous.networks import ACTIVATIONS, init_mlp, mlp
from valuewalk.core.errors import InputError

NORMALISER_SETS = ("sobol", "uniform")


@dataclass(frozen=True)
class ActionBox:
    """A Box action space and the fixed action set of the Boltzmann normaliser.

    Attributes
    ----------
    low, high : the box's corners, ``[k]`` each.
    normaliser_size : ``J``, actions in the normaliser's set.
    value_size : ``J_v <= J``, the first actions of the set, over which ``V = max Q`` is taken.
    normaliser_set : ``sobol`` (scrambled Sobol points) or ``uniform`` (i.i.d. uniform).
    seed : of the set.
    """

    low: tuple[float, ...]
    high: tuple[float, ...]
    normaliser_size: int = 128
    value_size: int = 64
    normaliser_set: str = "sobol"
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("normaliser_size", "value_size"):
            size = getattr(self, name)
            if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
                raise InputError(f"the {name.replace('_', ' ')} must be a positive integer, "
                                 f"got {size!r}")
        if self.value_size > self.normaliser_size:
            raise InputError(f"the value size ({self.value_size}) must be at most the "
                             f"normaliser size ({self.normaliser_size})")
        if self.normaliser_set not in NORMALISER_SETS:
            raise InputError(f"the normaliser set must be one of {', '.join(NORMALISER_SETS)}, "
                             f"got {self.normaliser_set!r}")
        low, high = np.asarray(self.low, float), np.asarray(self.high, float)
        if low.ndim != 1 or low.shape != high.shape or low.size == 0:
            raise InputError(f"the action box needs corners of one shape, got {low.shape} and "
                             f"{high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise InputError(f"the action box must be finite with low < high, got "
                             f"[{low.tolist()}, {high.tolist()}]")
        object.__setattr__(self, "low", tuple(low.tolist()))
        object.__setattr__(self, "high", tuple(high.tolist()))

    @classmethod
    def of(cls, space, **kwargs) -> ActionBox:
        """From a gymnasium ``Box``."""
        return cls(tuple(np.asarray(space.low, float)), tuple(np.asarray(space.high, float)),
                   **kwargs)

    @property
    def dimension(self) -> int:
        return len(self.low)

    @property
    def log_volume(self) -> float:
        return float(np.sum(np.log(np.subtract(self.high, self.low))))

    def action_set(self, size: int | None = None, seed: int | None = None) -> np.ndarray:
        """``[J, k]``: the normaliser's actions (or ``size`` others from ``seed``)."""
        size = self.normaliser_size if size is None else size
        seed = self.seed if seed is None else seed
        if self.normaliser_set == "sobol":
            from scipy.stats import qmc

            power = max(0, math.ceil(math.log2(size)))  # whole powers of 2 keep Sobol balanced
            unit = qmc.Sobol(self.dimension, scramble=True, seed=seed).random_base2(power)[:size]
        else:
            unit = np.random.default_rng(seed).uniform(size=(size, self.dimension))
        return np.asarray(self.low) + unit * np.subtract(self.high, self.low)

    def dense_set(self, per_axis: int = 21, max_size: int = 4096) -> np.ndarray:
        """The apprentice's candidate actions: a regular grid of ``per_axis`` points per
        dimension while that has at most ``max_size`` actions, else ``max_size`` Sobol points
        (a grid grows as ``per_axis^k``)."""
        if per_axis ** self.dimension <= max_size:
            return self.grid(per_axis)
        return self.action_set(max_size, seed=self.seed + 3)

    def grid(self, per_axis: int) -> np.ndarray:
        """``[per_axis^k, k]``: a regular grid over the box (the apprentice's dense set)."""
        axes = [np.linspace(lo, hi, per_axis) for lo, hi in zip(self.low, self.high, strict=True)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.dimension)


def box_q_network(config, observation_dim: int, box: ActionBox, input_shift: np.ndarray,
                  input_scale: np.ndarray):
    """``(init(key) -> params, q_pairs, q_on_set)``.

    ``q_pairs(params, observations [..., d], actions [..., k]) -> [...]`` and
    ``q_on_set(params, observations [..., d], action_set [J, k]) -> [..., J]``. The first layer
    is applied as ``state @ W[:d] + action @ W[d:]``, so on a set the state part is computed once
    for all J actions.
    """
    sizes = (observation_dim + box.dimension, *config.hidden_sizes, 1)
    shift, scale = jnp.asarray(input_shift), jnp.asarray(input_scale)
    centre = jnp.asarray((np.asarray(box.low) + np.asarray(box.high)) / 2)
    half_width = jnp.asarray((np.asarray(box.high) - np.asarray(box.low)) / 2)
    activation = ACTIVATIONS[config.activation]

    def init(key):
        return init_mlp(key, sizes)

    def state_part(params, observations):
        weights, bias = params[0]
        return ((observations - shift) / scale) @ weights[:observation_dim] + bias

    def action_part(params, actions):
        return ((actions - centre) / half_width) @ params[0][0][observation_dim:]

    def q_pairs(params, observations, actions):
        hidden = activation(state_part(params, observations) + action_part(params, actions))
        return mlp(params[1:], hidden, config.activation)[..., 0]

    def q_on_set(params, observations, action_set):
        hidden = activation(state_part(params, observations)[..., None, :]
                            + action_part(params, action_set))
        return mlp(params[1:], hidden, config.activation)[..., 0]

    return init, q_pairs, q_on_set


def log_normaliser(alpha: float, q_on_set: jax.Array, log_volume: float) -> jax.Array:
    """``[...]``: ``log vol + logmeanexp_j alpha Q(s, ã_j)`` from ``q_on_set [..., J]``."""
    size = q_on_set.shape[-1]
    return log_volume + jax.scipy.special.logsumexp(alpha * q_on_set, axis=-1) - math.log(size)


class ContinuousActionTarget:
    """Log density over flat weights for Box actions; the same interface as
    :class:`valuewalk.continuous.valuewalk.ContinuousTarget` (``logdensity_fn``,
    ``reward_fn``, ``map_fits``, ``unravel``, ``input_shift``, ``input_scale``), plus
    ``q_pairs``, ``q_on_set`` and the fixed ``action_set [J, k]``.

    ``successors`` None: the evaluation points are the demonstration pairs with their one
    recorded successor; a :class:`~valuewalk.continuous.valuewalk.SuccessorSet` (with Box
    ``actions [M, k]``) replaces them.
    """

    def __init__(self, data: Transitions, box: ActionBox, config, successors=None):
        from valuewalk.continuous.valuewalk import distinct_states, standardisation

        data.check_action_box(np.asarray(box.low), np.asarray(box.high))
        self.config, self.data, self.box, self.successors = config, data, box, successors
        self.input_shift, self.input_scale = standardisation(data, config)
        init, self.q_pairs, self.q_on_set = box_q_network(
            config, data.observation_dim, box, self.input_shift, self.input_scale)
        self.init_params = init
        _, self.unravel = ravel_pytree(init(jax.random.key(0)))
        self.action_set = box.action_set()
        action_set = jnp.asarray(self.action_set)
        value_set = action_set[:box.value_size]
        if successors is None:
            evaluation = np.concatenate([data.observations, data.actions], axis=1)
        else:
            evaluation = np.concatenate([data.observations[successors.state_index],
                                         successors.actions], axis=1)
        self.evaluation_inputs = evaluation  # [M, d + k]: the GP's inputs at the points
        self.prior = gp_prior(evaluation, config.lengthscale, config.gp_variance,
                              config.gp_jitter, config.num_inducing)
        size = len(data)
        alpha, weight_std, gamma = config.rationality, config.weight_prior_std, config.discount
        log_volume = box.log_volume
        observations, actions = jnp.asarray(data.observations), jnp.asarray(data.actions)
        q_pairs, q_on_set = self.q_pairs, self.q_on_set

        if successors is None:
            states, next_index = distinct_states(data)
            states, next_index = jnp.asarray(states), jnp.asarray(next_index)
            continuation = gamma * (1.0 - jnp.asarray(data.terminated, dtype=jnp.float64))

            def likelihood_and_rewards(params):
                on_set = q_on_set(params, states, action_set)  # [K, J]
                taken = q_pairs(params, observations, actions)
                log_likelihood = jnp.sum(alpha * taken - log_normaliser(
                    alpha, on_set[:size], log_volume))
                next_value = on_set[:, :box.value_size].max(axis=-1)[next_index]
                rewards = taken - continuation * next_value
                return log_likelihood, rewards
        else:
            state_index = jnp.asarray(successors.state_index)
            point_actions = jnp.asarray(successors.actions)
            following = jnp.asarray(successors.next_observations)
            weights = (jnp.ones(successors.continues.shape) if successors.weights is None
                       else jnp.asarray(successors.weights))
            discounted = gamma * weights * jnp.asarray(successors.continues, jnp.float64)

            def likelihood_and_rewards(params):
                taken = q_pairs(params, observations, actions)
                log_likelihood = jnp.sum(alpha * taken - log_normaliser(
                    alpha, q_on_set(params, observations, action_set), log_volume))
                at_points = q_pairs(params, observations[state_index], point_actions)
                next_value = q_on_set(params, following, value_set).max(axis=-1)  # [M, K]
                return log_likelihood, at_points - jnp.mean(discounted * next_value, axis=1)

        def logdensity_fn(flat):
            log_likelihood, rewards = likelihood_and_rewards(self.unravel(flat))
            weight_prior = -0.5 * jnp.sum((flat / weight_std) ** 2)
            return log_likelihood + gp_log_density(self.prior, rewards) + weight_prior

        self.logdensity_fn = logdensity_fn
        self.reward_fn = lambda flat: likelihood_and_rewards(self.unravel(flat))[1]

    @property
    def num_evaluation_points(self) -> int:
        return len(self.data) if self.successors is None else len(self.successors.state_index)

    def map_fits(self, num_chains: int, seed: int) -> np.ndarray:
        from valuewalk.continuous.valuewalk import fit_map

        return fit_map(self.logdensity_fn, self.init_params, num_chains, seed,
                       self.config.map_steps)

    def log_normaliser_at(self, flat_draws: np.ndarray, observations: np.ndarray,
                          action_set: np.ndarray) -> np.ndarray:
        """``[D, B]``: the normaliser estimate on ``action_set`` at ``observations [B, d]``."""
        alpha, log_volume = self.config.rationality, self.box.log_volume
        on = jnp.asarray(action_set)

        @jax.jit
        def one(flat):
            return log_normaliser(alpha, self.q_on_set(self.unravel(flat), jnp.asarray(
                observations), on), log_volume)

        return np.stack([np.asarray(one(jnp.asarray(flat))) for flat in flat_draws])


def normaliser_error(target: ContinuousActionTarget, flat_draws: np.ndarray,
                     reference_size: int = 16384, max_states: int = 500) -> dict:
    """The error of the fixed-set ``log Z(s)`` against a ``reference_size`` set (another seed),
    at up to ``max_states`` demonstrated states evenly spread, for each of ``flat_draws [D, P]``.

    Returns ``mean_abs``, ``max_abs`` (nats) and the sizes; the reference is itself a Monte
    Carlo estimate, so errors below its own (``reference_mean_abs``, measured between two
    reference sets of different seeds) are not resolved.
    """
    observations = target.data.observations
    observations = observations[np.unique(np.linspace(0, len(observations) - 1,
                                                      min(max_states, len(observations)))
                                          .astype(int))]
    used = target.log_normaliser_at(flat_draws, observations, target.action_set)
    reference = target.log_normaliser_at(flat_draws, observations, target.box.action_set(
        reference_size, seed=target.box.seed + 1))
    other = target.log_normaliser_at(flat_draws, observations, target.box.action_set(
        reference_size, seed=target.box.seed + 2))
    return {"normaliser_size": target.box.normaliser_size, "reference_size": reference_size,
            "mean_abs": float(np.mean(np.abs(used - reference))),
            "max_abs": float(np.max(np.abs(used - reference))),
            "reference_mean_abs": float(np.mean(np.abs(other - reference))),
            "draws": int(len(flat_draws)), "states": int(len(observations))}
