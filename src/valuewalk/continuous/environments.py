"""Making gymnasium environments, valuewalk's own included, with one-line errors.

valuewalk registers its environments (``valuewalk/SafeNavigation-v0``) with gymnasium when
:mod:`valuewalk.continuous.navigation` is imported; :func:`make_env` imports it first, so every
valuewalk command knows them. From your own code, ``import valuewalk.continuous.navigation``
before ``gymnasium.make``, or use gymnasium's ``"module:id"`` form:
``gymnasium.make("valuewalk.continuous.navigation:valuewalk/SafeNavigation-v0")``.
"""

from __future__ import annotations

from valuewalk.core.errors import InputError
from valuewalk.core.extras import import_optional

__all__ = ["make_env", "action_space_kind"]


def make_env(env_id: str, **kwargs):
    """``gymnasium.make(env_id)``; an unknown id is an :class:`InputError` in one line, and so
    is a missing gymnasium (the ``control`` extra)."""
    gym = import_optional("gymnasium")

    import valuewalk.continuous.navigation  # noqa: F401  (registers valuewalk's environments)

    try:
        return gym.make(env_id, **kwargs)
    except Exception as error:  # gymnasium raises several types for unknown ids
        message = (str(error).splitlines() or [""])[0].strip() or type(error).__name__
        raise InputError(f"cannot make environment {env_id!r}: {message}") from None


def action_space_kind(env, env_id: str) -> str:
    """``"discrete"`` or ``"box"``; any other action space is an :class:`InputError`."""
    import gymnasium as gym

    if isinstance(env.action_space, gym.spaces.Discrete):
        return "discrete"
    if isinstance(env.action_space, gym.spaces.Box) and len(env.action_space.shape) == 1:
        return "box"
    raise InputError(f"{env_id} has a {type(env.action_space).__name__} action space; valuewalk "
                     "takes Discrete actions or a one-dimensional Box")
