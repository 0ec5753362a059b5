"""The safe-navigation task: a 2-D point that must reach a goal around a hazard.

``valuewalk/SafeNavigation-v0`` (registered with gymnasium when this module is imported):

* state ``s`` in ``[-10, 10]^2``, action ``a`` in ``[-1, 1]^2`` (clipped to the box);
* ``s' = clip(s + a + N(0, 0.1^2 I), -10, 10)``;
* reward of a step, judged at ``s'``: ``+10`` on reaching the goal region (both coordinates
  ``>= 9``), which ends the episode; ``-50`` inside the hazard square ``[4, 6]^2``; ``-50`` when
  ``s + a + noise`` left the box (the state is clipped back, the episode goes on); ``-1``
  otherwise. The hazard does not end the episode: an agent that wanders into it keeps paying;
* 100 steps at most (a ``TimeLimit``); the start is ``N(0, I)``, clipped to the box.

The transition density is known (:func:`transition_log_density`), which is what the
importance-sampled successor set needs. Because of the clipping, ``s'`` has a density in the
interior and point masses on the walls; the density here is with respect to Lebesgue measure in
the interior plus counting measure on the walls, coordinate by coordinate, and every proposal
(:func:`propose_successors`) has the same structure, so ``p / q`` is a proper density ratio.

The expert (:func:`navigation_expert`) heads for the goal at full speed, detouring through a
waypoint beside the hazard when the straight line would pass near it, with Gaussian noise of sd
0.2 on each action coordinate (its per-step randomness).
"""

from __future__ import annotations

import numpy as np
from scipy.special import log_ndtr

from valuewalk.core.extras import import_optional

__all__ = [
    "ENV_ID", "BOUND", "NOISE_SD", "GOAL_LOW", "HAZARD", "MAX_STEPS", "EXPERT_NOISE_SD",
    "EXPERT_MARGIN", "GOAL_TARGET", "WAYPOINTS", "in_hazard", "in_goal", "step_reward",
    "expected_reward", "transition_log_density", "propose_successors", "navigation_expert",
    "SafeNavigationEnv",
]

ENV_ID = "valuewalk/SafeNavigation-v0"
BOUND = 10.0
NOISE_SD = 0.1
GOAL_LOW = 9.0
HAZARD = (4.0, 6.0)
MAX_STEPS = 100
GOAL_REWARD, HAZARD_REWARD, WALL_REWARD, STEP_REWARD = 10.0, -50.0, -50.0, -1.0
EXPERT_NOISE_SD = 0.2
EXPERT_MARGIN = 1.0
GOAL_TARGET = np.array([9.4, 9.4])
WAYPOINTS = (np.array([2.8, 7.2]), np.array([7.2, 2.8]))  # above / below the diagonal


