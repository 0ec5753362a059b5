"""Q-models of continuous ValueWalk: ``Q_theta(s, a)`` as pure functions of a parameter pytree.

Every model sees the state standardised by the demonstrations' mean and sd, and an *action
input*: the one-hot vector of a Discrete action, or a Box action scaled to ``[-1, 1]^k``.

* ``mlp`` (the paper's model): an MLP on ``standardised state ⊕ action input`` with one
  output, every weight sampled. Its posterior's curvature changes from place to place (scale
  trade-offs between layers, tanh saturation, permutation and sign symmetries), so no fixed
  metric whitens it.
* ``features``: linear in random Fourier features (Rahimi & Recht 2007) of the standardised
  state, ``phi(s) = sqrt(2 / F) cos(s Omega / l + b)`` with ``Omega ~ N(0, I) [d, F]``,
  ``b ~ U(0, 2 pi) [F]`` drawn once from ``feature_seed``: ``Q(s, a) = phi(s)^T w_a + c_a`` for
  Discrete actions; for Box actions the features are of ``(state, action input)`` jointly and
  ``Q(s, a) = phi(s, a)^T w + c``. ``l`` is ``feature_lengthscale`` in standardised units.
  Under a ``N(0, sigma^2)`` prior on ``w``, ``phi^T w`` is a finite approximation of a GP on Q
  with an RBF kernel of length-scale ``l``.
* ``last-layer``: the hidden layers of one MAP fit of the ``mlp`` model are frozen (the same
  for every chain, so that R-hat compares like with like), the output layer ``(w, c)`` is
  sampled: a features model whose features were learnt.

The two linear models: with the greedy action at every successor fixed, the rewards at the
evaluation points are linear in the parameters, so the GP term is Gaussian in them and the
Boltzmann term concave; the posterior is log-concave inside each greedy cell and continuous
across cells, and a dense Laplace factor at the MAP whitens it
(:func:`valuewalk.continuous.whitening.laplace_whitening`).

A model is a :class:`QModel`. Its ``description`` is recorded with the posterior (with the
frozen network of ``last-layer`` in ``constant_data``), so that the same function can be
rebuilt from the file (:func:`valuewalk.continuous.valuewalk.q_model_from_posterior`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.continuous.networks import ACTIVATIONS, init_mlp, mlp

__all__ = [
    "Q_MODELS", "QModel", "standardiser", "hidden_layers_fn", "mlp_q_model", "fourier_basis",
    "features_q_model", "last_layer_q_model", "unflatten_layers",
]

Q_MODELS = ("mlp", "features", "last-layer")


class QModel(NamedTuple):
    """``Q_theta(s, a)`` as pure functions.

    Attributes
    ----------
    name : one of :data:`Q_MODELS`.
    init : ``key -> params`` (a pytree; the chain moves over its flat vector).
    on_set : ``(params, states [..., d], action_inputs [J, e]) -> [..., J]``: Q of every state
        with every action of a set (the state part computed once for all J).
    at_pairs : ``(params, states [..., d], action_inputs [..., e]) -> [...]``: Q at pairs.
    linear : Q is linear in the params (whitened by the Laplace factor at the MAP).
    description : what rebuilds the model (JSON-serialisable), recorded with the posterior.
    frozen : the frozen hidden layers of ``last-layer`` as a flat ``[F]`` array, else None.
    """

    name: str
    init: Callable[[Any], Any]
    on_set: Callable[[Any, jax.Array, jax.Array], jax.Array]
    at_pairs: Callable[[Any, jax.Array, jax.Array], jax.Array]
    linear: bool
    description: dict
    frozen: np.ndarray | None = None


def standardiser(input_shift: np.ndarray, input_scale: np.ndarray) -> Callable:
    shift, scale = jnp.asarray(input_shift), jnp.asarray(input_scale)
    return lambda states: (states - shift) / scale


def hidden_layers_fn(config, observation_dim: int, input_shift, input_scale) -> Callable:
    """``(layers, states [..., d], action_inputs [J, e] or [..., e], on_set) -> hidden
    [..., J, H] or [..., H]``: the MLP's last hidden layer. The first layer is applied as
    ``state @ W[:d] + action_input @ W[d:]``: on a set the state part is computed once."""
    activation = ACTIVATIONS[config.activation]
    standardise = standardiser(input_shift, input_scale)

    def hidden(layers, states, action_inputs, on_set: bool):
        weights, bias = layers[0]
        state_part = standardise(states) @ weights[:observation_dim] + bias
        action_part = action_inputs @ weights[observation_dim:]
        if on_set:
            state_part = state_part[..., None, :]
        out = activation(state_part + action_part)
        for weights, bias in layers[1:]:
            out = activation(out @ weights + bias)
        return out

    return hidden


def mlp_q_model(config, observation_dim: int, action_dim: int, input_shift,
                input_scale) -> QModel:
    """The paper's network over all weights (layers ``d + e -> hidden_sizes -> 1``)."""
    sizes = (observation_dim + action_dim, *config.hidden_sizes, 1)
    activation = ACTIVATIONS[config.activation]
    standardise = standardiser(input_shift, input_scale)

    def first(params, states, action_inputs, on_set):
        weights, bias = params[0]
        state_part = standardise(states) @ weights[:observation_dim] + bias
        if on_set:
            state_part = state_part[..., None, :]
        return activation(state_part + action_inputs @ weights[observation_dim:])

    return QModel(
        "mlp", lambda key: init_mlp(key, sizes),
        lambda params, states, inputs: mlp(params[1:], first(params, states, inputs, True),
                                           config.activation)[..., 0],
        lambda params, states, inputs: mlp(params[1:], first(params, states, inputs, False),
                                           config.activation)[..., 0],
        linear=False, description={"name": "mlp", "hidden_sizes": list(config.hidden_sizes),
                                   "activation": config.activation})


