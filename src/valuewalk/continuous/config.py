"""The continuous ValueWalk model's settings, :class:`ContinuousConfig`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from valuewalk.continuous.q_models import Q_MODELS
from valuewalk.core.errors import InputError

__all__ = ["ContinuousConfig", "require_q_model"]


def require_q_model(name) -> None:
    """One line naming the choices unless ``name`` is a key of :data:`Q_MODELS`."""
    if name not in Q_MODELS:
        raise InputError(f"unknown Q-model {name!r}; choose one of {', '.join(Q_MODELS)}",
                         "q_model")


@dataclass(frozen=True)
class ContinuousConfig:
    """The continuous ValueWalk model.

    Attributes
    ----------
    q_model : a key of :data:`~valuewalk.continuous.q_models.Q_MODELS`: ``mlp`` (the paper's
        network, every weight sampled), ``features`` (linear in random Fourier features of the
        state), ``last-layer`` (the output layer of a frozen MAP network) or ``linearised``
        (the network linearised at its MAP); see :mod:`valuewalk.continuous.q_models`. This
        dataclass defaults to ``mlp``; ``control run`` and ``sweep`` take the environment's preset
        (:mod:`valuewalk.continuous.presets`: ``last-layer`` or ``features``).
    hidden_sizes : hidden layers of the Q-network (``mlp``, ``last-layer``).
    activation : ``tanh`` (default, smooth for HMC), ``elu`` or ``relu``.
    rationality : alpha of the Boltzmann expert (paper: 3).
    discount : gamma (paper: 0.95).
    lengthscale, gp_variance, gp_jitter : the RBF GP prior on rewards (jitter on the diagonal).
    weight_prior_std : sd of the Gaussian prior on every sampled parameter; what it does to
        each Q-model (for the linear ones it bounds Q's spread) is in
        :mod:`valuewalk.continuous.q_models`.
    standardize_inputs : feed the Q-model the state standardised by the demonstrations'
        mean and sd (see :mod:`valuewalk.continuous.target`).
    num_features : random Fourier features of ``features``.
    feature_lengthscale : their length-scale, in standardised state units; None (default)
        chooses it by held-out likelihood among 0.5, 1, 2 and 4
        (:func:`valuewalk.continuous.target.choose_feature_lengthscale`).
    feature_scale : the output scale ``s`` of ``features``, ``Q(s, a) = s phi(s)^T w_a + c_a``:
        under the weight prior ``Q(., a) - c_a`` is then a GP of variance about
        ``(s weight_prior_std)^2``. 1 (default) is the model before it had a scale; None
        chooses it by held-out likelihood among 1, 3 and 10 at the chosen length-scale
        (:func:`valuewalk.continuous.target.choose_feature_scale`).
    feature_rule : how the features' length-scale and scale are chosen where not given:
        ``held-out`` (the MAP on the first 80% of every episode scored on the last 20%) or
        ``evidence`` (the Laplace approximation of the marginal likelihood at the MAP on all
        the data); :data:`valuewalk.continuous.target.FEATURE_RULES`.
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
    feature_scale: float | None = 1.0
    feature_rule: str = "held-out"
    feature_seed: int = 0

    def __post_init__(self) -> None:
        require_q_model(self.q_model)
        Q_MODELS[self.q_model].check(self)
        if (isinstance(self.num_features, bool) or not isinstance(self.num_features, int)
                or self.num_features < 1):
            raise InputError(f"the number of features must be a positive integer, got "
                             f"{self.num_features!r}")
        if self.feature_rule not in ("held-out", "evidence"):
            raise InputError(f"feature rule must be held-out or evidence, got "
                             f"{self.feature_rule!r}", "feature_rule")
        if self.activation not in ("tanh", "elu", "relu"):
            raise InputError(f"activation must be tanh, elu or relu, got {self.activation!r}")
        if not 0 < self.discount < 1:
            raise InputError(f"gamma must lie strictly between 0 and 1, got {self.discount}")
        for name in ("rationality", "lengthscale", "gp_variance", "gp_jitter",
                     "weight_prior_std", "feature_lengthscale", "feature_scale"):
            value = getattr(self, name)
            if value is None and name in ("feature_lengthscale", "feature_scale"):
                continue
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name.replace('_', ' ')} must be positive, got {value}")
