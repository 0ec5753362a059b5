"""The model every tabular method shares: reward type, Boltzmann rationality, reward prior.

``log p(R | D) = log p(R) + sum_n log softmax(rationality Q*_R(s_n, .))[a_n] + const``. ValueWalk,
PolicyWalk, PolicyWalk-HMC and AVRIL all read a :class:`ModelConfig`; their own options are
separate dataclasses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.checkpoints import digest
from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.priors import RewardLogPrior, make_prior

__all__ = [
    "RewardType", "REWARD_TYPES", "PRIORS", "ModelConfig", "log_prior_of", "demonstration_counts",
    "likelihood_rows", "boltzmann_log_likelihood", "boltzmann_log_likelihood_fn",
    "NUM_PRIOR_PROBES", "prior_probe_values",
    "fingerprint",
]

RewardType = Literal["state", "state-action", "state-action-state"]
REWARD_TYPES = ("state", "state-action", "state-action-state")
PRIORS = ("normal", "laplace")


@dataclass(frozen=True)
class ModelConfig:
    """What posterior every tabular method targets.

    Attributes
    ----------
    reward_type : ``"state"`` (rewards R [S]), ``"state-action"`` (R [S, A]) or
        ``"state-action-state"`` (R [S, A, S'] on the transitions' support; ValueWalk only).
    rationality : alpha > 0 of the Boltzmann expert, ``P[a|s] ∝ exp(alpha Q*(s, a))``. Default
        1, the same as :func:`~valuewalk.tabular.mdp.gridworld.boltzmann_demonstrations`, the
        ``gridworld`` command and the active loop; the posterior file records it
        (``posterior.attrs["rationality"]``). With demonstrations of your own, state it: nothing
        can infer it from the pairs alone (compare candidates with ``az.compare``, see the
        model-comparison page).
    prior, prior_mean, prior_std : independent ``normal`` or ``laplace`` prior per reward entry.
    """

    reward_type: RewardType = option(
        "state", "state-only rewards R[S] (ValueWalk's chain over V[S]), R[S,A] (chain over "
        "Q[S,A]) or R[S,A,S'] (chain over U = R + gamma V(s') on the transitions' support)",
        choices=REWARD_TYPES)
    rationality: float = option(
        1.0, "expert rationality alpha in P[a|s] ∝ exp(alpha Q*(s,a)); the same default as "
        "the demonstration generators and the gridworld; state it for your own data")
    prior: str = option("normal", "independent prior on every reward entry", choices=PRIORS)
    prior_mean: float = option(0.0, "prior mean")
    prior_std: float = option(10.0, "prior standard deviation")

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise InputError("reward type must be state, state-action or state-action-state, "
                             f"got {self.reward_type!r}")
        if not (math.isfinite(self.rationality) and self.rationality > 0):
            raise InputError(f"alpha must be positive and finite, got {self.rationality}")
        make_prior(self.prior, self.prior_mean, self.prior_std)  # validates

    def reward_shape(self, mdp: TabularMDP) -> tuple[int, ...]:
        """Shape of the reward the methods work with: ``(S,)``, ``(S, A)``, or for
        state-action-state rewards ``(E,)``, one entry per (s, a, s') with ``P(s'|s,a) > 0`` (in
        the order of :func:`valuewalk.tabular.mdp.bellman.support_entries`)."""
        if self.reward_type == "state":
            return (mdp.num_states,)
        if self.reward_type == "state-action":
            return (mdp.num_states, mdp.num_actions)
        return (mdp.num_nonzero,)


def log_prior_of(model: ModelConfig, log_prior: RewardLogPrior | None = None) -> RewardLogPrior:
    """The user's ``log_prior`` when given, else the configured one."""
    return log_prior or make_prior(model.prior, model.prior_mean, model.prior_std)


def demonstration_counts(mdp: TabularMDP, demos: Demonstrations) -> jax.Array:
    """``[S, A]`` counts of the demonstrated pairs outside terminal states."""
    counts = jnp.asarray(demos.counts(mdp.num_states, mdp.num_actions, mdp.terminal))
    if float(counts.sum()) == 0:
        raise InputError("no demonstration pair left outside terminal states")
    return counts


def likelihood_rows(counts: np.ndarray, at_least: int = 1) -> np.ndarray:
    """The rows of ``counts [S, A]`` the likelihood reads: the demonstrated states, padded to a
    power of two (at most ``S``, at least ``at_least``) by rows of zero counts, so that data
    with about as many demonstrated states have the same shapes, and share compiled programs
    (``at_least``: runs on growing data, an active loop's rounds, keep one shape)."""
    num_states = counts.shape[0]
    rows = np.flatnonzero(counts.sum(axis=1) > 0)
    padded = min(num_states, 1 << (max(len(rows), at_least) - 1).bit_length())
    return np.r_[rows, np.setdiff1d(np.arange(num_states), rows)[:padded - len(rows)]]


def boltzmann_log_likelihood(q_values: jax.Array, rows: jax.Array, counts: jax.Array,
                             rationality: float) -> jax.Array:
    """``sum_{s in rows, a} counts[s, a] log softmax(rationality Q(s, .))[a]``: the Boltzmann
    expert's log-likelihood of the demonstrations, a scalar.

    ``q_values [S, A]``; ``rows [K]`` the states read (:func:`likelihood_rows`); ``counts [K, A]``
    the demonstrations' counts at those rows."""
    return jnp.sum(counts * jax.nn.log_softmax(rationality * q_values[rows], axis=-1))


def boltzmann_log_likelihood_fn(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig):
    """``q_values [S, A] -> scalar``: ``sum_n log softmax(alpha Q(s_n, .))[a_n]``.

    Only the demonstrated states' rows enter (the others have zero counts): at 2,304 states and
    50 pairs, the softmax over all ``S x A`` Q-values cost most of the likelihood's time. Their
    number is padded to a power of two (at most ``S``) by rows of zero counts, so that data with
    about as many demonstrated states give programs of the same shapes
    (:func:`likelihood_rows`)."""
    counts = np.asarray(demonstration_counts(mdp, demos))
    rows = likelihood_rows(counts)
    counts = jnp.asarray(counts[rows])
    alpha = model.rationality

    def log_likelihood(q_values: jax.Array) -> jax.Array:
        return boltzmann_log_likelihood(q_values, rows, counts, alpha)

    return log_likelihood


NUM_PRIOR_PROBES = 8


def prior_probe_values(model: ModelConfig, mdp: TabularMDP,
                       log_prior: RewardLogPrior | None) -> np.ndarray:
    """The log prior at fixed probe rewards: a prior's identity for checkpoint keys.

    Two priors that agree at these probes (drawn around the configured prior's scale from a
    fixed seed) are taken for the same; any other user prior changes the key.
    """
    rng = np.random.default_rng(20240601)
    shape = model.reward_shape(mdp)
    probes = model.prior_mean + model.prior_std * rng.normal(size=(NUM_PRIOR_PROBES, *shape))
    prior = log_prior_of(model, log_prior)
    return np.array([float(prior(jnp.asarray(probe))) for probe in probes])


def fingerprint(mdp: TabularMDP, demos: Demonstrations, model: ModelConfig,
                log_prior: RewardLogPrior | None, *settings) -> str:
    """Digest of the MDP, the demonstrations, the model, the prior's values and ``settings``."""
    return digest(*mdp.successors, mdp.terminal, demos.states, demos.actions, mdp.discount,
                  model, prior_probe_values(model, mdp, log_prior), *settings)
