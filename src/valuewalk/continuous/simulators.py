"""Successors from a simulator whose state can be set: the model-based successor set.

The paper's Section 3.2: when the environment can be queried, the rewards need not rest on the
one successor each demonstration pair happened to have. Every demonstrated state is paired with
every action, and each pair's successors are drawn from the simulator, started in that state.
That needs the simulator's state from an observation, which gymnasium has no general API for;
the environments whose observation determines their state are listed in ``STATE_FROM_OBSERVATION``
(CartPole's observation is its state; Acrobot's holds cos and sin of the joint angles). Box2D
environments (LunarLander) cannot be set and get a one-line error.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from valuewalk.core.errors import InputError

__all__ = ["STATE_FROM_OBSERVATION", "simulator_successors", "simulate_steps"]


def _observation_is_state(observation: np.ndarray) -> np.ndarray:
    return np.asarray(observation, dtype=np.float64)


def _acrobot_state(observation: np.ndarray) -> np.ndarray:
    cos1, sin1, cos2, sin2, velocity1, velocity2 = observation
    return np.array([np.arctan2(sin1, cos1), np.arctan2(sin2, cos2), velocity1, velocity2])


STATE_FROM_OBSERVATION: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "CartPole-v1": _observation_is_state,
    "Acrobot-v1": _acrobot_state,
    "valuewalk/SafeNavigation-v0": _observation_is_state,  # its observation is its state too
}


def simulator_successors(env_id: str, observations: np.ndarray, num_actions: int,
                         num_successors: int = 1, seed: int = 0,
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Step the simulator from every ``observation [N, d]`` with every action.

    Returns ``(next_observations [N, A, K, d], terminated [N, A, K])`` for ``K =
    num_successors`` draws each (identical for deterministic environments such as CartPole
    and Acrobot with their default settings).
    """
    size, dimension = observations.shape
    following, terminated = simulate_steps(
        env_id, np.repeat(observations, num_actions, axis=0),
        np.tile(np.arange(num_actions), size), num_successors, seed)
    return (following.reshape(size, num_actions, num_successors, dimension),
            terminated.reshape(size, num_actions, num_successors))


def simulate_steps(env_id: str, observations: np.ndarray, actions: np.ndarray,
                   num_successors: int = 1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Step the simulator ``K = num_successors`` times from each ``observations[m]`` with
    ``actions[m]`` (``[M]`` Discrete or ``[M, k]`` Box).

    Returns ``(next_observations [M, K, d], terminated [M, K])``.
    """
    if env_id not in STATE_FROM_OBSERVATION:
        raise InputError(f"the simulator successor set needs an environment whose state can be "
                         f"set from an observation; valuewalk knows "
                         f"{', '.join(STATE_FROM_OBSERVATION)}, not {env_id}")
    if num_successors < 1:
        raise InputError(f"successors per pair must be at least 1, got {num_successors}")
    from valuewalk.continuous.environments import make_env

    env = make_env(env_id)
    env.reset(seed=seed)
    simulator = env.unwrapped
    to_state = STATE_FROM_OBSERVATION[env_id]
    count, dimension = observations.shape
    following = np.zeros((count, num_successors, dimension))
    terminated = np.zeros((count, num_successors), bool)
    for m in range(count):
        state = to_state(observations[m])
        action = actions[m] if np.ndim(actions) == 2 else int(actions[m])
        for k in range(num_successors):
            simulator.state = state.copy()
            if hasattr(simulator, "steps_beyond_terminated"):
                simulator.steps_beyond_terminated = None
            observation, _, done, _, _ = simulator.step(action)
            following[m, k], terminated[m, k] = observation, done
    env.close()
    return following, terminated
