"""valuewalk: Bayesian inverse reinforcement learning by MCMC in value space.

The curated public API, ``import valuewalk as vw``::

    vw.enable_x64()                                   # valuewalk samples in float64
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=50, rationality=1.0)
    configs = vw.tabular.MethodConfigs(model=vw.tabular.ModelConfig(rationality=1.0))
    posterior = vw.tabular.sample(mdp, demos, configs)
    print(vw.diagnose(posterior).summary)

``vw.tabular`` and ``vw.continuous`` hold each kind of problem's names, with matching
``sample`` functions.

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
    "Posterior": "valuewalk.core.posterior",
    "load_posterior": "valuewalk.core.results",
    "save_posterior": "valuewalk.core.results",
    "diagnose": "valuewalk.core.diagnostics",
}
_SUBPACKAGES = ("tabular", "continuous", "data", "experiments")

__all__ = ["__version__", *_API, *_SUBPACKAGES]

__getattr__, __dir__ = lazy_names(__name__, _API, __all__, submodules=_SUBPACKAGES)
