"""The experiments on top of the library: the paper's control jobs and their sweeps, the
navigation task, the simulated active-learning loop and the gridworld comparison.

``vw.experiments.run_job(JobConfig(...))`` is what ``valuewalk control run`` calls,
``run_navigation`` what ``valuewalk navigation`` calls, ``run_active`` what ``valuewalk active``
calls and ``gridworld_experiment`` what ``valuewalk gridworld`` calls. They import the library
(``vw.tabular``, ``vw.continuous``, ``vw.data``, ``valuewalk.core``); nothing in the library
imports them. Names load on first use.
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

# public name -> module that defines it
_API = {
    "JobConfig": "valuewalk.experiments.control",
    "ModelChoice": "valuewalk.continuous.presets",
    "CONTROL_METHODS": "valuewalk.experiments.control",
    "run_job": "valuewalk.experiments.control",
    "sweep": "valuewalk.experiments.control",
    "NavigationConfig": "valuewalk.experiments.navigation",
    "run_navigation": "valuewalk.experiments.navigation",
    "ActiveConfig": "valuewalk.experiments.active",
    "run_active": "valuewalk.experiments.active",
    "GridworldConfig": "valuewalk.experiments.gridworld",
    "gridworld_experiment": "valuewalk.experiments.gridworld",
}

__all__ = list(_API)

__getattr__, __dir__ = lazy_names(__name__, _API, __all__)
