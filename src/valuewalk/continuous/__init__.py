"""Continuous-state IRL: gymnasium environments, their demonstrations, ValueWalk over the
parameters of a Q-model and the baselines (the control experiments are
:mod:`valuewalk.experiments`).

``vw.continuous.sample(data, action_space, config)`` runs continuous ValueWalk and returns a
:class:`~valuewalk.core.posterior.Posterior`; ``vw.continuous.apprentice_policy(posterior)`` is
its apprentice and
``vw.continuous.evaluate_policy(env_id, policy, episodes, seed)`` its returns. Names load on
first use (the package imports nothing heavy).
"""

from __future__ import annotations

from valuewalk.core.lazy import lazy_names

# public name -> module that defines it
_API = {
    "Transitions": "valuewalk.data.transitions",
    "load_transitions": "valuewalk.data.transitions",
    "save_transitions": "valuewalk.data.transitions",
    "generate_demonstrations": "valuewalk.continuous.experts",
    "ContinuousConfig": "valuewalk.continuous.config",
    "apprentice_policy": "valuewalk.continuous.apprentice",
    "evaluate_policy": "valuewalk.continuous.apprentice",
    "ActionBox": "valuewalk.continuous.box_actions",
    "make_env": "valuewalk.continuous.environments",
    "successor_set": "valuewalk.continuous.successors",
    "BASELINES": "valuewalk.continuous.imitation",
    "fit_baseline": "valuewalk.continuous.imitation",
    "fit_reward_gp": "valuewalk.continuous.reward_gp",
    "reward_gp_from_posterior": "valuewalk.continuous.reward_gp",
}

__all__ = ["sample", *_API]


def sample(data, action_space, config, chains=None, sampler=None, checkpoint_path=None,
           successors=None):
    """Continuous ValueWalk: the :class:`~valuewalk.core.posterior.Posterior` of the Q-model
    ``config`` on ``data`` (:class:`Transitions`), its ``run`` the Q-model and parameters the
    apprentice acts with; ``action_space`` the number of Discrete actions or an
    :class:`ActionBox`; ``chains`` (None: ``ChainConfig()``) and ``sampler`` (a kernel config:
    NUTS, the default, MAMS or MCLMC). The InferenceData's contents are those of
    :func:`valuewalk.continuous.valuewalk.sample_continuous`."""
    from valuewalk.continuous.valuewalk import sample_continuous
    from valuewalk.core.driver import ChainConfig
    from valuewalk.core.kernels.nuts import NUTSConfig
    from valuewalk.core.posterior import Posterior

    inference_data, run = sample_continuous(
        data, action_space, config, chains or ChainConfig(), sampler or NUTSConfig(),
        checkpoint_path=checkpoint_path, successors=successors)
    return Posterior(inference_data, run)


__getattr__, __dir__ = lazy_names(__name__, _API, __all__)
