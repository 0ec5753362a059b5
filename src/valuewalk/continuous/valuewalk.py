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
  sets. The Gaussian on theta makes the posterior proper; with std 3 it is broad next to the
  weights of fitted networks (|w| ~ 1) and so changes the reward posterior little.

NUTS runs through :func:`valuewalk.inference.run_nuts` (chains, adaptation, checkpoints, resume).
Chains start at independent MAP fits (Adam from different initialisations), so that they explore
different modes of the weight posterior rather than one.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from valuewalk.checkpoints import digest
from valuewalk.continuous.data import Transitions
from valuewalk.continuous.gp import gp_log_density, gp_prior
from valuewalk.errors import InputError
from valuewalk.inference import SamplerConfig, run_nuts
from valuewalk.networks import init_mlp, mlp
from valuewalk.results import package_versions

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
    num_inducing : Nystrom points when there are more than 2,000 evaluation points.
    map_steps : Adam steps of each chain's starting MAP fit.
    """

    hidden_sizes: tuple[int, ...] = (8,)
    activation: str = "tanh"
    rationality: float = 3.0
    discount: float = 0.95
    lengthscale: float = 0.2
    gp_variance: float = 1.0
    gp_jitter: float = 0.1
    weight_prior_std: float = 3.0
    num_inducing: int = 1000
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
    demonstrations this rule gives 0.35 against the paper's 0.2.
    """
    steps = np.linalg.norm(data.next_observations - data.observations, axis=1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


def preset_for(env_id: str, data: Transitions | None = None) -> EnvironmentPreset:
    if env_id in PRESETS:
        return PRESETS[env_id]
    lengthscale = default_lengthscale(data) if data is not None else 1.0
    return EnvironmentPreset(ContinuousConfig(hidden_sizes=(16,), lengthscale=lengthscale),
                             2000, 5000)


def q_network(config: ContinuousConfig, observation_dim: int, num_actions: int):
    """``(init(key) -> params, q_values(params, observations [..., d]) -> [..., A])``."""
    sizes = (observation_dim + num_actions, *config.hidden_sizes, 1)
    one_hot = jnp.eye(num_actions)

    def init(key):
        return init_mlp(key, sizes)

    def q_values(params, observations):
        batch = observations.shape[:-1]
        repeated = jnp.broadcast_to(observations[..., None, :],
                                    (*batch, num_actions, observation_dim))
        actions = jnp.broadcast_to(one_hot, (*batch, num_actions, num_actions))
        inputs = jnp.concatenate([repeated, actions], axis=-1)
        return mlp(params, inputs, config.activation)[..., 0]

    return init, q_values


def rewards_at_pairs(q_values_fn, params, data: Transitions, discount: float) -> jax.Array:
    """``[N]``: ``Q(s_n, a_n) - gamma (1 - terminated_n) max_a' Q(s'_n, a')``."""
    q_now = q_values_fn(params, jnp.asarray(data.observations))
    q_next = q_values_fn(params, jnp.asarray(data.next_observations))
    taken = jnp.take_along_axis(q_now, jnp.asarray(data.actions)[:, None], axis=1)[:, 0]
    continuation = discount * (1.0 - jnp.asarray(data.terminated, dtype=jnp.float64))
    return taken - continuation * q_next.max(axis=1)


def gp_inputs(data: Transitions, num_actions: int) -> np.ndarray:
    """``[N, d + A]``: state ⊕ one-hot action of every pair (the GP's input space)."""
    return np.concatenate([data.observations, np.eye(num_actions)[data.actions]], axis=1)


class ContinuousTarget:
    """Log density over flat weights and the maps a results writer needs (pure functions)."""

    def __init__(self, data: Transitions, num_actions: int, config: ContinuousConfig):
        data.check_actions(num_actions)
        self.config, self.data, self.num_actions = config, data, num_actions
        init, self.q_values_fn = q_network(config, data.observation_dim, num_actions)
        self.init_params = init
        _, self.unravel = ravel_pytree(init(jax.random.key(0)))
        self.prior = gp_prior(gp_inputs(data, num_actions), config.lengthscale,
                              config.gp_variance, config.gp_jitter, config.num_inducing)
        observations = jnp.asarray(data.observations)
        actions = jnp.asarray(data.actions)
        alpha, weight_std = config.rationality, config.weight_prior_std

        def logdensity_fn(flat):
            params = self.unravel(flat)
            logits = alpha * self.q_values_fn(params, observations)
            log_likelihood = jnp.sum(
                jnp.take_along_axis(jax.nn.log_softmax(logits), actions[:, None], axis=1))
            rewards = rewards_at_pairs(self.q_values_fn, params, data, config.discount)
            weight_prior = -0.5 * jnp.sum((flat / weight_std) ** 2)
            return log_likelihood + gp_log_density(self.prior, rewards) + weight_prior

        self.logdensity_fn = logdensity_fn

    def reward_fn(self, flat):
        return rewards_at_pairs(self.q_values_fn, self.unravel(flat), self.data,
                                self.config.discount)

    def map_fits(self, num_chains: int, seed: int) -> np.ndarray:
        """``[C, P]`` independent MAP fits by Adam from different initialisations."""
        optimizer = optax.adam(1e-2)
        loss = lambda flat: -self.logdensity_fn(flat)  # noqa: E731

        def fit(key):
            flat, _ = ravel_pytree(self.init_params(key))

            def step(carry, _):
                flat, state = carry
                grad = jax.grad(loss)(flat)
                updates, state = optimizer.update(grad, state, flat)
                return (optax.apply_updates(flat, updates), state), None

            (flat, _), _ = jax.lax.scan(step, (flat, optimizer.init(flat)), None,
                                        length=self.config.map_steps)
            return flat

        keys = jax.random.split(jax.random.key(seed + 1), num_chains)
        return np.asarray(jax.jit(jax.vmap(fit))(keys))


@dataclass(frozen=True)
class ContinuousRun:
    """What :func:`sample_continuous` returns besides the InferenceData."""

    theta: np.ndarray  # [C, N, P]
    target: ContinuousTarget = field(repr=False)


def sample_continuous(data: Transitions, num_actions: int, config: ContinuousConfig,
                      sampler: SamplerConfig,
                      checkpoint_path: str | os.PathLike | None = None,
                      extra_attrs: dict | None = None) -> tuple[az.InferenceData, ContinuousRun]:
    """NUTS draws of the Q-network weights.

    Returns an InferenceData whose ``posterior`` holds ``theta [chain, draw, weight]`` and
    ``reward [chain, draw, point]`` at up to 200 evaluation points spread evenly through the
    pairs (their indices in ``posterior.attrs["reward_points"]``), and the run itself.
    """
    start = time.perf_counter()
    target = ContinuousTarget(data, num_actions, config)
    initial = target.map_fits(sampler.num_chains, sampler.seed)
    setup_seconds = time.perf_counter() - start
    fingerprint = digest(data.observations, data.actions, data.next_observations,
                         data.terminated, config, num_actions)
    run = run_nuts(target.logdensity_fn, initial, sampler, checkpoint_path=checkpoint_path,
                   fingerprint=fingerprint)
    points = np.unique(np.linspace(0, len(data) - 1, min(MAX_STORED_REWARD_POINTS, len(data)))
                       .astype(int))
    reward_fn = jax.jit(jax.vmap(jax.vmap(lambda flat: target.reward_fn(flat)[points])))
    rewards = np.asarray(reward_fn(jnp.asarray(run.positions)))
    posterior = az.from_dict(posterior={"theta": run.positions, "reward": rewards},
                             sample_stats=dict(run.stats),
                             dims={"theta": ["weight"], "reward": ["point"]})
    posterior.posterior.attrs.update({
        "method": "valuewalk",
        "sampling_time": float(setup_seconds + run.warmup_seconds + run.sampling_seconds),
        "warmup_time": float(setup_seconds + run.warmup_seconds),
        "draw_time": float(run.sampling_seconds),
        "configuration": json.dumps({"model": asdict(config), "sampler": asdict(sampler)}),
        "package_versions": json.dumps(package_versions()),
        "seed": int(sampler.seed),
        "reward_points": json.dumps(points.tolist()),
        **(extra_attrs or {}),
    })
    return posterior, ContinuousRun(run.positions, target)

