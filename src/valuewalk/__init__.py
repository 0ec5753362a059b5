"""valuewalk: Bayesian inverse reinforcement learning by MCMC in value space.

The curated public API, ``import valuewalk as vw``::

    vw.enable_x64()                                   # valuewalk samples in float64
    mdp, reward = vw.gridworld(3)
    demos = vw.boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    posterior = vw.sample_posterior(mdp, demos, vw.ModelConfig(rationality=1.0))

Importing valuewalk has no side effects: it loads nothing heavy (the names below are imported
on first use) and changes no JAX or thread setting. :func:`enable_x64` switches JAX to 64-bit
floats for the process; the sampling functions refuse to run without it.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module that defines it
_API = {
    # core
    "enable_x64": "valuewalk.core.precision",
    "InputError": "valuewalk.core.errors",
    "ValueWalkWarning": "valuewalk.core.errors",
    "ChainConfig": "valuewalk.core.driver",
    "run_chains": "valuewalk.core.driver",
    "set_host_device_count": "valuewalk.core.devices",
    "chain_devices": "valuewalk.core.devices",
    "KERNELS": "valuewalk.core.kernels",
    "build_kernel": "valuewalk.core.kernels",
    "NUTSConfig": "valuewalk.core.kernels.nuts",
    "load_posterior": "valuewalk.core.results",
    "save_posterior": "valuewalk.core.results",
    "reward_summary": "valuewalk.core.diagnostics",
    "sampler_warnings": "valuewalk.core.diagnostics",
    "max_rhat": "valuewalk.core.diagnostics",
    "min_bulk_ess": "valuewalk.core.diagnostics",
    # tabular
    "TabularMDP": "valuewalk.tabular.mdp",
    "MDPStructure": "valuewalk.tabular.mdp",
    "DynamicsConfig": "valuewalk.tabular.dynamics",
    "load_mdp_structure": "valuewalk.tabular.io",
    "dense_transitions": "valuewalk.tabular.bayesian_dynamics",
    "Demonstrations": "valuewalk.tabular.demos",
    "load_mdp": "valuewalk.tabular.io",
    "save_mdp": "valuewalk.tabular.io",
    "load_demonstrations": "valuewalk.tabular.io",
    "save_demonstrations": "valuewalk.tabular.io",
    "gridworld": "valuewalk.tabular.gridworld",
    "random_mdp": "valuewalk.tabular.random_mdp",
    "boltzmann_demonstrations": "valuewalk.tabular.gridworld",
    "ModelConfig": "valuewalk.tabular.model",
    "ValueWalkConfig": "valuewalk.tabular.valuewalk",
    "PolicyWalkConfig": "valuewalk.tabular.policywalk",
    "AvrilConfig": "valuewalk.tabular.avril",
    "MethodConfigs": "valuewalk.tabular.methods",
    "METHODS": "valuewalk.tabular.methods",
    "run_method": "valuewalk.tabular.methods",
    "sample_to_file": "valuewalk.tabular.methods",
    "sample_posterior": "valuewalk.tabular.sampling",
    "sample_policywalk": "valuewalk.tabular.policywalk",
    "sample_policywalk_hmc": "valuewalk.tabular.policywalk_hmc",
    "sample_avril": "valuewalk.tabular.avril",
    # continuous
    "Transitions": "valuewalk.continuous.data",
    "load_transitions": "valuewalk.continuous.data",
    "save_transitions": "valuewalk.continuous.data",
    "generate_demonstrations": "valuewalk.continuous.experts",
    "ContinuousConfig": "valuewalk.continuous.config",
    "sample_continuous": "valuewalk.continuous.valuewalk",
    "JobConfig": "valuewalk.continuous.jobs",
    "run_job": "valuewalk.continuous.jobs",
    "ActionBox": "valuewalk.continuous.box_actions",
    "make_env": "valuewalk.continuous.environments",
    "successor_set": "valuewalk.continuous.successors",
    "fit_reward_gp": "valuewalk.continuous.reward_gp",
    "reward_gp_from_posterior": "valuewalk.continuous.reward_gp",
    "NavigationConfig": "valuewalk.continuous.navigation_experiment",
    "run_navigation": "valuewalk.continuous.navigation_experiment",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'valuewalk' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
