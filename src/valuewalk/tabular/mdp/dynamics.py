"""Transition probabilities that are not given: estimated from the demonstrations' triples
(``empirical``) or sampled with the rewards under a Dirichlet prior (``bayesian``).

Conventions (the paper's Appendix A, with the choices it leaves open made here):

* ``xi(s, a, s')`` counts the observed triples, ``xi(s, a) = sum_s' xi(s, a, s')``; pairs in
  terminal states and pairs without a recorded next state are not triples.
* The **support** of ``P(. | s, a)`` is every state (``all``) or the non-zeros of the MDP file's
  ``transitions`` (``mdp``). An observed triple outside the support is an input error.
* **Empirical**: ``P_hat(s'|s,a) = xi(s,a,s') / xi(s,a)`` on the pairs that occur in the data.
  The paper evaluates the prior on the rewards of those pairs only (the sub-vector of the reward
  and, for a Gaussian prior, the sub-matrix of its covariance; with the independent priors here
  that is the product over the observed pairs). The likelihood still needs the Q-values of the
  actions the expert did not take, and a pair that never occurs has no estimate of where it
  leads; left free, its Q-value would make the posterior improper. So a pair never observed
  (including every pair of a state never seen) is given a **filled row**, the mean of the
  Bayesian mode's prior (``P(.|s,a)`` uniform over its support), and its reward the same
  independent prior as the rest. This is *not* the paper's density on the observed sub-vector:
  the filled rows enter the greedy max and the softmax at the demonstrated states too (on the
  3x3 gridworld 17 of the 30 actions at demonstrated states are unobserved, the true optimal
  action uses a filled row at 3 of 8 states, and the MAP reward of state 1 is -2.4 with
  ``--support all``, -13.7 with ``--support mdp`` and -10.6 with the known dynamics). The
  posterior file marks the observed pairs (``observed_pairs``) and records
  ``filled_greedy_share``, the share of draws whose greedy policy takes an unobserved pair at
  some demonstrated state; where it is above zero the run warns and points to ``bayesian``,
  which treats those rows as unknown and samples them.
* **Bayesian**: ``P(.|s,a) ~ Dirichlet(C)`` on the support, independently per pair, and the
  chain moves over the values and ``P`` jointly
  (:mod:`valuewalk.tabular.inference.bayesian_dynamics`).
  ``P`` enters through a softmax with one pinned logit per pair (the additive log-ratio
  bijection), whose log Jacobian is ``sum_k log p_k``; with the Dirichlet density and the
  likelihood of the observed triples the ``P`` part of the log density is
  ``sum_k (C + xi(s, a, k)) log p_k``. Rows of terminal states are never used (no
  continuation) and are not sampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special

from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.mdp import MDPStructure, TabularMDP

__all__ = [
    "TRANSITION_MODES", "SUPPORTS", "DynamicsConfig", "as_structure", "support_mask",
    "observed_transitions", "empirical_mdp", "dirichlet_mean_mdp", "SimplexLayout",
    "simplex_layout", "transition_log_probabilities", "transition_log_density", "dynamics_record",
    "filled_greedy_share", "model_for",
]

TRANSITION_MODES = ("known", "empirical", "bayesian")
SUPPORTS = ("all", "mdp")


@dataclass(frozen=True)
class DynamicsConfig:
    """Where the transition probabilities come from.

    Attributes
    ----------
    transitions : ``known`` (the MDP file's), ``empirical`` (estimated from the demonstrations'
        triples) or ``bayesian`` (sampled jointly with the rewards).
    dirichlet_concentration : C of the symmetric Dirichlet prior on each ``P(.|s,a)``
        (``bayesian``).
    support : the states ``P(.|s,a)`` may put mass on: ``all`` or the non-zeros of the MDP
        file's ``transitions`` (``mdp``); also where the ``empirical`` mode's unobserved pairs
        are spread.
    """

    transitions: Literal["known", "empirical", "bayesian"] = option(
        "known", "transition probabilities: the MDP file's, estimated from the demonstrations' "
        "next states, or sampled jointly with the rewards under a Dirichlet prior",
        choices=TRANSITION_MODES)
    dirichlet_concentration: float = option(
        1.0, "concentration C of the Dirichlet(C, ..., C) prior on each P(.|s,a) "
        "(--transitions bayesian)")
    support: Literal["all", "mdp"] = option(
        "all", "support of each P(.|s,a): every state, or the non-zeros of the MDP file's "
        "transitions (--transitions empirical|bayesian)", choices=SUPPORTS)

    def __post_init__(self) -> None:
        if self.transitions not in TRANSITION_MODES:
            raise InputError(f"transitions must be known, empirical or bayesian, got "
                             f"{self.transitions!r}")
        if self.support not in SUPPORTS:
            raise InputError(f"support must be all or mdp, got {self.support!r}")
        concentration = self.dirichlet_concentration
        if not (isinstance(concentration, (int, float)) and math.isfinite(concentration)
                and concentration > 0):
            raise InputError(
                f"Dirichlet concentration must be positive and finite, got {concentration}")

    @property
    def is_known(self) -> bool:
        return self.transitions == "known"


def as_structure(mdp: TabularMDP | MDPStructure) -> MDPStructure:
    return MDPStructure.from_mdp(mdp) if isinstance(mdp, TabularMDP) else mdp


def support_mask(structure: MDPStructure, config: DynamicsConfig) -> np.ndarray:
    """``[S, A, S]`` bool: where each ``P(.|s,a)`` may put mass."""
    if config.support == "mdp":
        if structure.support is None:
            raise InputError("support mdp needs transition probabilities in the MDP file "
                             "(their non-zeros mark where each P(.|s,a) may put mass)",
                             field="support")
        return structure.support
    shape = (structure.num_states, structure.num_actions, structure.num_states)
    return np.ones(shape, dtype=bool)


def observed_transitions(structure: MDPStructure, demos: Demonstrations,
                         config: DynamicsConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(counts [S, A, S], support [S, A, S])`` of the observed triples, checked against the
    support."""
    counts = demos.transition_counts(structure.num_states, structure.num_actions,
                                     structure.terminal)
    if counts.sum() == 0:
        raise InputError("no observed transition: every pair lacks a next state or lies in a "
                         "terminal state")
    support = support_mask(structure, config)
    outside = (counts > 0) & ~support
    if outside.any():
        s, a, t = np.argwhere(outside)[0]
        raise InputError(f"observed transition ({s}, {a}) -> {t} lies outside the support "
                         "(the MDP file's transitions give it probability 0)")
    return counts, support


