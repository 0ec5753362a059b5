"""Continuous-state baselines on the same demonstrations: behavioural cloning and AVRIL.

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

Both return a function ``observations [B, d] -> action probabilities [B, A]``, which the
apprentice and the held-out metrics use exactly as they use ValueWalk's posterior predictive.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.scipy.stats import norm

from valuewalk.continuous.data import Transitions
from valuewalk.continuous.networks import init_mlp, mlp

ProbabilityFn = Callable[[jax.Array], jax.Array]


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
    """Behavioural cloning; returns ``(probabilities_fn, losses [num_steps])``."""
    sizes = (data.observation_dim, *config.hidden_sizes, num_actions)
    params = init_mlp(jax.random.key(config.seed), sizes)
    observations, actions = jnp.asarray(data.observations), jnp.asarray(data.actions)

    def loss_fn(params, index):
        logits = mlp(params, observations[index], config.activation)
        return -jnp.mean(jnp.take_along_axis(jax.nn.log_softmax(logits), actions[index, None], 1))

    params, losses = _train(loss_fn, params, len(data), config)
    return (lambda obs: jax.nn.softmax(mlp(params, obs, config.activation))), np.asarray(losses)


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

    return probabilities, np.asarray(losses), reward
