"""The paper's gridworld (Figure 1, Table 1), as in the authors' public code.

``width x height`` cells in row-major order, index ``r * width + c``, row 0 at the top: the start
(0, 0) is the top-left cell and the goal the top-right cell (+10, terminal). Obstacles (-30) fill
column ``width // 2`` in rows ``0 .. height // 2 - 1`` (for 3x3 the single top-centre cell, between
start and goal); every other cell is -1. Five actions: stay, down, right, up,
left. The intended move happens with probability 0.9, and each of the five actions' targets gets
a further 0.02 (so the intended cell gets 0.92); moves off the grid stay put. State-only reward
of the state being left; discount 0.9.
"""

from __future__ import annotations

import numpy as np

from valuewalk.core.errors import InputError
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.mdp import TabularMDP, boltzmann_policy, optimal_q_values

__all__ = ["ACTIONS", "gridworld", "boltzmann_demonstrations"]

ACTIONS = ("stay", "down", "right", "up", "left")
_MOVES = ((0, 0), (1, 0), (0, 1), (-1, 0), (0, -1))  # (row, column) steps; row 0 at the top
GOAL_REWARD, OBSTACLE_REWARD, STEP_REWARD = 10.0, -30.0, -1.0


def _target(row: int, col: int, move: tuple[int, int], width: int, height: int) -> int:
    r, c = row + move[0], col + move[1]
    if not (0 <= r < height and 0 <= c < width):
        r, c = row, col
    return r * width + c


def gridworld(width: int, height: int | None = None,
              discount: float = 0.9) -> tuple[TabularMDP, np.ndarray]:
    """Build the gridworld MDP and its true state reward.

    Returns
    -------
    mdp : TabularMDP with ``width * height`` states and 5 actions.
    reward : float [S], the true reward.
    """
    height = width if height is None else height
    if width < 2 or height < 2:
        raise InputError(f"gridworld needs at least 2x2 cells, got {width}x{height}")
    num_states = width * height
    # successor lists [S, A, 6]: the intended target at 0.9, then every action's target at 0.02
    # (merged where they coincide, summed in this order)
    indices = np.zeros((num_states, len(_MOVES), 1 + len(_MOVES)), dtype=np.int64)
    for row in range(height):
        for col in range(width):
            targets = [_target(row, col, m, width, height) for m in _MOVES]
            indices[row * width + col] = [[target, *targets] for target in targets]
    probabilities = np.broadcast_to([0.9] + [0.02] * len(_MOVES), indices.shape)
    reward = np.full(num_states, STEP_REWARD)
    for row in range(height // 2):
        reward[row * width + width // 2] = OBSTACLE_REWARD
    goal = width - 1
    reward[goal] = GOAL_REWARD
    terminal = np.zeros(num_states, dtype=bool)
    terminal[goal] = True
    return TabularMDP.from_successors(indices, probabilities, discount, terminal), reward


def boltzmann_demonstrations(
    mdp: TabularMDP,
    reward: np.ndarray,
    num_pairs: int = 50,
    rationality: float = 1.0,
    seed: int = 0,
    start_state: int = 0,
    max_episode_length: int = 1000,
) -> Demonstrations:
    """Episodes of a Boltzmann expert from ``start_state`` until a terminal state.

    Pairs are collected episode by episode until ``num_pairs`` are reached; the unfinished last
    episode is dropped (so fewer than ``num_pairs`` pairs may be returned), as in the authors' code;
    when not even the first episode fits, its first ``num_pairs`` pairs are kept.
    The pair in the terminal state itself is not recorded (its action carries no information).
    Each pair's next state is recorded (``next_states``).
    """
    q_values, _ = optimal_q_values(mdp, reward)
    policy = boltzmann_policy(q_values, rationality)
    rng = np.random.default_rng(seed)
    states, actions, next_states, episodes = [], [], [], []
    episode = 0
    while True:
        s, ep_states, ep_actions, ep_next = start_state, [], [], []
        for _ in range(max_episode_length):
            if mdp.terminal[s]:
                break
            a = rng.choice(mdp.num_actions, p=policy[s])
            ep_states.append(s)
            ep_actions.append(a)
            s = mdp.sample_next_state(rng, s, a)
            ep_next.append(s)
        if len(states) + len(ep_states) > num_pairs or not mdp.terminal[s]:
            if not states:  # not even one whole episode fits: keep the start of the first
                states, actions = ep_states[:num_pairs], ep_actions[:num_pairs]
                next_states = ep_next[:num_pairs]
                episodes = [0] * len(states)
            break
        states += ep_states
        actions += ep_actions
        next_states += ep_next
        episodes += [episode] * len(ep_states)
        episode += 1
    return Demonstrations(np.array(states), np.array(actions), np.array(episodes),
                          np.array(next_states))