def _rows(weights: np.ndarray, structure: MDPStructure) -> TabularMDP:
    return TabularMDP(weights / weights.sum(axis=2, keepdims=True), structure.discount,
                      structure.terminal)


def empirical_mdp(structure: MDPStructure, counts: np.ndarray, support: np.ndarray) -> TabularMDP:
    """``P_hat`` on the observed pairs, uniform over the support elsewhere (module docstring)."""
    observed = counts.sum(axis=2, keepdims=True) > 0
    return _rows(np.where(observed, counts, support.astype(np.float64)), structure)


def dirichlet_mean_mdp(structure: MDPStructure, counts: np.ndarray, support: np.ndarray,
                       concentration: float) -> TabularMDP:
    """The Dirichlet posterior mean ``(C + xi(s,a,s')) / (C |support| + xi(s,a))``."""
    return _rows(support * (concentration + counts), structure)


class SimplexLayout(NamedTuple):
    """How a flat vector of free logits ``theta [F]`` becomes ``P [S, A, K]`` (module docstring).

    Attributes
    ----------
    successor_indices : int [S, A, K], the support of each pair, padded with state 0.
    valid : bool [S, A, K], False on padding.
    free : tuple of three int [F] arrays, the (s, a, k) of each free logit (every valid entry of
        a non-terminal pair but its pinned one).
    pinned : int [S, A], the entry whose logit is 0 (the one with the largest count).
    exponents : float [S, A, K], ``C + xi`` on valid entries of non-terminal pairs, else 0.
    center, scale : float [F], ``theta`` is whitened as ``logit = center + scale * theta`` with
        the Dirichlet posterior's log-ratio mean and sd (``digamma`` / ``trigamma`` of the
        Gamma representation), so that ``theta`` is about standard normal.
    fixed_probabilities : float [S, A, K], the rows of terminal states (uniform, never used).
    """

    successor_indices: np.ndarray
    valid: np.ndarray
    free: tuple[np.ndarray, np.ndarray, np.ndarray]
    pinned: np.ndarray
    exponents: np.ndarray
    center: np.ndarray
    scale: np.ndarray
    fixed_probabilities: np.ndarray

    @property
    def num_free(self) -> int:
        return int(self.free[0].shape[0])


