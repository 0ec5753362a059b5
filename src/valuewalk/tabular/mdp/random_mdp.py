"""Random sparse MDPs: the large test problems of the scaling benchmarks (issue 11).

Every state-action pair gets ``num_successors`` successor states drawn uniformly (with
replacement; repeats merge) and probabilities from a flat Dirichlet; the true state reward is
standard normal. There are no terminal states, so demonstrations are one long Boltzmann
trajectory from state 0 (see :func:`valuewalk.tabular.mdp.gridworld.boltzmann_demonstrations`).

Uniform successors make the graph an expander: a sparse LU of ``I - gamma P_pi`` fills in almost
completely (its cost at 10,000 states is in ``benchmarks/RESULTS.md``, section "scaling"), so the
exact target's determinant is out of reach there, while everything that needs only the successor
lists stays cheap.
"""

from __future__ import annotations

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.tabular.mdp import TabularMDP

__all__ = ["random_mdp"]


def random_mdp(num_states: int, num_actions: int = 5, num_successors: int = 5,
               discount: float = 0.9, seed: int = 0) -> tuple[TabularMDP, np.ndarray]:
    """A random sparse MDP and its true state reward.

    Returns
    -------
    mdp : TabularMDP with ``num_states`` states, ``num_actions`` actions and at most
        ``num_successors`` successors per pair, built from successor lists (no dense array).
    reward : float [S], standard normal.
    """
    for name, value in (("num_states", num_states), ("num_actions", num_actions),
                        ("num_successors", num_successors)):
        if int(value) != value or value < 1:
            raise InputError(f"{name} must be a positive integer, got {value}")
    rng = np.random.default_rng(seed)
    shape = (num_states, num_actions, num_successors)
    indices = rng.integers(0, num_states, size=shape)
    probabilities = rng.dirichlet(np.ones(num_successors), size=shape[:2])
    reward = rng.normal(size=num_states)
    return TabularMDP.from_successors(indices, probabilities, discount), reward
