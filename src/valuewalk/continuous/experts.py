"""Scripted experts for the continuous-control experiments, and demonstration generation.

The paper reused AVRIL's PPO demonstrations, which cannot be obtained; these experts are made
here, deterministically from a seed, so every dataset can be regenerated:

* ``CartPole-v1``: a linear state-feedback (LQR-style) controller, push right when
  ``K @ obs > 0``.
* ``Acrobot-v1``: energy pumping, torque ``sign(d theta_2 / dt)``.
* ``LunarLander-v3``: gymnasium's built-in heuristic controller.
* ``valuewalk/SafeNavigation-v0`` (continuous actions): full speed to the goal around the
  hazard, with Gaussian noise on every action
  (:func:`valuewalk.continuous.navigation.navigation_expert`).

Each is made stochastic by epsilon-random actions (a uniformly random action with probability
epsilon), so that the Boltzmann model of the expert is not degenerate; the navigation expert
is stochastic already (its epsilon is 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from valuewalk.core.errors import InputError

CARTPOLE_GAINS = np.array([0.5, 1.0, 20.0, 3.0])  # x, x_dot, theta, theta_dot


def cartpole_expert(observation: np.ndarray, env, rng) -> int:
    return int(CARTPOLE_GAINS @ observation > 0)


def acrobot_expert(observation: np.ndarray, env, rng) -> int:
    # actions 0, 1, 2 apply torque -1, 0, +1; pump energy along the second joint's motion
    return 2 if observation[5] > 0 else 0


def lunar_lander_expert(observation: np.ndarray, env, rng) -> int:
    from gymnasium.envs.box2d.lunar_lander import heuristic

    return int(heuristic(env.unwrapped, observation))


def safe_navigation_expert(observation: np.ndarray, env, rng) -> np.ndarray:
    from valuewalk.continuous.navigation import navigation_expert

    return navigation_expert(observation, rng)


@dataclass(frozen=True)
class ExpertPreset:
    """A scripted controller ``(observation, env, rng) -> action`` and the epsilon of its
    random actions."""

    controller: Callable[[np.ndarray, object, np.random.Generator], int | np.ndarray]
    epsilon: float


EXPERTS = {
    # epsilon: as random as each controller tolerates before its return falls visibly
    # (`valuewalk demos generate --epsilon E` prints the return for any other choice)
    "CartPole-v1": ExpertPreset(cartpole_expert, 0.2),
    "Acrobot-v1": ExpertPreset(acrobot_expert, 0.02),
    "LunarLander-v3": ExpertPreset(lunar_lander_expert, 0.01),
    "valuewalk/SafeNavigation-v0": ExpertPreset(safe_navigation_expert, 0.0),
}


def expert_for(env_id: str) -> ExpertPreset:
    if env_id not in EXPERTS:
        raise InputError(
            f"no scripted expert for {env_id!r}; experts exist for {', '.join(EXPERTS)} "
            "(bring your own demonstrations file for other environments)"
        )
    return EXPERTS[env_id]


def rollout(env, policy: Callable[[np.ndarray], int], seed: int) -> dict:
    """One episode; returns arrays ``observations [T, d]``, ``actions [T]`` (``[T, k]`` for
    Box actions), ``next_observations [T, d]``, ``terminated [T]``, ``truncated [T]``,
    ``rewards [T]`` and the ``return``."""
    observation, _ = env.reset(seed=seed)
    record = {key: [] for key in ("observations", "actions", "next_observations", "terminated",
                                  "truncated", "rewards")}
    while True:
        action = policy(observation)
        next_observation, reward, terminated, truncated, _ = env.step(action)
        for key, value in zip(record, (observation, action, next_observation, terminated,
                                       truncated, float(reward)), strict=True):
            record[key].append(value)
        observation = next_observation
        if terminated or truncated:
            break
    arrays = {key: np.asarray(value) for key, value in record.items()}
    arrays["return"] = float(np.sum(arrays["rewards"]))
    return arrays


def generate_demonstrations(env_id: str, num_trajectories: int, seed: int = 0,
                            epsilon: float | None = None, progress: bool = True) -> dict:
    """Flat transitions of ``num_trajectories`` expert episodes: the keys of
    :class:`valuewalk.continuous.data.Transitions` and the per-step ``rewards [T]`` (which the
    Minari writer needs; :func:`transitions_of` drops them). Episode ``i`` is reset with
    seed ``seed * 100_000 + i`` and its random actions come from ``default_rng((seed, i))``."""
    from valuewalk.continuous.environments import action_space_kind, make_env

    if num_trajectories < 1:
        raise InputError(f"--trajectories must be at least 1, got {num_trajectories}")
    preset = expert_for(env_id)
    epsilon = preset.epsilon if epsilon is None else epsilon
    if not 0.0 <= epsilon <= 1.0:
        raise InputError(f"epsilon must lie in [0, 1], got {epsilon}")
    env = make_env(env_id)
    discrete = action_space_kind(env, env_id) == "discrete"
    episodes = []
    iterator = range(num_trajectories)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"{env_id} expert episodes", unit="episode")
    for index in iterator:
        rng = np.random.default_rng((seed, index))

        def policy(observation, rng=rng):
            if rng.uniform() < epsilon:
                if discrete:
                    return int(rng.integers(env.action_space.n))
                return rng.uniform(env.action_space.low, env.action_space.high)
            return preset.controller(observation, env, rng)

        episodes.append(rollout(env, policy, seed * 100_000 + index))
    env.close()
    data = {key: np.concatenate([e[key] for e in episodes]) for key in
            ("observations", "actions", "next_observations", "terminated", "truncated",
             "rewards")}
    data["observations"] = data["observations"].astype(np.float64)
    data["next_observations"] = data["next_observations"].astype(np.float64)
    data["actions"] = data["actions"].astype(np.int64 if discrete else np.float64)
    data["episode"] = np.concatenate([np.full(len(e["actions"]), i) for i, e in
                                      enumerate(episodes)])
    data["returns"] = np.array([e["return"] for e in episodes])
    return data


def transitions_of(data: dict):
    """The :class:`~valuewalk.continuous.data.Transitions` of
    :func:`generate_demonstrations`' output."""
    from valuewalk.continuous.data import KEYS, Transitions

    return Transitions(**{key: data[key] for key in KEYS})
