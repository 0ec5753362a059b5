"""Box (continuous) actions in continuous ValueWalk: the action box, its fixed action set, and
the Boltzmann normaliser estimated on it. The target itself is
:class:`valuewalk.continuous.target.ContinuousTarget`, which takes an :class:`ActionBox` as its
action space.

* ``Q_theta(s, a)``: the Q-model on ``standardised state ⊕ action scaled to [-1, 1]^k``.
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
  on the weights as with discrete actions (:mod:`valuewalk.continuous.target`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import numpy as np

from valuewalk.core.errors import InputError

__all__ = ["NORMALISER_SETS", "ActionBox", "log_normaliser", "normaliser_error"]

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


def log_normaliser(alpha: float, q_on_set: jax.Array, log_volume: float) -> jax.Array:
    """``[...]``: ``log vol + logmeanexp_j alpha Q(s, ã_j)`` from ``q_on_set [..., J]``."""
    size = q_on_set.shape[-1]
    return log_volume + jax.scipy.special.logsumexp(alpha * q_on_set, axis=-1) - math.log(size)


def normaliser_error(target, flat_draws: np.ndarray,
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