def simplex_layout(structure: MDPStructure, counts: np.ndarray, support: np.ndarray,
                   concentration: float) -> SimplexLayout:
    width = int(support.sum(axis=2).max())
    order = np.argsort(~support, axis=2, kind="stable")[..., :width]
    valid = np.take_along_axis(support, order, axis=2)
    indices = np.where(valid, order, 0).astype(np.int32)
    sampled = valid & ~structure.terminal[:, None, None]
    beta = np.where(sampled, concentration + np.take_along_axis(counts, order, axis=2), 0.0)
    pinned = np.argmax(np.where(valid, beta + 1e-9 * np.arange(width)[::-1], -1.0), axis=2)
    is_pinned = np.arange(width)[None, None, :] == pinned[:, :, None]
    free = np.nonzero(sampled & ~is_pinned)
    pinned_beta = np.take_along_axis(beta, pinned[:, :, None], axis=2)[..., 0]
    beta_free, beta_ref = beta[free], pinned_beta[free[0], free[1]]
    center = scipy.special.digamma(beta_free) - scipy.special.digamma(beta_ref)
    scale = np.sqrt(scipy.special.polygamma(1, beta_free) + scipy.special.polygamma(1, beta_ref))
    fixed = valid / valid.sum(axis=2, keepdims=True)
    return SimplexLayout(indices, valid, tuple(np.asarray(f, np.int32) for f in free), pinned,
                         beta, center, scale, fixed)


def transition_log_probabilities(layout: SimplexLayout, theta: jax.Array) -> jax.Array:
    """``log P [S, A, K]`` from the whitened free logits ``theta [F]`` (``-inf`` on padding)."""
    logits = jnp.where(jnp.asarray(layout.valid), 0.0, -jnp.inf)
    logits = logits.at[layout.free].set(jnp.asarray(layout.center)
                                        + jnp.asarray(layout.scale) * theta)
    terminal_rows = jnp.asarray(layout.exponents.sum(axis=2, keepdims=True) == 0)
    fixed = jnp.log(jnp.asarray(layout.fixed_probabilities))
    return jnp.where(terminal_rows, fixed, jax.nn.log_softmax(logits, axis=-1))


def transition_log_density(layout: SimplexLayout, log_probabilities: jax.Array) -> jax.Array:
    """``sum (C + xi) log p`` over the sampled entries: Dirichlet prior, likelihood of the
    observed triples and the log Jacobian of the bijection, up to a constant."""
    exponents = jnp.asarray(layout.exponents)
    return jnp.sum(jnp.where(exponents > 0, exponents * log_probabilities, 0.0))


def dynamics_record(counts: np.ndarray, config: DynamicsConfig) -> tuple[dict, dict, dict]:
    """``(attrs, constant_data, constant_dims)`` that a posterior file of an unknown-dynamics run
    carries: the mode, the concentration, and ``observed_pairs [S, A]`` (triples per pair)."""
    attrs = {"transitions": config.transitions, "support": config.support,
             "observed_transitions": int(counts.sum())}
    if config.transitions == "bayesian":
        attrs["dirichlet_concentration"] = float(config.dirichlet_concentration)
    return (attrs, {"observed_pairs": counts.sum(axis=2).astype(np.int64)},
            {"observed_pairs": ["state", "action"]})


def filled_greedy_share(q_values: np.ndarray, counts: np.ndarray, demos: Demonstrations) -> float:
    """The share of draws ``q_values [N, S, A]`` whose greedy policy, at some demonstrated
    state, takes a pair with no observed triple (``counts [S, A, S]``), i.e. one whose row the
    ``empirical`` mode fills (module docstring)."""
    states = np.unique(demos.states)
    greedy = np.argmax(q_values[:, states], axis=-1)  # [N, demonstrated states]
    filled = counts.sum(axis=2)[states[None], greedy] == 0
    return float(np.mean(filled.any(axis=1)))


def model_for(mdp: TabularMDP | MDPStructure, demos: Demonstrations,
              config: DynamicsConfig) -> tuple[TabularMDP, np.ndarray | None]:
    """The MDP a known- or empirical-dynamics run plans in, and the observed triples (None for
    known dynamics)."""
    if config.is_known:
        if not isinstance(mdp, TabularMDP):
            raise InputError("transitions known needs transition probabilities in the MDP "
                             "file; use transitions empirical or bayesian when they are unknown",
                             field="transitions")
        return mdp, None
    if config.transitions == "bayesian":
        raise InputError("bayesian dynamics are sampled jointly by ValueWalk only "
                         "(valuewalk.tabular.inference.bayesian_dynamics)")
    structure = as_structure(mdp)
    counts, support = observed_transitions(structure, demos, config)
    return empirical_mdp(structure, counts, support), counts
