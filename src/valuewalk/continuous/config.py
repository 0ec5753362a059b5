"""The continuous ValueWalk model's settings, :class:`ContinuousConfig`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from valuewalk.continuous.q_models import Q_MODELS
from valuewalk.core.errors import InputError

__all__ = ["ContinuousConfig"]


@dataclass(frozen=True)
class ContinuousConfig:
    """The continuous ValueWalk model.

    Attributes
    ----------
    q_model : ``mlp`` (the paper's network, every weight sampled), ``features`` (linear in
        random Fourier features of the state) or ``last-layer`` (the output layer of a frozen
        MAP network); see :mod:`valuewalk.continuous.q_models`. This dataclass defaults to
        ``mlp``; ``control run`` and ``sweep`` take the environment's preset
        (:mod:`valuewalk.continuous.presets`: ``last-layer`` or ``features``).
    hidden_sizes : hidden layers of the Q-network (``mlp``, ``last-layer``).
    activation : ``tanh`` (default, smooth for HMC), ``elu`` or ``relu``.
    rationality : alpha of the Boltzmann expert (paper: 3).
    discount : gamma (paper: 0.95).
    lengthscale, gp_variance, gp_jitter : the RBF GP prior on rewards (jitter on the diagonal).
    weight_prior_std : sd of the weak Gaussian prior on every sampled parameter (see
        :mod:`valuewalk.continuous.target`).
    standardize_inputs : feed the Q-model the state standardised by the demonstrations'
        mean and sd (see :mod:`valuewalk.continuous.target`).
    num_features : random Fourier features of ``features``.
    feature_lengthscale : their length-scale, in standardised state units; None (default)
        chooses it by held-out likelihood among 0.5, 1, 2 and 4
        (:func:`valuewalk.continuous.target.choose_feature_lengthscale`).
    feature_seed : seed of the Fourier basis (``features``) and of the frozen MAP network
        (``last-layer``).
    num_inducing : inducing points of the low-rank GP above 4,000 evaluation points.
    map_steps : Adam steps of each MAP fit.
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
    q_model: str = "mlp"
    num_features: int = 256
    feature_lengthscale: float | None = None
    feature_seed: int = 0

    def __post_init__(self) -> None:
        if self.q_model not in Q_MODELS:
            raise InputError(f"unknown Q-model {self.q_model!r}; choose one of "
                             f"{', '.join(Q_MODELS)}")
        if self.q_model == "last-layer" and not self.hidden_sizes:
            raise InputError("the last-layer Q-model needs a network with a hidden layer, got "
                             "hidden sizes ()")
        if self.q_model != "features" and (not self.hidden_sizes or min(self.hidden_sizes) < 1):
            raise InputError(f"hidden sizes must be positive, got {self.hidden_sizes}")
        if (isinstance(self.num_features, bool) or not isinstance(self.num_features, int)
                or self.num_features < 1):
            raise InputError(f"the number of features must be a positive integer, got "
                             f"{self.num_features!r}")
        if self.activation not in ("tanh", "elu", "relu"):
            raise InputError(f"activation must be tanh, elu or relu, got {self.activation!r}")
        if not 0 < self.discount < 1:
            raise InputError(f"gamma must lie strictly between 0 and 1, got {self.discount}")
        for name in ("rationality", "lengthscale", "gp_variance", "gp_jitter",
                     "weight_prior_std", "feature_lengthscale"):
            value = getattr(self, name)
            if value is None and name == "feature_lengthscale":
                continue
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name.replace('_', ' ')} must be positive, got {value}")
