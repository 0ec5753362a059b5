"""Continuous-state ValueWalk (paper Algorithm 2): NUTS over the weights of a small Q-network.

* ``Q_theta(s, a)``: an MLP on ``state ⊕ one_hot(action)`` with one output (the authors' layout).
* Likelihood: Boltzmann, ``sum_n log softmax(alpha Q_theta(s_n, .))[a_n]``.
* Rewards at the evaluation points (the demonstration pairs), by the Bellman equation with the
  singleton empirical successor (the strictly batch setting):
  ``R_n = Q(s_n, a_n) - gamma (1 - terminated_n) max_a' Q(s'_n, a')``; a truncated transition
  bootstraps like any other.
* Prior: a Gaussian process on those rewards (:mod:`valuewalk.continuous.gp`), plus a weak
  ``N(0, weight_prior_std^2)`` on every weight. A prior on rewards alone is improper in theta:
  permuting hidden units, flipping the signs of a tanh unit's weights, or moving weight along a
  direction that leaves every Q at the data unchanged keeps the density constant over unbounded
  sets. The Gaussian on theta makes the posterior proper. The default std is 1: fitted
  networks on standardised inputs have weights of order 1, so std 1 still leaves Q free at the
  data (the GP, not this prior, shapes the rewards), and a tighter prior shortens the NUTS
  trajectories.
* Inputs: the network sees the state standardised by the demonstrations' mean and sd (saved
  with the posterior): on raw inputs, state dimensions of very different spread need
  first-layer weights on very different scales, which NUTS's step size cannot serve at once.
  ``benchmarks/continuous_speed.py`` measures the leapfrog steps per draw with and without it
  (figures in ``benchmarks/RESULTS.md``). The GP keeps the raw state, as in the paper, so the
  length-scales mean what the paper's do.

NUTS runs through the one driver (:func:`valuewalk.core.driver.run_chains`: chains, warmup,
checkpoints, resume).
Chains start at independent MAP fits (Adam from different initialisations), so that they explore
different modes of the weight posterior rather than one.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from valuewalk.continuous.data import Transitions
from valuewalk.continuous.gp import gp_log_density, gp_prior
from valuewalk.continuous.networks import ACTIVATIONS, init_mlp, mlp
from valuewalk.core.checkpoints import digest
from valuewalk.core.driver import ChainConfig, run_chains
from valuewalk.core.errors import InputError
from valuewalk.core.kernels import build_kernel
from valuewalk.core.kernels.mams import MAMSConfig
from valuewalk.core.kernels.mclmc import MCLMCConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.core.precision import require_x64
from valuewalk.core.results import inference_data, run_attrs, sample_stats_of

MAX_STORED_REWARD_POINTS = 200


@dataclass(frozen=True)
class ContinuousConfig:
    """The continuous ValueWalk model.

    Attributes
    ----------
    hidden_sizes : hidden layers of the Q-network.
    activation : ``tanh`` (default, smooth for HMC), ``elu`` or ``relu``.
    rationality : alpha of the Boltzmann expert (paper: 3).
    discount : gamma (paper: 0.95).
    lengthscale, gp_variance, gp_jitter : the RBF GP prior on rewards (jitter on the diagonal).
    weight_prior_std : sd of the weak Gaussian prior on every weight (see module docstring).
    standardize_inputs : feed the network the state standardised by the demonstrations'
        mean and sd (see module docstring).
    num_inducing : inducing points of the low-rank GP above 4,000 evaluation points.
    map_steps : Adam steps of each chain's starting MAP fit.
    """

    hidden_sizes: tuple[int, ...] = (8,)
    activation: str = "tanh"
    rationality: float = 3.0
    discount: float = 0.95
    lengthscale: float = 0.2
    gp_variance: float = 1.0
    gp_jitter: float = 0.1
    weight_prior_std: float = 1.0
    standardize_inputs: bool = True
    num_inducing: int = 500
    map_steps: int = 2000

    def __post_init__(self) -> None:
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise InputError(f"hidden sizes must be positive, got {self.hidden_sizes}")
        if self.activation not in ("tanh", "elu", "relu"):
            raise InputError(f"activation must be tanh, elu or relu, got {self.activation!r}")
        if not 0 < self.discount < 1:
            raise InputError(f"gamma must lie strictly between 0 and 1, got {self.discount}")
        for name in ("rationality", "lengthscale", "gp_variance", "gp_jitter",
                     "weight_prior_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name.replace('_', ' ')} must be positive, got {value}")


@dataclass(frozen=True)
class EnvironmentPreset:
    """The paper's settings for one environment."""

    model: ContinuousConfig
    num_warmup: int
    num_samples: int


