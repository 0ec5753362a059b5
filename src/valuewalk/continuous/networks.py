"""Small MLPs as pure functions over a list of ``(weights [in, out], bias [out])`` layers.

Pure functions of a parameter pytree are what both users of these networks need: NUTS moves
over the flat vector of the Q-network's weights (``jax.flatten_util.ravel_pytree``), and optax
trains the BC and AVRIL networks on the same pytrees. (A module library such as equinox would
add a partition/combine step to each of those uses and nothing else here.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp

__all__ = ["Params", "ACTIVATIONS", "init_mlp", "mlp"]

Params = list[tuple[jax.Array, jax.Array]]

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": jnp.tanh,
    "elu": jax.nn.elu,
    "relu": jax.nn.relu,
}


def init_mlp(key: jax.Array, sizes: Sequence[int]) -> Params:
    """Layers ``sizes[0] -> sizes[1] -> ... -> sizes[-1]``, LeCun-normal weights, zero biases."""
    keys = jax.random.split(key, len(sizes) - 1)
    return [
        (jax.random.normal(k, (fan_in, fan_out)) / jnp.sqrt(fan_in), jnp.zeros(fan_out))
        for k, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:], strict=True)
    ]


def mlp(params: Params, inputs: jax.Array, activation: str = "tanh") -> jax.Array:
    """``inputs [..., sizes[0]] -> [..., sizes[-1]]``; the activation between layers only."""
    act = ACTIVATIONS[activation]
    hidden = inputs
    for weights, bias in params[:-1]:
        hidden = act(hidden @ weights + bias)
    weights, bias = params[-1]
    return hidden @ weights + bias
