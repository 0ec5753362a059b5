"""A gridworld of cell types, a terminal goal and a jail: the set-up modelled on the gridworld
of the PAC active-IRL paper (Bajgar et al. 2025, arXiv 2508.03693, "PAC Apprenticeship
Learning with Bayesian Active Inverse Reinforcement Learning").

What the paper's description gives: a grid with a terminal goal, a "jail" state that cannot be
left, and cell types (mud, water, lava) whose rewards the learner does not know. What it leaves
silent, and is assumed here:

* **Layout.** ``size x size`` cells in row-major order (index ``r * size + c``, row 0 at the
  top). The start is the top-left cell, the goal the bottom-right one. The jail and every other
  cell's type are drawn from the generator seeded ``[size, seed]``: the jail uniformly among the
  cells other than the start and the goal, each remaining cell ``plain``, ``mud``, ``water`` or
  ``lava`` with probabilities :data:`CELL_PROBABILITIES`. A seed is a layout.
* **Rewards** (state rewards of the state being left, as the paper's gridworld of
  :mod:`~valuewalk.tabular.mdp.gridworld`): :data:`CELL_REWARDS`, the goal +10 (terminal), the
  jail -10 every step for ever (it is not terminal: each action stays there with probability
  one, so its value is -10 / (1 - gamma)). The learner's model knows none of them: its prior is
  the tabular model's, independent over the states, which does not know that cells of one type
  share a reward.
* **Dynamics** as the paper's gridworld: five actions (stay, down, right, up, left), the
  intended move with probability 0.9 and each of the five actions' targets a further 0.02;
  moves off the grid stay put; discount 0.9.
"""

from __future__ import annotations

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.gridworld import gridworld

__all__ = ["CELL_TYPES", "CELL_REWARDS", "CELL_PROBABILITIES", "JAIL_REWARD", "GOAL_REWARD",
           "cell_gridworld"]

CELL_TYPES = ("plain", "mud", "water", "lava")
CELL_REWARDS = {"plain": -1.0, "mud": -3.0, "water": -6.0, "lava": -20.0}
CELL_PROBABILITIES = (0.6, 0.2, 0.12, 0.08)
JAIL_REWARD, GOAL_REWARD = -10.0, 10.0


def cell_gridworld(size: int, seed: int = 0, discount: float = 0.9
                   ) -> tuple[TabularMDP, np.ndarray, np.ndarray]:
    """The gridworld of the module docstring.

    Returns
    -------
    mdp : TabularMDP with ``size * size`` states and 5 actions; the goal is terminal.
    reward : float [S], the true reward.
    cells : str [S], each state's type: one of :data:`CELL_TYPES`, ``"goal"`` or ``"jail"``.
    """
    if int(size) != size or size < 3:
        raise InputError(f"the cell gridworld needs at least 3x3 cells, got size {size}")
    size = int(size)
    base, _ = gridworld(size, discount=discount)
    num_states = size * size
    start, goal = 0, num_states - 1
    rng = np.random.default_rng([size, seed])
    jail = int(rng.choice(np.arange(1, goal)))
    cells = rng.choice(np.array(CELL_TYPES, dtype=object), size=num_states,
                       p=CELL_PROBABILITIES)
    cells[start] = "plain"
    cells[goal], cells[jail] = "goal", "jail"
    reward = np.array([CELL_REWARDS.get(cell, 0.0) for cell in cells])
    reward[goal], reward[jail] = GOAL_REWARD, JAIL_REWARD
    indices, probabilities = (np.array(array) for array in base.successors)
    indices[jail], probabilities[jail] = jail, 0.0
    probabilities[jail, :, 0] = 1.0
    terminal = np.zeros(num_states, dtype=bool)
    terminal[goal] = True
    mdp = TabularMDP.from_successors(indices, probabilities, discount, terminal)
    return mdp, reward, cells.astype(str)
