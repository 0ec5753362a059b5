"""Continuous-state baselines on the same demonstrations: behavioural cloning, AVRIL and EDM.

* **BC**: an MLP policy (2 hidden layers of 64, ELU, as in AVRIL's setup) trained by
  cross-entropy on the expert's actions.
* **AVRIL** (Chan & van der Schaar 2021): an encoder ``s -> (mean, log sd)`` of a Gaussian
  reward and a Q-network ``s -> Q(s, .)``, both 2 x 64 ELU, trained by Adam (1e-4, batch 64) on
  the authors' objective, averaged over a batch of consecutive pairs ``(s, a, s', a')``:
  ``-log softmax(Q(s))[a] + KL(N(mean(s), sd(s)^2) || N(0, 1))
  - log N(Q(s, a) - gamma (1 - terminated) Q(s', a'); mean(s), sd(s)^2)``.
  The public code drops gamma in the TD term; we keep it. A terminated transition has no
  successor pair and enters the TD term with ``Q(s', a') = 0``; a transition whose episode was
  truncated after it has no next action and is left out of the TD term (not of the likelihood).

* **EDM** (energy-based distribution matching, Jarrett, Bica & van der Schaar, NeurIPS 2020): one
  network ``f: s -> logits [A]`` is both the policy ``softmax f(s)`` and, through
  ``log rho(s) = logsumexp_a f(s)[a] - log Z``, an energy-based model of the expert's state
  occupancy. The loss is BC's cross-entropy plus ``occupancy_weight`` times the occupancy
  term ``-mean logsumexp f(s_data) + mean logsumexp f(s_model)``, the contrastive
  estimate of ``-log rho`` whose gradient is exact when ``s_model ~ rho``. The model's states come
  from persistent SGLD chains as in JEM (Grathwohl et al. 2020), on which EDM builds:
  a buffer of ``buffer_size`` chains started uniform in ``[-3, 3]^d`` (standardised states),
  ``sgld_steps`` steps ``x <- x + sgld_step_size * grad logsumexp f(x) + sgld_noise * N(0, I)``
  per batch, 5% of the batch restarted each time. States are standardised by the training
  mean and sd (the SGLD scales are in those units), and the occupancy model lives on the box
  ``[-support, support]^d`` that holds every training state and ``[-3, 3]^d``: SGLD steps are
  clipped to it. Two stabilisers keep the energies finite (without them the loss ran to
  ``-5e10`` on Acrobot with one trajectory): that box, and Du & Mordatch's (2019) penalty
  ``energy_penalty * mean(logsumexp f(s)^2)`` over the data and model states.

Each ``fit_...`` returns a :class:`FittedPolicy`, whose ``probabilities``, ``observations
[B, d] -> action probabilities [B, A]``, the apprentice and the held-out metrics use exactly as
they use ValueWalk's posterior predictive; :data:`BASELINES` names them and
:func:`fit_baseline` fits one by name (the shape of ``imitation``'s ``DemonstrationAlgorithm``:
fit on demonstrations, then a policy).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.scipy.stats import norm

from valuewalk.continuous.networks import init_mlp, mlp
from valuewalk.data.transitions import Transitions

__all__ = [
    "ProbabilityFn", "FittedPolicy", "TrainingConfig", "BC_CONFIG", "AVRIL_CONFIG", "fit_bc",
    "avril_pairs", "fit_avril", "EDMConfig", "EDM_CONFIG", "fit_edm", "BASELINES", "fit_baseline",
]

ProbabilityFn = Callable[[jax.Array], jax.Array]


class FittedPolicy(NamedTuple):
    """A fitted baseline.

    Attributes
    ----------
    probabilities : ``observations [B, d] -> action probabilities [B, A]``, the policy.
    losses : ``[num_steps]`` the training loss at each step.
    learned : what else the method learns: AVRIL its reward, ``observations -> (mean, sd)``;
        EDM its log occupancy, ``observations -> [B]``; BC nothing (None).
    """

    probabilities: ProbabilityFn
    losses: np.ndarray
    learned: Any = None


@dataclass(frozen=True)
class TrainingConfig:
    """Adam on minibatches.

    Attributes
    ----------
    hidden_sizes, activation : the networks (AVRIL's setup: 64, 64, ELU).
    learning_rate, batch_size, num_steps : Adam settings.
    discount : gamma of AVRIL's TD term.
    seed : initialisation and batches.
    """

    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "elu"
    learning_rate: float = 1e-4
    batch_size: int = 64
    num_steps: int = 10_000
    discount: float = 0.95
    seed: int = 0


def _train(loss_fn, params, num_examples: int, config: TrainingConfig):
    """Adam over ``num_steps`` minibatches of example indices; returns (params, losses)."""
    optimizer = optax.adam(config.learning_rate)
    batch = min(config.batch_size, num_examples)

    @jax.jit
    def run(params, key):
        def step(carry, key):
            params, state = carry
            index = jax.random.choice(key, num_examples, (batch,), replace=False)
            loss, grads = jax.value_and_grad(loss_fn)(params, index)
            updates, state = optimizer.update(grads, state, params)
            return (optax.apply_updates(params, updates), state), loss

        keys = jax.random.split(key, config.num_steps)
        (params, _), losses = jax.lax.scan(step, (params, optimizer.init(params)), keys)
        return params, losses

    return run(params, jax.random.key(config.seed + 7))


BC_CONFIG = TrainingConfig(learning_rate=1e-3)  # cross-entropy alone tolerates a larger step
AVRIL_CONFIG = TrainingConfig()


def fit_bc(data: Transitions, num_actions: int, config: TrainingConfig = BC_CONFIG):
    """Behavioural cloning."""
    sizes = (data.observation_dim, *config.hidden_sizes, num_actions)
    params = init_mlp(jax.random.key(config.seed), sizes)
    observations, actions = jnp.asarray(data.observations), jnp.asarray(data.actions)

    def loss_fn(params, index):
        logits = mlp(params, observations[index], config.activation)
        return -jnp.mean(jnp.take_along_axis(jax.nn.log_softmax(logits), actions[index, None], 1))

    params, losses = _train(loss_fn, params, len(data), config)
    return FittedPolicy(lambda obs: jax.nn.softmax(mlp(params, obs, config.activation)),
                        np.asarray(losses))


def avril_pairs(data: Transitions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(index, next_index, has_successor)`` of the TD pairs (see the module docstring)."""
    index = np.arange(len(data))
    next_index = np.minimum(index + 1, len(data) - 1)
    same_episode = np.r_[data.episode[1:] == data.episode[:-1], False]
    keep = same_episode | data.terminated
    return index[keep], next_index[keep], same_episode[keep] & ~data.terminated[keep]


def fit_avril(data: Transitions, num_actions: int, config: TrainingConfig = AVRIL_CONFIG):
    """AVRIL; returns ``(probabilities_fn, losses [num_steps], reward_fn)`` where ``reward_fn``
    maps observations to the encoder's ``(mean, sd)`` of the reward."""
    keys = jax.random.split(jax.random.key(config.seed), 2)
    params = {
        "encoder": init_mlp(keys[0], (data.observation_dim, *config.hidden_sizes, 2)),
        "q": init_mlp(keys[1], (data.observation_dim, *config.hidden_sizes, num_actions)),
    }
    index, next_index, has_successor = (jnp.asarray(a) for a in avril_pairs(data))
    observations, actions = jnp.asarray(data.observations), jnp.asarray(data.actions)
    act = config.activation

    def loss_fn(params, batch):
        now, following = index[batch], next_index[batch]
        q_now = mlp(params["q"], observations[now], act)
        q_next = mlp(params["q"], observations[following], act)
        q_taken = jnp.take_along_axis(q_now, actions[now, None], 1)[:, 0]
        q_next_taken = jnp.take_along_axis(q_next, actions[following, None], 1)[:, 0]
        td = q_taken - config.discount * jnp.where(has_successor[batch], q_next_taken, 0.0)
        encoded = mlp(params["encoder"], observations[now], act)
        mean, sd = encoded[:, 0], jnp.exp(encoded[:, 1])
        kl = 0.5 * (-2 * jnp.log(sd) - 1.0 + sd**2 + mean**2)
        log_likelihood = jnp.take_along_axis(jax.nn.log_softmax(q_now), actions[now, None], 1)
        return jnp.mean(-log_likelihood[:, 0] + kl - norm.logpdf(td, mean, sd))

    params, losses = _train(loss_fn, params, int(index.shape[0]), config)

    def probabilities(obs):
        return jax.nn.softmax(mlp(params["q"], obs, act))

    def reward(obs):
        encoded = mlp(params["encoder"], obs, act)
        return encoded[..., 0], jnp.exp(encoded[..., 1])

    return FittedPolicy(probabilities, np.asarray(losses), reward)


@dataclass(frozen=True)
class EDMConfig:
    """EDM's training and its SGLD sampler (JEM's settings: 20 steps of size 1, noise 0.01,
    10,000 persistent chains, 5% restarts).

    Attributes
    ----------
    training : Adam settings and the network (AVRIL's setup).
    occupancy_weight : weight of the occupancy term against the cross-entropy.
    sgld_steps, sgld_step_size, sgld_noise : SGLD per batch.
    buffer_size, restart_probability : the persistent chains.
    init_range : half-width of the uniform start, in standardised units (the support box is
        at least this wide).
    energy_penalty : weight of the squared log occupancies (a stabiliser).
    """

    training: TrainingConfig = TrainingConfig(learning_rate=1e-3)
    occupancy_weight: float = 1.0
    sgld_steps: int = 20
    sgld_step_size: float = 1.0
    sgld_noise: float = 0.01
    buffer_size: int = 10_000
    restart_probability: float = 0.05
    init_range: float = 3.0
    energy_penalty: float = 0.1


EDM_CONFIG = EDMConfig()


def fit_edm(data: Transitions, num_actions: int, config: EDMConfig = EDM_CONFIG):
    """EDM; returns ``(probabilities_fn, losses [num_steps], log_occupancy_fn)`` where
    ``log_occupancy_fn`` maps observations ``[B, d]`` to the unnormalised log occupancy
    ``logsumexp_a f(s)[a]`` ``[B]``."""
    training = config.training
    mean = data.observations.mean(axis=0)
    scale = np.maximum(data.observations.std(axis=0), 1e-6)
    states = jnp.asarray((data.observations - mean) / scale)
    actions = jnp.asarray(data.actions)
    dimension, act = data.observation_dim, training.activation
    support = max(config.init_range, float(jnp.max(jnp.abs(states))))
    keys = jax.random.split(jax.random.key(training.seed), 3)
    params = init_mlp(keys[0], (dimension, *training.hidden_sizes, num_actions))
    optimizer = optax.adam(training.learning_rate)
    batch = min(training.batch_size, len(data))

    def uniform(key, shape):
        return jax.random.uniform(key, shape, minval=-config.init_range,
                                  maxval=config.init_range)

    def log_occupancy(params, x):
        return jax.nn.logsumexp(mlp(params, x, act), axis=-1)

    grad_log_occupancy = jax.grad(lambda params, x: log_occupancy(params, x).sum(), argnums=1)

    def sgld(params, x, key):
        def step(x, key):
            x = x + config.sgld_step_size * grad_log_occupancy(params, x)
            x = x + config.sgld_noise * jax.random.normal(key, x.shape)
            return jnp.clip(x, -support, support), None

        x, _ = jax.lax.scan(step, x, jax.random.split(key, config.sgld_steps))
        return x

    def loss_fn(params, index, model_states):
        logits = mlp(params, states[index], act)
        cross_entropy = -jnp.mean(jnp.take_along_axis(jax.nn.log_softmax(logits),
                                                      actions[index, None], 1))
        data_energy = jax.nn.logsumexp(logits, axis=-1)
        model_energy = log_occupancy(params, model_states)
        occupancy = -jnp.mean(data_energy) + jnp.mean(model_energy)
        penalty = jnp.mean(data_energy**2) + jnp.mean(model_energy**2)
        return cross_entropy + config.occupancy_weight * (occupancy
                                                          + config.energy_penalty * penalty)

    @jax.jit
    def run(params, buffer, key):
        def step(carry, key):
            params, state, buffer = carry
            data_key, chain_key, restart_key, fresh_key, sgld_key = jax.random.split(key, 5)
            index = jax.random.choice(data_key, len(data), (batch,), replace=False)
            chains = jax.random.choice(chain_key, config.buffer_size, (batch,), replace=False)
            restart = jax.random.uniform(restart_key, (batch, 1)) < config.restart_probability
            start = jnp.where(restart, uniform(fresh_key, (batch, dimension)), buffer[chains])
            model_states = jax.lax.stop_gradient(sgld(params, start, sgld_key))
            loss, grads = jax.value_and_grad(loss_fn)(params, index, model_states)
            updates, state = optimizer.update(grads, state, params)
            buffer = buffer.at[chains].set(model_states)
            return (optax.apply_updates(params, updates), state, buffer), loss

        carry = (params, optimizer.init(params), buffer)
        (params, _, _), losses = jax.lax.scan(step, carry,
                                              jax.random.split(key, training.num_steps))
        return params, losses

    buffer = uniform(keys[1], (config.buffer_size, dimension))
    params, losses = run(params, buffer, keys[2])

    def standardise(obs):
        return (obs - mean) / scale

    def probabilities(obs):
        return jax.nn.softmax(mlp(params, standardise(obs), act))

    def log_occupancy_fn(obs):
        return log_occupancy(params, standardise(obs))

    return FittedPolicy(probabilities, np.asarray(losses), log_occupancy_fn)


# name -> (fit function, default settings): the baselines of the control jobs
BASELINES = {"bc": (fit_bc, BC_CONFIG), "avril": (fit_avril, AVRIL_CONFIG),
             "edm": (fit_edm, EDM_CONFIG)}


def fit_baseline(name: str, data: Transitions, num_actions: int, seed: int = 0,
                 num_steps: int | None = None) -> tuple[FittedPolicy, int]:
    """``(fitted, training steps)``: baseline ``name`` of :data:`BASELINES` at its default
    settings, with ``seed`` and ``num_steps`` (None: the default's) Adam steps."""
    fit, defaults = BASELINES[name]
    training = defaults.training if isinstance(defaults, EDMConfig) else defaults
    training = dataclasses.replace(training, seed=seed,
                                   num_steps=num_steps or training.num_steps)
    settings = (dataclasses.replace(defaults, training=training)
                if isinstance(defaults, EDMConfig) else training)
    return fit(data, num_actions, settings), training.num_steps