def fourier_basis(seed: int, input_dim: int, num_features: int) -> tuple[np.ndarray, np.ndarray]:
    """``(frequencies [input_dim, F], phases [F])`` of the random Fourier features, drawn from
    ``seed`` (NumPy's generator, so the same on every platform)."""
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(input_dim, num_features)),
            rng.uniform(0.0, 2.0 * math.pi, size=num_features))


def features_q_model(config, observation_dim: int, action_dim: int, input_shift, input_scale,
                     discrete: bool) -> QModel:
    """Random Fourier features (see the module docstring). Params ``(w, c)``: ``w [F, A]``,
    ``c [A]`` for Discrete actions (``action_dim`` = A), ``w [F]``, ``c []`` for Box ones."""
    count, lengthscale = config.num_features, config.feature_lengthscale
    input_dim = observation_dim if discrete else observation_dim + action_dim
    frequencies, phases = fourier_basis(config.feature_seed, input_dim, count)
    omega = jnp.asarray(frequencies / lengthscale)
    phase = jnp.asarray(phases)
    amplitude = math.sqrt(2.0 / count)
    standardise = standardiser(input_shift, input_scale)
    description = {"name": "features", "num_features": count,
                   "feature_lengthscale": lengthscale, "feature_seed": config.feature_seed,
                   "joint_state_action": not discrete}

    if discrete:
        def init(key):
            return (jax.random.normal(key, (count, action_dim)) / math.sqrt(count),
                    jnp.zeros(action_dim))

        def state_features(states):
            return amplitude * jnp.cos(standardise(states) @ omega + phase)

        def on_set(params, states, inputs):  # inputs: one-hot rows [J, A]
            weights, bias = params
            return (state_features(states) @ weights + bias) @ inputs.T

        def at_pairs(params, states, inputs):  # inputs [..., A]
            weights, bias = params
            return jnp.sum((state_features(states) @ weights + bias) * inputs, axis=-1)

        return QModel("features", init, on_set, at_pairs, True, description)

    state_omega, action_omega = omega[:observation_dim], omega[observation_dim:]

    def init(key):
        return jax.random.normal(key, (count,)) / math.sqrt(count), jnp.zeros(())

    def on_set(params, states, inputs):  # inputs [J, k]
        weights, bias = params
        angle = (standardise(states) @ state_omega + phase)[..., None, :] + inputs @ action_omega
        return amplitude * jnp.cos(angle) @ weights + bias

    def at_pairs(params, states, inputs):
        weights, bias = params
        angle = standardise(states) @ state_omega + inputs @ action_omega + phase
        return amplitude * jnp.cos(angle) @ weights + bias

    return QModel("features", init, on_set, at_pairs, True, description)


def last_layer_q_model(config, observation_dim: int, action_dim: int, input_shift, input_scale,
                       frozen_layers) -> QModel:
    """The output layer ``(w [H], c [])`` over the frozen hidden layers ``frozen_layers`` (a
    list of ``(weights, bias)``, the MAP network's without its output layer)."""
    hidden = hidden_layers_fn(config, observation_dim, input_shift, input_scale)
    layers = [(jnp.asarray(w), jnp.asarray(b)) for w, b in frozen_layers]
    width = int(layers[-1][1].shape[0])
    frozen = np.concatenate([np.concatenate([np.ravel(w), np.ravel(b)])
                             for w, b in frozen_layers])

    def init(key):
        return jax.random.normal(key, (width,)) / math.sqrt(width), jnp.zeros(())

    def on_set(params, states, inputs):
        weights, bias = params
        return hidden(layers, states, inputs, True) @ weights + bias

    def at_pairs(params, states, inputs):
        weights, bias = params
        return hidden(layers, states, inputs, False) @ weights + bias

    description = {"name": "last-layer", "hidden_sizes": list(config.hidden_sizes),
                   "activation": config.activation, "frozen_seed": config.feature_seed}
    return QModel("last-layer", init, on_set, at_pairs, True, description, frozen)


def unflatten_layers(flat: np.ndarray, sizes: tuple[int, ...]) -> list:
    """The inverse of the flattening in :func:`last_layer_q_model`: ``(weights [i, o], bias
    [o])`` for the consecutive sizes."""
    layers, offset = [], 0
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        weights = flat[offset:offset + fan_in * fan_out].reshape(fan_in, fan_out)
        offset += fan_in * fan_out
        layers.append((weights, flat[offset:offset + fan_out]))
        offset += fan_out
    return layers