def in_hazard(states: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """``[...]`` bool: ``states [..., 2]`` inside the hazard square (grown by ``margin``)."""
    low, high = HAZARD[0] - margin, HAZARD[1] + margin
    states = np.asarray(states)
    return np.all((states >= low) & (states <= high), axis=-1)


def in_goal(states: np.ndarray) -> np.ndarray:
    return np.all(np.asarray(states) >= GOAL_LOW, axis=-1)


def step_reward(next_states: np.ndarray, left_box: np.ndarray) -> np.ndarray:
    """The reward of arriving at ``next_states [..., 2]`` (``left_box [...]`` bool)."""
    reward = np.full(np.shape(left_box), STEP_REWARD)
    reward = np.where(in_goal(next_states), GOAL_REWARD, reward)
    reward = np.where(in_hazard(next_states), HAZARD_REWARD, reward)
    return np.where(left_box, WALL_REWARD, reward)


def expected_reward(states: np.ndarray, actions: np.ndarray, num_draws: int = 256,
                    seed: int = 0) -> np.ndarray:
    """``[...]``: Monte Carlo ``E[r | s, a]`` for ``states, actions [..., 2]`` (the true reward
    that IRL recovers up to shaping; used to draw the truth beside the posterior)."""
    rng = np.random.default_rng(seed)
    moved = (np.asarray(states)[..., None, :] + np.clip(actions, -1, 1)[..., None, :]
             + NOISE_SD * rng.standard_normal((*np.shape(states)[:-1], num_draws, 2)))
    left = np.any(np.abs(moved) > BOUND, axis=-1)
    return step_reward(np.clip(moved, -BOUND, BOUND), left).mean(axis=-1)


def _clipped_gaussian_log_density(next_states, mean, sd):
    """Per coordinate: normal density inside the box, tail mass on the walls; summed."""
    z = (next_states - mean) / sd
    inside = -0.5 * z**2 - np.log(sd) - 0.5 * np.log(2 * np.pi)
    upper = log_ndtr(-(BOUND - mean) / sd)
    lower = log_ndtr((-BOUND - mean) / sd)
    per = np.where(next_states >= BOUND, upper, np.where(next_states <= -BOUND, lower, inside))
    return per.sum(axis=-1)


def transition_log_density(states: np.ndarray, actions: np.ndarray,
                           next_states: np.ndarray) -> np.ndarray:
    """``log p(s' | s, a)``: ``states, actions [M, 2]``, ``next_states [M, K, 2]`` -> ``[M, K]``
    (see the module docstring for the reference measure on the walls)."""
    mean = (np.asarray(states) + np.clip(actions, -1, 1))[:, None, :]
    return _clipped_gaussian_log_density(np.asarray(next_states), mean, NOISE_SD)


def propose_successors(states: np.ndarray, actions: np.ndarray, num_successors: int,
                       rng: np.random.Generator, widen: float = 2.0,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """A defensive proposal: the dynamics with ``widen`` times the noise sd.

    Returns ``(next_states [M, K, 2], log q [M, K])``. Heavier tails than ``p`` keep the
    weights ``p / q`` bounded (at most ``widen^2`` in the interior).
    """
    mean = (np.asarray(states) + np.clip(actions, -1, 1))[:, None, :]
    sd = widen * NOISE_SD
    draws = np.clip(mean + sd * rng.standard_normal((len(states), num_successors, 2)),
                    -BOUND, BOUND)
    return draws, _clipped_gaussian_log_density(draws, mean, sd)


def navigation_expert(observation: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The expert's action at ``observation [2]``: full speed towards the goal, through a
    waypoint beside the hazard when the straight line passes within ``EXPERT_MARGIN`` of it,
    plus ``N(0, 0.2^2)`` noise on each coordinate, clipped to ``[-1, 1]``."""
    position = np.asarray(observation, dtype=np.float64)
    target = GOAL_TARGET
    path = position + np.linspace(0, 1, 25)[:, None] * (GOAL_TARGET - position)
    if np.any(in_hazard(path, EXPERT_MARGIN)):
        target = WAYPOINTS[0] if position[1] >= position[0] else WAYPOINTS[1]
    direction = target - position
    distance = np.linalg.norm(direction)
    heading = direction / max(distance, 1e-9) * min(1.0, distance)
    return np.clip(heading + EXPERT_NOISE_SD * rng.standard_normal(2), -1.0, 1.0)


def _environment_class():
    gym = import_optional("gymnasium")

    class SafeNavigationEnv(gym.Env):
        """See :mod:`valuewalk.continuous.navigation`. ``info["hazard"]`` and
        ``info["left_box"]`` say what the step hit."""

        metadata = {"render_modes": []}

        def __init__(self):
            self.observation_space = gym.spaces.Box(-BOUND, BOUND, (2,), np.float64)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
            self.state = np.zeros(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.state = np.clip(self.np_random.standard_normal(2), -BOUND, BOUND)
            return self.state.copy(), {}

        def step(self, action):
            action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
            moved = self.state + action + NOISE_SD * self.np_random.standard_normal(2)
            left_box = bool(np.any(np.abs(moved) > BOUND))
            self.state = np.clip(moved, -BOUND, BOUND)
            reward = float(step_reward(self.state, np.array(left_box)))
            terminated = bool(in_goal(self.state))
            info = {"hazard": bool(in_hazard(self.state)), "left_box": left_box}
            return self.state.copy(), reward, terminated, False, info

    return SafeNavigationEnv


SafeNavigationEnv = _environment_class()


def _register() -> None:
    gym = import_optional("gymnasium")

    if ENV_ID not in gym.registry:  # a string entry point: the spec serialises (Minari)
        gym.register(id=ENV_ID, entry_point=f"{__name__}:SafeNavigationEnv",
                     max_episode_steps=MAX_STEPS)


_register()
