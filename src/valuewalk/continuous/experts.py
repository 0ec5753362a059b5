"""Scripted experts for the continuous-control experiments, and demonstration generation.

The paper reused AVRIL's PPO demonstrations, which cannot be obtained; these experts are made
here, deterministically from a seed, so every dataset can be regenerated. Each Discrete expert
is Boltzmann-rational in a scripted preference ``u(s, a)``: it draws ``a`` with probability
``softmax(rationality * u(s, .))``, so it errs at every step, more often where the actions'
preferences are close, as the model ValueWalk fits assumes.

* ``CartPole-v1``: ``u(s, right) - u(s, left) = K @ s``, a linear state feedback (LQR-style),
  rationality 2 (26% of its actions are not the greedy one; every episode reaches 500).
* ``Acrobot-v1``: ``u(s, torque) = torque * w @ phi(s)``, energy pumping along the second
  joint's motion with a phase correction (``phi``: the angular velocities, sines and cosines of
  both joint angles and of their sum, and a constant), ``w`` found by the cross-entropy method
  over 30-episode returns, rationality 2.
* ``LunarLander-v3``: gymnasium's heuristic controller (its target angle and hover terms, with
  gains re-tuned by the cross-entropy method) turned into preferences: ``u(noop) = 0``,
  ``u(main) = hover - max(|angle|, t)``, ``u(left) = angle - t``, ``u(right) = -angle - t``,
  rationality 100 (the terms are of order 0.1).
* ``valuewalk/SafeNavigation-v0`` (continuous actions): full speed to the goal around the
  hazard, with Gaussian noise on every action
  (:func:`valuewalk.continuous.navigation.navigation_expert`).
* ``Pendulum-v1`` (continuous torque in ``[-2, 2]``): energy-based swing-up, a PD balance
  near the top, Gaussian noise of sd ``PENDULUM_NOISE`` on every torque
  (:func:`pendulum_controller`). It has no model preset: it is the Box-action environment the
  tests and ``benchmarks/RESULTS.md`` use for "an environment without a preset".

``epsilon`` (default 0) mixes in uniformly random actions as well. The returns over 1,000
episodes are in ``experiments/grid/README.md`` (``valuewalk demos generate`` prints them);
``experiments/experts/`` holds the searches that set the Acrobot and LunarLander constants.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from valuewalk.core.errors import InputError

__all__ = [
    "CARTPOLE_GAINS", "ACROBOT_WEIGHTS", "LUNAR_LANDER_GAINS", "cartpole_preferences",
    "acrobot_features", "acrobot_preferences", "lunar_lander_preferences",
    "safe_navigation_expert", "PENDULUM_GAINS", "PENDULUM_NOISE", "pendulum_controller",
    "ExpertPreset", "EXPERTS", "boltzmann_action", "expert_for",
    "rollout", "generate_demonstrations",
]

CARTPOLE_GAINS = np.array([0.5, 1.0, 20.0, 3.0])  # x, x_dot, theta, theta_dot
# theta1_dot, theta2_dot, sin t1, cos t1, sin t2, cos t2, sin(t1 + t2), cos(t1 + t2), 1
ACROBOT_WEIGHTS = np.array([-0.77, 1.05, 0.62, 0.31, -0.38, 0.05, -1.46, -0.81, 0.51])
# gymnasium's heuristic has 0.5, 1.0, 0.4, 0.55, 0.5, 1.0, 0.5, 0.5, 0.05, 0.5
# (cross-entropy method at rationality 100: 15 rounds of 24 candidates x 24 episodes)
LUNAR_LANDER_GAINS = np.array([0.45, 0.75, 0.40, 0.48, 0.72, 0.77, 0.34, 0.45, 0.06, 0.83])
# Pendulum: swing-up gain, balance gains on the angle and the angular velocity, and the cosine
# of the angle from the top inside which the balance takes over
PENDULUM_GAINS = np.array([2.0, 10.0, 2.5, 0.9])
PENDULUM_NOISE = 0.3


def cartpole_preferences(observation: np.ndarray, env) -> np.ndarray:
    return np.array([0.0, CARTPOLE_GAINS @ observation])


def acrobot_features(observation: np.ndarray) -> np.ndarray:
    theta1 = np.arctan2(observation[1], observation[0])
    theta2 = np.arctan2(observation[3], observation[2])
    return np.array([observation[4], observation[5], observation[1], observation[0],
                     observation[3], observation[2], np.sin(theta1 + theta2),
                     np.cos(theta1 + theta2), 1.0])


def acrobot_preferences(observation: np.ndarray, env) -> np.ndarray:
    # actions 0, 1, 2 apply torque -1, 0, +1
    return np.array([-1.0, 0.0, 1.0]) * (ACROBOT_WEIGHTS @ acrobot_features(observation))


def lunar_lander_preferences(observation: np.ndarray, env) -> np.ndarray:
    """Gymnasium's heuristic (``gymnasium.envs.box2d.lunar_lander.heuristic``) as preferences,
    with the gains of ``LUNAR_LANDER_GAINS``: angle target ``g0 x + g1 vx`` clipped to
    ``[-g2, g2]``, hover target ``g3 |x|``, angle term ``g4 (target - angle) - g5 omega``,
    hover term ``g6 (target - y) - g7 vy``, threshold ``g8``, after leg contact the hover term
    ``-g9 vy`` and no angle term."""
    g, s = LUNAR_LANDER_GAINS, observation
    angle_target = np.clip(s[0] * g[0] + s[2] * g[1], -g[2], g[2])
    hover_target = g[3] * abs(s[0])
    angle = (angle_target - s[4]) * g[4] - s[5] * g[5]
    hover = (hover_target - s[1]) * g[6] - s[3] * g[7]
    if s[6] or s[7]:  # a leg touches the ground
        angle, hover = 0.0, -s[3] * g[9]
    return np.array([0.0, angle - g[8], hover - max(abs(angle), g[8]), -angle - g[8]])


def safe_navigation_expert(observation: np.ndarray, env, rng) -> np.ndarray:
    from valuewalk.continuous.navigation import navigation_expert

    return navigation_expert(observation, rng)


def pendulum_controller(observation: np.ndarray, env, rng) -> np.ndarray:
    """``Pendulum-v1``'s expert: with ``observation = (cos theta, sin theta, omega)`` and the
    energy ``e = omega^2 / 30 + cos theta`` (1 at rest at the top), swing up with torque
    ``g0 sign(omega (1 - e))`` and, within ``cos theta > g3`` of the top, balance with
    ``-(g1 theta + g2 omega)``; then add ``N(0, PENDULUM_NOISE^2)`` and clip to ``[-2, 2]``."""
    g = PENDULUM_GAINS
    cos_theta, sin_theta, omega = (float(value) for value in observation)
    theta = np.arctan2(sin_theta, cos_theta)
    if cos_theta > g[3]:
        torque = -(g[1] * theta + g[2] * omega)
    else:
        energy = omega ** 2 / 30.0 + cos_theta
        torque = g[0] * np.sign(omega * (1.0 - energy)) if omega != 0.0 else g[0]
    torque += PENDULUM_NOISE * rng.standard_normal()
    return np.clip(np.array([torque]), env.action_space.low, env.action_space.high)


@dataclass(frozen=True)
class ExpertPreset:
    """A Boltzmann-rational expert, ``preferences(observation, env) -> u [A]`` drawn by
    ``softmax(rationality * u)``, or (Box actions) a stochastic ``controller(observation, env,
    rng) -> action``; and the ``epsilon`` of extra uniformly random actions."""

    preferences: Callable[[np.ndarray, object], np.ndarray] | None = None
    rationality: float = 1.0
    controller: Callable[[np.ndarray, object, np.random.Generator], np.ndarray] | None = None
    epsilon: float = 0.0


EXPERTS = {
    "CartPole-v1": ExpertPreset(cartpole_preferences, rationality=2.0),
    "Acrobot-v1": ExpertPreset(acrobot_preferences, rationality=2.0),
    "LunarLander-v3": ExpertPreset(lunar_lander_preferences, rationality=100.0),
    "valuewalk/SafeNavigation-v0": ExpertPreset(controller=safe_navigation_expert),
    "Pendulum-v1": ExpertPreset(controller=pendulum_controller),
}


def boltzmann_action(preferences: np.ndarray, rationality: float,
                     rng: np.random.Generator) -> int:
    """A draw from ``softmax(rationality * preferences)``."""
    logits = rationality * np.asarray(preferences, dtype=np.float64)
    weights = np.exp(logits - logits.max())
    return int(rng.choice(len(weights), p=weights / weights.sum()))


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
                            epsilon: float | None = None, progress: bool = True,
                            rationality: float | None = None):
    """The :class:`~valuewalk.data.transitions.Transitions` of ``num_trajectories`` expert
    episodes, with their per-step ``rewards [T]`` (which the Minari writer needs). Episode
    ``i`` is reset with seed ``seed * 100_000 + i`` and its random actions come from
    ``default_rng((seed, i))``."""
    from valuewalk.continuous.environments import action_space_kind, make_env
    from valuewalk.data.transitions import Transitions

    if num_trajectories < 1:
        raise InputError(f"num_trajectories must be at least 1, got {num_trajectories}")
    preset = expert_for(env_id)
    epsilon = preset.epsilon if epsilon is None else epsilon
    if not 0.0 <= epsilon <= 1.0:
        raise InputError(f"epsilon must lie in [0, 1], got {epsilon}")
    if rationality is not None:
        if preset.preferences is None:
            raise InputError(f"the {env_id} expert is not Boltzmann-rational; rationality "
                             "applies to the Discrete experts", field="rationality")
        if not np.isfinite(rationality) or rationality <= 0:
            raise InputError(f"rationality must be positive and finite, got {rationality}")
    rationality = preset.rationality if rationality is None else rationality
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
            if preset.controller is not None:
                return preset.controller(observation, env, rng)
            return boltzmann_action(preset.preferences(observation, env), rationality, rng)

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
    return Transitions(**data)

