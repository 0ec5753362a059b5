"""Per-environment settings of continuous ValueWalk: the model and the chain budget.

Q-model: each preset's ``q_model`` is the default of ``control run`` / ``sweep`` on that
environment, chosen by issue 40's model table (``benchmarks/RESULTS.md``, "continuous models"):
``last-layer`` on CartPole and Acrobot (held-out log-likelihood and return level with the paper's
network, converged at R-hat <= 1.01 / ESS >= 400 in under 3 minutes), ``features`` on
LunarLander and on environments without a preset that have Discrete actions (``last-layer``'s
frozen features are overconfident off the data on LunarLander), ``last-layer`` on environments
without a preset that have Box actions (:func:`preset_for` says why). The paper's model is
``mlp``, one flag away (``--q-model mlp``). On LunarLander the features' weight prior has
sd 3, not 1: issue 54's diagnosis (``benchmarks/RESULTS.md``, "lunarlander diagnosis")
measured sd 3 better in return and held-out log-likelihood than sd 1. The grid rerun at sd 3
(``experiments/grid/README.md``) still has it trailing BC in return at small trajectory counts
and the paper's network in held-out log-likelihood (its ``shortfall``, printed by
``control run``, states where).

Sources of the rest: the paper's appendix gives GP length-scales 0.2 for CartPole and Acrobot
and 0.03 for LunarLander, and the chain budgets 2,000 + 5,000 draws (LunarLander 4,000 +
10,000); the authors' code (``experiments/birl/06b3_vw_acrobot.py``) uses 0.5 for Acrobot,
and so does the Acrobot preset here. The network sizes are the authors' code's.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from valuewalk.continuous.config import ContinuousConfig, require_q_model
from valuewalk.continuous.q_models import Q_MODELS
from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.data.transitions import Transitions

__all__ = [
    "EnvironmentPreset", "PRESETS", "BOX_SHORTFALL", "default_lengthscale", "preset_for",
    "ModelChoice",
    "BUDGETS", "CONVERGE_RULE", "preset_chains",
]


@dataclass(frozen=True)
class EnvironmentPreset:
    """The model and the paper's chain budget for one environment."""

    model: ContinuousConfig
    num_warmup: int
    num_samples: int
    source: str = ""
    shortfall: str = ""  # where the default model is known to fit worse than the paper's


PRESETS = {
    "CartPole-v1": EnvironmentPreset(
        ContinuousConfig(hidden_sizes=(8,), lengthscale=0.2, q_model="last-layer"), 2000, 5000,
        "length-scale 0.2: the paper's appendix and the authors' code"),
    "Acrobot-v1": EnvironmentPreset(
        ContinuousConfig(hidden_sizes=(16,), lengthscale=0.5, q_model="last-layer"), 2000, 5000,
        "length-scale 0.5: the authors' code (the paper's appendix says 0.2)"),
    "LunarLander-v3": EnvironmentPreset(
        ContinuousConfig(hidden_sizes=(24, 24), lengthscale=0.03, q_model="features",
                         weight_prior_std=3.0), 4000, 10000,
        "length-scale 0.03: the paper's appendix and the authors' code; weight prior sd 3: "
        "issue 54's diagnosis",
        "it trails BC in return up to 7 trajectories and the paper's network in held-out "
        "log-likelihood at every count (experiments/grid/README.md)"),
}


def default_lengthscale(data: Transitions) -> float:
    """For environments without a preset: the median norm of one-step state changes.

    The paper set its length-scales from the spread of one-step feature changes; on our CartPole
    demonstrations this rule gives the same order as the paper's 0.2 (a test checks it).
    """
    steps = np.linalg.norm(data.next_observations - data.observations, axis=1)
    return float(np.median(steps[steps > 0])) if np.any(steps > 0) else 1.0


# what control run says of the default for Box actions without a preset (preset_for)
BOX_SHORTFALL = ("on Pendulum it trails the paper's network in held-out log-likelihood and "
                 "return, though the network did not converge there in 20 minutes "
                 "(benchmarks/RESULTS.md, \"pendulum diagnosis\")")


def preset_for(env_id: str, data: Transitions | None = None) -> EnvironmentPreset:
    """The preset of ``env_id``. For another environment: the length-scale of
    :func:`default_lengthscale` on ``data``, a 16-unit network where the Q-model has one, and
    the Q-model by the action space of ``data`` (``data.action_dim``): ``last-layer`` for Box
    actions, ``features`` for Discrete ones (and where ``data`` is None).

    The rule is the measurements': for Box actions ``last-layer`` fitted Pendulum-v1 (the
    Box environment without a preset; ``benchmarks/RESULTS.md``, "pendulum diagnosis") and
    the navigation task (``experiments/navigation/README.md``) better than ``features``; for
    Discrete actions LunarLander's frozen MAP features were overconfident off the data
    (issue 40's model table), so ``features`` stays. On Pendulum the paper's network, not
    converged within 20 minutes, fitted better still: :data:`BOX_SHORTFALL`, which
    ``control run`` prints."""
    if env_id in PRESETS:
        return PRESETS[env_id]
    lengthscale = default_lengthscale(data) if data is not None else 1.0
    box = data is not None and data.action_dim is not None
    return EnvironmentPreset(ContinuousConfig(hidden_sizes=(16,), lengthscale=lengthscale,
                                              q_model="last-layer" if box else "features"),
                             2000, 5000,
                             "no preset: median one-step change of the state; "
                             + ("last-layer for Box actions" if box else
                                "features for Discrete actions"),
                             BOX_SHORTFALL if box else "")



