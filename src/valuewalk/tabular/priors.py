"""Reward priors: independent Normal or Laplace per entry, or any log density the user supplies.

A prior is a pure function ``reward -> scalar log density`` (``reward [S]`` or ``[S, A]``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp

from valuewalk.core.errors import InputError

__all__ = ["RewardLogPrior", "normal_prior", "laplace_prior", "make_prior"]

RewardLogPrior = Callable[[jax.Array], jax.Array]


def normal_prior(mean: float = 0.0, std: float = 10.0) -> RewardLogPrior:
    """Independent ``Normal(mean, std)`` on every reward entry."""
    _check_scale(std, "prior std")

    def log_prior(reward: jax.Array) -> jax.Array:
        z = (reward - mean) / std
        return jnp.sum(-0.5 * z**2 - math.log(std) - 0.5 * math.log(2 * math.pi))

    return log_prior


def laplace_prior(mean: float = 0.0, std: float = 10.0) -> RewardLogPrior:
    """Independent Laplace on every reward entry, with location ``mean`` and sd ``std``.

    The Laplace scale is ``std / sqrt(2)`` so that ``--prior-std`` means the same for both priors.
    """
    _check_scale(std, "prior std")
    scale = std / math.sqrt(2.0)

    def log_prior(reward: jax.Array) -> jax.Array:
        return jnp.sum(-jnp.abs(reward - mean) / scale - math.log(2 * scale))

    return log_prior


def make_prior(name: str, mean: float = 0.0, std: float = 10.0) -> RewardLogPrior:
    """The prior named ``normal`` or ``laplace``."""
    if not math.isfinite(mean):
        raise InputError(f"prior mean must be finite, got {mean}")
    if name == "normal":
        return normal_prior(mean, std)
    if name == "laplace":
        return laplace_prior(mean, std)
    raise InputError(f"unknown prior {name!r}; choose normal or laplace")


def _check_scale(std: float, name: str) -> None:
    if not (math.isfinite(std) and std > 0):
        raise InputError(f"{name} must be positive and finite, got {std}")
