"""Per-environment settings of continuous ValueWalk: the model and the chain budget.

Q-model: each preset's ``q_model`` is the default of ``control run`` / ``sweep`` on that
environment, chosen by issue 40's model table (``benchmarks/RESULTS.md``, "continuous models"):
``last-layer`` on CartPole and Acrobot (held-out log-likelihood and return level with the paper's
network, converged at R-hat <= 1.01 / ESS >= 400 in under 3 minutes), ``features`` on
LunarLander and on environments without a preset (``last-layer``'s frozen features are
overconfident off the data there). The paper's model is ``mlp``, one flag away
(``--q-model mlp``). On LunarLander the features' weight prior has sd 3, not 1: issue 54's
diagnosis (``benchmarks/RESULTS.md``, "lunarlander diagnosis") measured sd 3 better in
return and held-out log-likelihood than sd 1. The grid rerun at sd 3
(``experiments/grid/README.md``) still has it trailing BC in return at small trajectory counts
and the paper's network in held-out log-likelihood (its ``shortfall``, printed by
``control run``, states where).

Sources of the rest: the paper's appendix gives GP length-scales 0.2 for CartPole and Acrobot
and 0.03 for LunarLander, and the chain budgets 2,000 + 5,000 draws (LunarLander 4,000 +
10,000); the authors' code (``experiments/birl/06b3_vw_acrobot.py``) uses 0.5 for Acrobot,
and so does the Acrobot preset here. The network sizes are the authors' code's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from valuewalk.continuous.config import ContinuousConfig
from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions

__all__ = [
    "EnvironmentPreset", "PRESETS", "default_lengthscale", "preset_for", "BUDGETS",
    "CONVERGE_RULE", "preset_chains",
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


def preset_for(env_id: str, data: Transitions | None = None) -> EnvironmentPreset:
    """The preset of ``env_id``; for another environment the ``features`` Q-model (its ``mlp``
    a 16-unit network) and the length-scale of :func:`default_lengthscale` on ``data``."""
    if env_id in PRESETS:
        return PRESETS[env_id]
    lengthscale = default_lengthscale(data) if data is not None else 1.0
    return EnvironmentPreset(ContinuousConfig(hidden_sizes=(16,), lengthscale=lengthscale,
                                              q_model="features"),
                             2000, 5000, "no preset: median one-step change of the state")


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
