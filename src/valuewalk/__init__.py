"""valuewalk: Bayesian inverse reinforcement learning by MCMC in value space.

The curated public API, ``import valuewalk as vw``::

    vw.enable_x64()                                   # valuewalk samples in float64
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    configs = vw.tabular.MethodConfigs(model=vw.tabular.ModelConfig(rationality=1.0))
    posterior = vw.tabular.sample(mdp, demos, configs)
    print(vw.diagnose(posterior).summary)

``vw.tabular`` and ``vw.continuous`` hold each kind of problem's names, with matching
``sample`` functions; the earlier flat names (``vw.sample_posterior``, ...) still resolve,
with a DeprecationWarning, for one release.

Importing valuewalk has no side effects: it loads nothing heavy (the names below are imported
on first use) and changes no JAX or thread setting. :func:`enable_x64` switches JAX to 64-bit
floats for the process; the sampling functions refuse to run without it.
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

__version__ = "0.1.0"

# public name -> module that defines it: the few names a newcomer needs
_API = {
    "enable_x64": "valuewalk.core.precision",
    "InputError": "valuewalk.core.errors",
    "ValueWalkWarning": "valuewalk.core.errors",
    "ChainConfig": "valuewalk.core.driver",
    "NUTSConfig": "valuewalk.core.kernels.nuts",
    "load_posterior": "valuewalk.core.results",
    "save_posterior": "valuewalk.core.results",
    "diagnose": "valuewalk.core.diagnostics",
}
_SUBPACKAGES = ("tabular", "continuous", "data")

# the earlier flat names, deprecated for one release: old name -> (module, where it lives now)
_DEPRECATED = {
    **{name: ("valuewalk.tabular", f"vw.tabular.{name}") for name in (
        "TabularMDP", "MDPStructure", "DynamicsConfig", "load_mdp_structure",
        "dense_transitions", "Demonstrations", "load_mdp", "save_mdp", "load_demonstrations",
        "save_demonstrations", "gridworld", "random_mdp", "boltzmann_demonstrations",
        "ModelConfig", "ValueWalkConfig", "PolicyWalkConfig", "AvrilConfig", "MethodConfigs",
        "METHODS", "run_method", "sample_to_file", "sample_posterior", "sample_policywalk",
        "sample_policywalk_hmc", "sample_avril")},
    **{name: ("valuewalk.continuous", f"vw.continuous.{name}") for name in (
        "Transitions", "load_transitions", "save_transitions", "generate_demonstrations",
        "ContinuousConfig", "sample_continuous", "JobConfig", "run_job", "ActionBox",
        "make_env", "successor_set", "fit_reward_gp", "reward_gp_from_posterior",
        "NavigationConfig", "run_navigation")},
    "run_chains": ("valuewalk.core.driver", "valuewalk.core.driver.run_chains"),
    "set_host_device_count": ("valuewalk.core.devices",
                              "valuewalk.core.devices.set_host_device_count"),
    "chain_devices": ("valuewalk.core.devices", "valuewalk.core.devices.chain_devices"),
    "KERNELS": ("valuewalk.core.kernels", "valuewalk.core.kernels.KERNELS"),
    "build_kernel": ("valuewalk.core.kernels", "valuewalk.core.kernels.build_kernel"),
    **{name: ("valuewalk.core.diagnostics", "vw.diagnose") for name in (
        "reward_summary", "sampler_warnings", "max_rhat", "min_bulk_ess")},
}

__all__ = ["__version__", *_API, *_SUBPACKAGES]

__getattr__, __dir__ = lazy_names(__name__, _API, __all__, submodules=_SUBPACKAGES,
                                  deprecated=_DEPRECATED)
