"""Every tabular method behind one call, each writing the same posterior layout.

``valuewalk`` (this package's sampler), ``policywalk``, ``policywalk-hmc`` (reward-space
baselines of the exact posterior), ``avril`` and ``mb-avril`` (variational baselines; their
files hold draws from the Gaussian variational posterior, so every downstream tool reads them
alike).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import arviz as az

from valuewalk.baselines.tabular_avril import AvrilConfig, sample_avril
from valuewalk.demos import Demonstrations
from valuewalk.errors import InputError
from valuewalk.inference import SamplerConfig
from valuewalk.mdp import TabularMDP
from valuewalk.tabular.policywalk import PolicyWalkConfig, sample_policywalk
from valuewalk.tabular.policywalk_hmc import sample_policywalk_hmc
from valuewalk.tabular.sampling import sample_posterior
from valuewalk.tabular.valuewalk import TargetConfig

METHODS = ("valuewalk", "policywalk", "policywalk-hmc", "avril", "mb-avril")


@dataclass(frozen=True)
class MethodConfigs:
    """Settings of every method; each method reads its own."""

    target: TargetConfig = field(default_factory=TargetConfig)
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    policywalk: PolicyWalkConfig = field(default_factory=PolicyWalkConfig)
    avril: AvrilConfig = field(default_factory=AvrilConfig)


def run_method(
    method: str,
    mdp: TabularMDP,
    demos: Demonstrations,
    configs: MethodConfigs = MethodConfigs(),
    checkpoint_path: str | os.PathLike | None = None,
) -> az.InferenceData:
    """Posterior draws of ``method`` as an InferenceData (see :mod:`valuewalk.results`)."""
    if method == "valuewalk":
        return sample_posterior(mdp, demos, configs.target, configs.sampler,
                                checkpoint_path=checkpoint_path)
    if method == "policywalk":
        return sample_policywalk(mdp, demos, configs.target, configs.policywalk,
                                 checkpoint_path=checkpoint_path)
    if method == "policywalk-hmc":
        return sample_policywalk_hmc(mdp, demos, configs.target, configs.sampler,
                                     checkpoint_path=checkpoint_path)
    if method in ("avril", "mb-avril"):
        avril = dataclasses.replace(configs.avril, model_based=method == "mb-avril")
        return sample_avril(mdp, demos, configs.target, avril)
    raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
