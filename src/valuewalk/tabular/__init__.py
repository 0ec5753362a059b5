"""Tabular IRL: MDPs with a finite state space, their demonstrations, and every tabular method.

``vw.tabular.sample(mdp, demos, configs)`` runs a method of :data:`METHODS` (``auto``, the
default, the exact sampler chosen by size) and returns its posterior as an InferenceData.
Names load on first use (the package imports nothing heavy).
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

# public name -> module that defines it
_API = {
    "TabularMDP": "valuewalk.tabular.mdp",
    "MDPStructure": "valuewalk.tabular.mdp",
    "Demonstrations": "valuewalk.data.demonstrations",
    "boltzmann_demonstrations": "valuewalk.tabular.gridworld",
    "load_mdp": "valuewalk.tabular.io",
    "save_mdp": "valuewalk.tabular.io",
    "load_mdp_structure": "valuewalk.tabular.io",
    "load_demonstrations": "valuewalk.data.demonstrations",
    "save_demonstrations": "valuewalk.data.demonstrations",
    "ModelConfig": "valuewalk.tabular.model",
    "ValueWalkConfig": "valuewalk.tabular.valuewalk",
    "PolicyWalkConfig": "valuewalk.tabular.policywalk",
    "AvrilConfig": "valuewalk.tabular.avril",
    "DynamicsConfig": "valuewalk.tabular.dynamics",
    "dense_transitions": "valuewalk.tabular.bayesian_dynamics",
    "MethodConfigs": "valuewalk.tabular.methods",
    "Method": "valuewalk.tabular.methods",
    "METHODS": "valuewalk.tabular.methods",
    "choose_method": "valuewalk.tabular.methods",
    "run_method": "valuewalk.tabular.methods",
    "sample_to_file": "valuewalk.tabular.methods",
    "sample_posterior": "valuewalk.tabular.sampling",
    "sample_policywalk": "valuewalk.tabular.policywalk",
    "sample_policywalk_hmc": "valuewalk.tabular.policywalk_hmc",
    "sample_avril": "valuewalk.tabular.avril",
}

# gridworld and random_mdp share their modules' names: imported here, so that the import
# system's binding of a submodule to its package name comes first and the function wins
from valuewalk.tabular.gridworld import gridworld  # noqa: E402
from valuewalk.tabular.random_mdp import random_mdp  # noqa: E402

__all__ = ["sample", "gridworld", "random_mdp", "active", *_API]


def sample(mdp, demos, configs=None, method: str = "auto", log_prior=None,
           checkpoint_path=None):
    """Posterior draws of ``method`` (a name of :data:`METHODS`, or ``auto``) for ``mdp`` and
    ``demos``, as an InferenceData (:mod:`valuewalk.tabular.results`); ``configs``: a
    :class:`MethodConfigs` (None: the defaults). See
    :func:`valuewalk.tabular.methods.run_method`."""
    from valuewalk.tabular.methods import run_method

    return run_method(method, mdp, demos, configs, log_prior, checkpoint_path)


__getattr__, __dir__ = lazy_names(__name__, _API, __all__, submodules=("active",))