@dataclass(frozen=True)
class ModelChoice:
    """What an experiment sets of the continuous model (:class:`ContinuousConfig`) on top of a
    base, the environment's preset: the experiment configs (control jobs, navigation) nest it
    rather than copy its fields. :meth:`resolve` gives the model.

    Attributes
    ----------
    q_model : the Q-model (:data:`~valuewalk.continuous.q_models.Q_MODELS`; None: the base's).
    num_features : random Fourier features of ``features``.
    feature_lengthscale, feature_scale : the features' length-scale and output scale (None:
        chosen by ``feature_rule``, :func:`valuewalk.continuous.target.choose_feature_lengthscale`
        and :func:`~valuewalk.continuous.target.choose_feature_scale`).
    feature_rule : how those are chosen, ``held-out`` or ``evidence``.
    gp_lengthscale, weight_prior_std, rationality, hidden_sizes : the GP prior's length-scale,
        the sd of the prior on the Q-model's parameters, the rationality the model assumes and
        the Q-network's hidden layers (None: the base's).
    """

    q_model: str | None = option(
        None, "ValueWalk's Q-model: " + "; ".join(
            f"{name}: {model.summary}" for name, model in Q_MODELS.items())
        + " (default: the environment's preset, see valuewalk.continuous.presets)",
        choices=tuple(Q_MODELS))
    num_features: int = option(256, "random Fourier features of --q-model features")
    feature_lengthscale: float | None = option(
        None, "length-scale of the random Fourier features, in standardised state units "
        "(default: the best held-out likelihood of a few candidates)")
    feature_scale: float | None = option(
        1.0, "output scale of --q-model features (None: chosen by --feature-rule among 1, 3 "
        "and 10)", cli=False)
    feature_rule: str = option(
        "held-out", "how --q-model features chooses its length-scale (and scale) where not "
        "given: the held-out likelihood of a MAP on each episode's first 80%, or the Laplace "
        "evidence at the MAP on all pairs", choices=("held-out", "evidence"))
    gp_lengthscale: float | None = option(
        None, "length-scale of the GP prior on the rewards (default: the environment's preset)")
    weight_prior_std: float | None = option(
        None, "sd of the Gaussian prior on every sampled parameter of the Q-model (default: "
        "the preset's, 1); for a linear Q-model it bounds how far Q spreads across states")
    rationality: float | None = option(
        None, "the Boltzmann rationality alpha the model assumes (default: the preset's, 3, "
        "the paper's)")
    hidden_sizes: tuple[int, ...] | None = option(
        None, "hidden layers of the Q-network (default: the preset's)", cli=False)

    def __post_init__(self) -> None:
        for name in ("gp_lengthscale", "weight_prior_std", "rationality",
                     "feature_lengthscale", "feature_scale"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InputError(f"{name} must be positive, got {value}", name)
        if self.q_model is not None:
            require_q_model(self.q_model)
        if (isinstance(self.num_features, bool) or not isinstance(self.num_features, int)
                or self.num_features < 1):
            raise InputError(f"num_features must be a positive integer, got "
                             f"{self.num_features!r}", "num_features")

    def resolve(self, base: ContinuousConfig) -> ContinuousConfig:
        """``base`` with what this choice sets."""
        given = {"q_model": self.q_model, "lengthscale": self.gp_lengthscale,
                 "weight_prior_std": self.weight_prior_std, "rationality": self.rationality,
                 "hidden_sizes": self.hidden_sizes}
        return dataclasses.replace(
            base, num_features=self.num_features, feature_lengthscale=self.feature_lengthscale,
            feature_scale=self.feature_scale, feature_rule=self.feature_rule,
            **{name: value for name, value in given.items() if value is not None})


BUDGETS = ("converge", "paper")
# the converge budget: a warmup, a small minimum of draws, then on until the rule holds
CONVERGE_WARMUP, CONVERGE_MIN_SAMPLES = 300, 200
CONVERGE_RULE = {"target_ess": 400.0, "max_rhat": 1.01, "max_minutes": 120.0}


def preset_chains(env_id: str, seed: int = 0, num_chains: int = 4, progress: bool = True,
                  budget: str = "paper") -> ChainConfig:
    """The chains of a control job on ``env_id``.

    ``paper``: the paper's fixed budget (2000 + 5000 draws; LunarLander 4000 + 10000).
    ``converge``: warmup ``CONVERGE_WARMUP``, at least ``CONVERGE_MIN_SAMPLES`` draws, then on
    until max R-hat <= 1.01 and min bulk ESS >= 400 on the rewards, within 120 minutes.
    """
    if budget not in BUDGETS:
        raise InputError(f"budget must be one of {', '.join(BUDGETS)}, got {budget!r}")
    if budget == "converge":
        return ChainConfig(num_chains=num_chains, num_warmup=CONVERGE_WARMUP,
                           num_samples=CONVERGE_MIN_SAMPLES, seed=seed, progress=progress,
                           **CONVERGE_RULE)
    preset = preset_for(env_id)
    return ChainConfig(num_chains=num_chains, num_warmup=preset.num_warmup,
                       num_samples=preset.num_samples, seed=seed, progress=progress)
