"""Tabular IRL: MDPs with a finite state space, their demonstrations, and every tabular method.

``vw.tabular.sample(mdp, demos, configs)`` runs a method of :data:`METHODS` (``auto``, the
default, the exact sampler chosen by size) and returns a
:class:`~valuewalk.core.posterior.Posterior`.
Names load on first use (the package imports nothing heavy).
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

# public name -> module that defines it
_API = {
    "TabularMDP": "valuewalk.tabular.mdp",
    "MDPStructure": "valuewalk.tabular.mdp",
    "Demonstrations": "valuewalk.data.demonstrations",
    "boltzmann_demonstrations": "valuewalk.tabular.mdp.gridworld",
    "load_mdp": "valuewalk.tabular.mdp.io",
    "save_mdp": "valuewalk.tabular.mdp.io",
    "load_mdp_structure": "valuewalk.tabular.mdp.io",
    "load_demonstrations": "valuewalk.data.demonstrations",
    "save_demonstrations": "valuewalk.data.demonstrations",
    "ModelConfig": "valuewalk.tabular.model",
    "ValueWalkConfig": "valuewalk.tabular.inference.valuewalk",
    "PolicyWalkConfig": "valuewalk.tabular.inference.policywalk",
    "AvrilConfig": "valuewalk.tabular.inference.avril",
    "DynamicsConfig": "valuewalk.tabular.mdp.dynamics",
    "dense_transitions": "valuewalk.tabular.inference.bayesian_dynamics",
    "MethodConfigs": "valuewalk.tabular.methods",
    "Method": "valuewalk.tabular.methods",
    "METHODS": "valuewalk.tabular.methods",
    "choose_method": "valuewalk.tabular.methods",
    "gridworld": "valuewalk.tabular.mdp.gridworld",
    "cell_gridworld": "valuewalk.tabular.mdp.cell_gridworld",
    "random_mdp": "valuewalk.tabular.mdp.random_mdp",
}
# the decision modules, as namespaces of their own (vw.tabular.active.rank, ...)
_SUBMODULES = {"active": "valuewalk.tabular.decisions.active",
               "robust": "valuewalk.tabular.decisions.robust",
               "plots": "valuewalk.tabular.plots"}

__all__ = ["sample", *_SUBMODULES, *_API]


def sample(mdp, demos, configs=None, method: str = "auto", log_prior=None,
           checkpoint_path=None):
    """The :class:`~valuewalk.core.posterior.Posterior` of ``method`` (a name of
    :data:`METHODS`, or ``auto``) for ``mdp`` and ``demos``; ``configs``: a
    :class:`MethodConfigs` (None: the defaults). Its InferenceData's contents are those of
    :func:`valuewalk.tabular.methods.run_method` (see :mod:`valuewalk.tabular.results`)."""
    from valuewalk.core.posterior import Posterior
    from valuewalk.tabular.methods import run_method

    return Posterior(run_method(method, mdp, demos, configs, log_prior, checkpoint_path))


__getattr__, __dir__ = lazy_names(__name__, _API, __all__, submodules=_SUBMODULES)