PRESETS = {
    "CartPole-v1": EnvironmentPreset(ContinuousConfig(hidden_sizes=(8,), lengthscale=0.2),
                                     2000, 5000),
    "Acrobot-v1": EnvironmentPreset(ContinuousConfig(hidden_sizes=(16,), lengthscale=0.5),
                                    2000, 5000),
    "LunarLander-v3": EnvironmentPreset(ContinuousConfig(hidden_sizes=(24, 24), lengthscale=0.03),
                                        4000, 10000),
}


def default_lengthscale(data: Transitions) -> float:
    """For environments without a preset: the median norm of one-step state changes.

    The paper set its length-scales from the spread of one-step feature changes; on our CartPole
    demonstrations this rule gives the same order as the paper's 0.2 (a test checks it).
    """
    steps = np.linalg.norm(data.next_observations - data.observations, axis=1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


def preset_chains(env_id: str, seed: int = 0, num_chains: int = 4,
                  progress: bool = True) -> ChainConfig:
    """The paper's chain budget for ``env_id`` (2000 + 5000 draws; LunarLander 4000 + 10000)."""
    preset = PRESETS.get(env_id) or preset_for(env_id)
    return ChainConfig(num_chains=num_chains, num_warmup=preset.num_warmup,
                       num_samples=preset.num_samples, seed=seed, progress=progress)


def preset_for(env_id: str, data: Transitions | None = None) -> EnvironmentPreset:
    if env_id in PRESETS:
        return PRESETS[env_id]
    lengthscale = default_lengthscale(data) if data is not None else 1.0
    return EnvironmentPreset(ContinuousConfig(hidden_sizes=(16,), lengthscale=lengthscale),
                             2000, 5000)


def q_network(config: ContinuousConfig, observation_dim: int, num_actions: int,
              input_shift: np.ndarray | None = None, input_scale: np.ndarray | None = None):
    """``(init(key) -> params, q_values(params, observations [..., d]) -> [..., A])``.

    The MLP's input is ``((state - input_shift) / input_scale) ⊕ one_hot(action)``. The first
    layer is applied as ``state @ W[:d] + W[d:][action]``: the same function, without building
    the ``[..., A, d + A]`` input, and the state part computed once for all actions.
    """
    sizes = (observation_dim + num_actions, *config.hidden_sizes, 1)
    shift = jnp.zeros(observation_dim) if input_shift is None else jnp.asarray(input_shift)
    scale = jnp.ones(observation_dim) if input_scale is None else jnp.asarray(input_scale)
    activation = ACTIVATIONS[config.activation]

    def init(key):
        return init_mlp(key, sizes)

    def q_values(params, observations):
        weights, bias = params[0]
        state_part = ((observations - shift) / scale) @ weights[:observation_dim] + bias
        hidden = activation(state_part[..., None, :] + weights[observation_dim:])  # [..., A, H]
        return mlp(params[1:], hidden, config.activation)[..., 0]

    return init, q_values


def rewards_from_q(q_now: jax.Array, q_next: jax.Array, actions: jax.Array,
                   continuation: jax.Array) -> jax.Array:
    """``[N]``: ``Q(s_n, a_n) - continuation_n max_a' Q(s'_n, a')`` from ``[N, A]`` Q-values."""
    taken = jnp.take_along_axis(q_now, actions[:, None], axis=1)[:, 0]
    return taken - continuation * q_next.max(axis=1)


def rewards_at_pairs(q_values_fn, params, data: Transitions, discount: float) -> jax.Array:
    """``[N]``: ``Q(s_n, a_n) - gamma (1 - terminated_n) max_a' Q(s'_n, a')``."""
    q_now = q_values_fn(params, jnp.asarray(data.observations))
    q_next = q_values_fn(params, jnp.asarray(data.next_observations))
    continuation = discount * (1.0 - jnp.asarray(data.terminated, dtype=jnp.float64))
    return rewards_from_q(q_now, q_next, jnp.asarray(data.actions), continuation)


def distinct_states(data: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """``(states [K, d], next_index [N])`` with ``states[:N]`` the observations and
    ``states[next_index[n]]`` equal to ``next_observations[n]``.

    Within an episode the next observation is the following observation, so Q is evaluated
    at about N + episodes states instead of 2N.
    """
    size = len(data)
    follows = np.zeros(size, bool)
    follows[:-1] = np.all(data.next_observations[:-1] == data.observations[1:], axis=1)
    extra = np.flatnonzero(~follows)
    next_index = np.arange(1, size + 1)
    next_index[extra] = size + np.arange(extra.size)
    return np.concatenate([data.observations, data.next_observations[extra]]), next_index


def gp_inputs(data: Transitions, num_actions: int) -> np.ndarray:
    """``[N, d + A]``: state ⊕ one-hot action of every pair (the GP's input space)."""
    return np.concatenate([data.observations, np.eye(num_actions)[data.actions]], axis=1)


def standardisation(data: Transitions, config: ContinuousConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(shift [d], scale [d])`` of the network's input: the demonstrations' mean and sd
    (a constant dimension keeps scale 1), or 0 and 1 without ``standardize_inputs``."""
    if not config.standardize_inputs:
        return np.zeros(data.observation_dim), np.ones(data.observation_dim)
    scale = data.observations.std(axis=0)
    return data.observations.mean(axis=0), np.where(scale > 1e-8, scale, 1.0)


def fit_map(logdensity_fn, init_params, num_chains: int, seed: int, steps: int) -> np.ndarray:
    """``[C, P]`` independent MAP fits by Adam (1e-2, ``steps`` steps) from ``init_params`` of
    different keys."""
    optimizer = optax.adam(1e-2)
    loss = lambda flat: -logdensity_fn(flat)  # noqa: E731

    def fit(key):
        flat, _ = ravel_pytree(init_params(key))

        def step(carry, _):
            flat, state = carry
            grad = jax.grad(loss)(flat)
            updates, state = optimizer.update(grad, state, flat)
            return (optax.apply_updates(flat, updates), state), None

        (flat, _), _ = jax.lax.scan(step, (flat, optimizer.init(flat)), None, length=steps)
        return flat

    keys = jax.random.split(jax.random.key(seed + 1), num_chains)
    return np.asarray(jax.jit(jax.vmap(fit))(keys))


class SuccessorSet(NamedTuple):
    """Evaluation points at demonstrated states and their successors:
    ``R_m = Q(s_m, a_m) - gamma mean_k continues_mk max_a' Q(s'_mk, a')``.

    Attributes
    ----------
    state_index : ``[M]`` each point's state, an index into the demonstrations' observations
        (so Q at the points comes from the Q-values the likelihood computes anyway).
    actions : ``[M]`` their actions (``[M, k]`` for Box actions).
    next_observations : ``[M, K, d]`` K successors of each.
    continues : ``[M, K]`` False where the successor ended the episode (terminated).
    weights : ``[M, K]`` importance weights ``p / q`` of the successors (None: all 1, the
        successors were drawn from the dynamics themselves); the expectation is
        ``mean_k weights_mk continues_mk V(s'_mk)``.
    kind : where the successors came from (``simulator`` or ``importance``).
    """

    state_index: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    continues: np.ndarray
    weights: np.ndarray | None = None
    kind: str = "simulator"


def simulator_successor_set(env_id: str, data: Transitions, num_actions: int,
                            num_successors: int = 1, seed: int = 0) -> SuccessorSet:
    """Every demonstrated state with every action, successors from the simulator (the paper's
    model-based variant, Section 3.2); see :mod:`valuewalk.continuous.simulators`."""
    from valuewalk.continuous.simulators import simulator_successors

    next_observations, terminated = simulator_successors(
        env_id, data.observations, num_actions, num_successors, seed)
    size, dimension = data.observations.shape
    return SuccessorSet(
        np.repeat(np.arange(size), num_actions),
        np.tile(np.arange(num_actions), size),
        next_observations.reshape(size * num_actions, num_successors, dimension),
        ~terminated.reshape(size * num_actions, num_successors))


class ContinuousTarget:
    """Log density over flat weights and the maps a results writer needs (pure functions).

    ``successors`` None is the strictly batch setting: the evaluation points are the
    demonstration pairs with their one empirical successor. A :class:`SuccessorSet` replaces
    both the evaluation points of the GP prior and the successors of the Bellman equation; the
    likelihood always runs over the demonstration pairs.
    """

    def __init__(self, data: Transitions, num_actions: int, config: ContinuousConfig,
                 successors: SuccessorSet | None = None):
        data.check_actions(num_actions)
        self.config, self.data, self.num_actions = config, data, num_actions
        self.successors = successors
        self.input_shift, self.input_scale = standardisation(data, config)
        init, self.q_values_fn = q_network(config, data.observation_dim, num_actions,
                                           self.input_shift, self.input_scale)
        self.init_params = init
        _, self.unravel = ravel_pytree(init(jax.random.key(0)))
        evaluation = (gp_inputs(data, num_actions) if successors is None else np.concatenate(
            [data.observations[successors.state_index], np.eye(num_actions)[successors.actions]],
            axis=1))
        self.evaluation_inputs = evaluation  # [M, d + A]: the GP's inputs at the points
        self.prior = gp_prior(evaluation, config.lengthscale, config.gp_variance,
                              config.gp_jitter, config.num_inducing)
        size = len(data)
        actions = jnp.asarray(data.actions)
        alpha, weight_std, gamma = config.rationality, config.weight_prior_std, config.discount
        q_fn = self.q_values_fn

        if successors is None:
            states, next_index = distinct_states(data)
            states, next_index = jnp.asarray(states), jnp.asarray(next_index)
            continuation = gamma * (1.0 - jnp.asarray(data.terminated, dtype=jnp.float64))

            def q_and_rewards(params):
                q_values = q_fn(params, states)
                q_now = q_values[:size]
                return q_now, rewards_from_q(q_now, q_values[next_index], actions, continuation)
        else:
            observations = jnp.asarray(data.observations)
            state_index = jnp.asarray(successors.state_index)
            point_actions = jnp.asarray(successors.actions)
            following = jnp.asarray(successors.next_observations)
            continues = gamma * jnp.asarray(successors.continues, dtype=jnp.float64)
            if successors.weights is not None:
                continues = continues * jnp.asarray(successors.weights)

            def q_and_rewards(params):
                q_now = q_fn(params, observations)
                taken = q_now[state_index, point_actions]
                next_value = q_fn(params, following).max(axis=-1)  # [M, K]
                return q_now, taken - jnp.mean(continues * next_value, 1)

        def logdensity_fn(flat):
            q_now, rewards = q_and_rewards(self.unravel(flat))
            log_likelihood = jnp.sum(jnp.take_along_axis(
                jax.nn.log_softmax(alpha * q_now), actions[:, None], axis=1))
            weight_prior = -0.5 * jnp.sum((flat / weight_std) ** 2)
            return log_likelihood + gp_log_density(self.prior, rewards) + weight_prior

        self.logdensity_fn = logdensity_fn
        # flat weights -> [M] rewards at the evaluation points
        self.reward_fn = lambda flat: q_and_rewards(self.unravel(flat))[1]

    @property
    def num_evaluation_points(self) -> int:
        return len(self.data) if self.successors is None else len(self.successors.actions)

    def map_fits(self, num_chains: int, seed: int) -> np.ndarray:
        """``[C, P]`` independent MAP fits by Adam from different initialisations."""
        return fit_map(self.logdensity_fn, self.init_params, num_chains, seed,
                       self.config.map_steps)


def build_target(data: Transitions, action_space, config: ContinuousConfig,
                 successors: SuccessorSet | None = None):
    """:class:`ContinuousTarget` for ``action_space`` an int (the number of Discrete actions),
    :class:`~valuewalk.continuous.box_actions.ContinuousActionTarget` for an
    :class:`~valuewalk.continuous.box_actions.ActionBox`."""
    from valuewalk.continuous.box_actions import ActionBox, ContinuousActionTarget

    if isinstance(action_space, ActionBox):
        return ContinuousActionTarget(data, action_space, config, successors)
    return ContinuousTarget(data, int(action_space), config, successors)


@dataclass(frozen=True)
class ContinuousRun:
    """What :func:`sample_continuous` returns besides the InferenceData."""

    theta: np.ndarray  # [C, N, P]
    target: ContinuousTarget = field(repr=False)  # or a ContinuousActionTarget


def sample_continuous(data: Transitions, action_space, config: ContinuousConfig,
                      chains: ChainConfig = ChainConfig(),
                      sampler: NUTSConfig | MAMSConfig | MCLMCConfig = NUTSConfig(),
                      checkpoint_path: str | os.PathLike | None = None,
                      extra_attrs: dict | None = None,
                      successors: SuccessorSet | None = None,
                      stored_reward_points: int = MAX_STORED_REWARD_POINTS,
                      ) -> tuple[az.InferenceData, ContinuousRun]:
    """Draws of the Q-network weights by NUTS, or MAMS when ``sampler`` is a
    :class:`~valuewalk.core.kernels.mams.MAMSConfig`, or unadjusted MCLMC (biased, see
    :mod:`valuewalk.core.kernels.mclmc`) when it is a
    :class:`~valuewalk.core.kernels.mclmc.MCLMCConfig`.

    Returns an InferenceData whose ``posterior`` holds ``theta [chain, draw, weight]`` and
    ``reward [chain, draw, point]`` at up to ``stored_reward_points`` evaluation points
    spread evenly through them (their indices in ``posterior.attrs["reward_points"]``, their
    GP inputs, state ⊕ action, in ``constant_data["reward_inputs"] [point, input]``), and the
    run itself. ``action_space``: the number of Discrete actions, or an
    :class:`~valuewalk.continuous.box_actions.ActionBox`. ``successors``: see
    :class:`ContinuousTarget` (None: the empirical successors).
    """
    require_x64()
    start = time.perf_counter()
    target = build_target(data, action_space, config, successors)
    initial = target.map_fits(chains.num_chains, chains.seed)
    setup_seconds = time.perf_counter() - start
    fingerprint = digest(data.observations, data.actions, data.next_observations,
                         data.terminated, config, action_space,
                         *(() if successors is None else tuple(successors)))
    count = target.num_evaluation_points
    points = np.unique(np.linspace(0, count - 1, min(stored_reward_points, count))
                       .astype(int))
    reward_fn = jax.jit(jax.vmap(jax.vmap(lambda flat: target.reward_fn(flat)[points])))
    kernel_name = ("mams" if isinstance(sampler, MAMSConfig) else
                   "mclmc" if isinstance(sampler, MCLMCConfig) else "nuts")
    run = run_chains(build_kernel(kernel_name, target.logdensity_fn, sampler), initial, chains,
                     checkpoint_path=checkpoint_path, fingerprint=fingerprint,
                     monitor=lambda draws: np.asarray(reward_fn(jnp.asarray(draws["position"]))),
                     split_vmapped_chains=True)  # 1.18-2.02x on 2 cores (RESULTS.md)
    theta = run.draws["position"]
    posterior = inference_data(
        {"theta": theta, "reward": run.monitored}, {"theta": ["weight"], "reward": ["point"]},
        sample_stats=sample_stats_of(run.draws), method="valuewalk",
        constant_data={"reward_inputs": target.evaluation_inputs[points]},
        constant_dims={"reward_inputs": ["point", "input"]},
        configs={"model": config, "chains": chains, kernel_name: sampler}, seed=chains.seed,
        warmup_seconds=setup_seconds + run.warmup_seconds, draw_seconds=run.sampling_seconds,
        extra_attrs={
            "reward_points": json.dumps(points.tolist()),
            "sampler": kernel_name,
            "successors": "empirical" if successors is None else
                          f"{successors.kind}, {successors.next_observations.shape[1]} per pair",
            "input_shift": json.dumps(target.input_shift.tolist()),
            "input_scale": json.dumps(target.input_scale.tolist()),
            "action_space": json.dumps(
                {"discrete": int(action_space)} if isinstance(action_space, (int, np.integer))
                else {"low": list(action_space.low), "high": list(action_space.high)}),
            **run_attrs(run),
            **(extra_attrs or {}),
        })
    return posterior, ContinuousRun(theta, target)
