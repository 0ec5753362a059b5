"""The tabular MDP and what is computed of it alone: the MDP type and its checks
(:mod:`~valuewalk.tabular.mdp.core`, whose names are re-exported here), the Bellman maps and
planning, the log determinant of ``I - gamma P_pi`` (dense, banded, sparse), the dynamics
estimated from demonstrations, the MDP files and the example MDPs (gridworld, random)."""

from valuewalk.tabular.mdp.core import *  # noqa: F403
from valuewalk.tabular.mdp.core import __all__  # noqa: F401
