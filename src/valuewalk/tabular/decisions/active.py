r"""Where to ask the expert next: acquisition functions from posterior draws.

Each function scores candidate queries from ``q_draws [D, S, A]`` (``Q*_R`` of ``D`` posterior
reward draws; :func:`posterior_q_draws` makes them from a posterior file) under the model's
Boltzmann expert, :math:`\pi_d(a \mid s) = \operatorname{softmax}(\alpha Q_d(s, \cdot))[a]`.
Higher is a better query.
Every score comes with a Monte Carlo standard error from ``num_batches`` batches of the draws
(the spread of the batch estimates over ``sqrt(num_batches)``), so that two states whose scores
differ by less than their errors are not told apart.

Single-state queries (the expert answers with one action at ``s``):

* **Reward-EIG** (:func:`reward_eig`), the mutual information between the answer and the
  reward,
  :math:`I(a; R \mid s) = H[\bar\pi(\cdot \mid s)] - \frac1D \sum_d H[\pi_d(\cdot \mid s)]`
  with :math:`\bar\pi = \frac1D \sum_d \pi_d` (BALD's form). The
  plug-in estimator is consistent; with ``D`` draws its bias is of order :math:`(A - 1) / (2 D)`
  nats, downward (the entropy of an average of ``D`` distributions is underestimated).
* **Optimal-action EIG** (:func:`optimal_action_eig`), a regret-targeted score in the spirit
  of PAC-EIG: the information the answer at ``s`` carries about the optimal action at each
  state ``t``, weighted by :math:`w_t`, the visits of ``t`` given to it (:func:`rank` gives
  the discounted visits of the mean-reward apprentice, the policy whose regret the active loop
  reports, from the loop's start state, or from a uniform start),
  :math:`\sum_t w_t I(a_s; a^*_t)` with :math:`I(a_s; a^*_t) = H[p(a_s)] - \sum_k p(a^*_t = k)
  H[p(a_s \mid a^*_t = k)]` and :math:`p(a_s \mid a^*_t = k)` the mean of
  :math:`\pi_d(\cdot \mid s)` over the draws whose greedy action at :math:`t` is :math:`k`.
  Regret arises where the apprentice's action is wrong at
  states it visits, so this spends queries on what changes its policy there. Above
  :data:`MAX_TARGETS` visited states the sum runs over the most visited ones (a truncated sum,
  its share of the visits said by ``valuewalk query``). (An estimator, not
  the paper's PAC-EIG: the grouping by ``a*_t`` is exact for the posterior's draws, and its
  bias, like Reward-EIG's, shrinks as ``1 / D``.)
* Baselines: **action entropy** (:func:`action_entropy`, uncertainty sampling,
  :math:`H[\bar\pi(\cdot \mid s)]`), **reward variance** (:func:`reward_variance`,
  :math:`\operatorname{Var}_d R_d(s)`, summed over
  actions for state-action rewards) and **random** (:func:`random_scores`).

Trajectory queries (the expert demonstrates ``H`` steps from a chosen start):

* :func:`trajectory_eig`: :math:`I(\tau; R \mid s_0)` by nested Monte Carlo,
  :math:`\frac1N \sum_i [\log p(\tau_i \mid R_i) - \log \frac1M \sum_{j \ne i} p(\tau_i \mid R_j)]`
  with :math:`\tau_i` simulated
  from draw ``i``'s expert and the MDP's dynamics (which cancel in the ratio), ``M`` inner draws
  other than ``i``. The log of an average is biased low, so the estimate is biased **high**, by
  about :math:`\operatorname{Var}_j[p(\tau \mid R_j)] / (2 M\, \mathbb E_j[p(\tau \mid R_j)]^2)`
  per trajectory, and is not bounded
  (draw ``i`` is left out of the inner sum, so one trajectory's term can exceed :math:`\log M`
  without limit). Beside it, :attr:`Scores.lower` is the prior-contrastive bound (Foster et
  al., AISTATS 2020), the same sum with draw ``i`` inside the inner average of ``M + 1``
  terms: biased **low**, and at most :math:`\log(M + 1)` for every trajectory. The exact value
  lies between the two in expectation; long trajectories need many inner draws to close the
  gap. ``tests/tabular/test_active.py`` measures both against an exact enumeration.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp, softmax

from valuewalk.core.errors import InputError
from valuewalk.core.posterior import inference_data_of
from valuewalk.tabular.mdp import TabularMDP

__all__ = [
    "ACQUISITIONS", "Scores", "posterior_q_draws", "boltzmann_policies", "reward_eig",
    "optimal_action_eig", "action_entropy", "reward_variance", "random_scores",
    "trajectory_eig", "visitation", "posterior_rationality", "rank", "MAX_TARGETS",
    "target_states",
]


class Scores(NamedTuple):
    """``value [Q]`` the acquisition of each candidate query and ``error [Q]`` its Monte Carlo
    standard error (0 where the score is exact given the draws); ``lower [Q]`` a lower bound of
    the same quantity where the estimator has one (:func:`trajectory_eig`), else None."""

    value: np.ndarray
    error: np.ndarray
    lower: np.ndarray | None = None


def posterior_q_draws(mdp: TabularMDP, posterior, max_draws: int = 1000) -> np.ndarray:
    """``[D, S, A]``: ``Q*_R`` of up to ``max_draws`` reward draws of a posterior file, spread
    evenly over its chains and draws (the model's expert acts on ``Q*_R``)."""
    from valuewalk.tabular.likelihood import q_star_draws

    rewards = np.asarray(inference_data_of(posterior).posterior["reward"].values)
    if rewards.shape[2] != mdp.num_states:
        raise InputError(f"the posterior has rewards for {rewards.shape[2]} states, the MDP "
                         f"{mdp.num_states}")
    if rewards.ndim == 5:
        raise InputError("acquisition on state-action-state rewards is not supported")
    flat = rewards.reshape((-1,) + rewards.shape[2:])
    keep = np.unique(np.linspace(0, len(flat) - 1, min(max_draws, len(flat))).astype(int))
    starts = _greedy_starts(mdp, inference_data_of(posterior), flat[keep], keep)
    return q_star_draws(mdp, flat[keep][None], *(starts or (None, None)))[0]


def _greedy_starts(mdp: TabularMDP, posterior, rewards: np.ndarray, keep: np.ndarray,
                   batch: int = 64) -> tuple[np.ndarray, np.ndarray] | None:
    """``(policies, values)``, ``[1, D, S]`` each: each kept draw's sampled state values (a
    ValueWalk posterior's ``value``) and their greedy policy, where policy iteration for
    ``Q*_R`` starts; None (action 0 everywhere) where the posterior holds no values. The
    start saves iterations and does not change ``Q*_R``."""
    if "value" not in posterior.posterior or posterior.posterior["value"].ndim != 3:
        return None
    values = np.asarray(posterior.posterior["value"].values)
    values = values.reshape(-1, values.shape[-1])
    if values.shape[1] != mdp.num_states:
        return None
    indices, probabilities = mdp.successors
    starts = np.empty((len(keep), mdp.num_states), np.int32)
    for first in range(0, len(keep), batch):
        chosen = values[keep[first:first + batch]]  # [b, S]
        expected = np.einsum("sak,bsak->bsa", probabilities, chosen[:, indices])
        reward = rewards[first:first + batch]
        if reward.ndim == 2:  # state rewards: the same for every action
            reward = reward[:, :, None]
        starts[first:first + batch] = np.argmax(
            reward + mdp.continuation[None, :, None] * expected, axis=-1)
    return starts[None], values[keep][None]


def boltzmann_policies(q_draws: np.ndarray, rationality: float) -> np.ndarray:
    """``[D, S, A]`` the expert's action probabilities of each draw."""
    return softmax(rationality * np.asarray(q_draws), axis=-1)


def _entropy(p: np.ndarray, axis: int = -1) -> np.ndarray:
    return -np.sum(np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0), axis=axis)


def _batched(estimate, num_draws: int, num_batches: int) -> Scores:
    """``estimate(index)`` on all draws, and the standard error of its batch estimates."""
    full = estimate(np.arange(num_draws))
    if num_draws < 2 * num_batches:
        return Scores(full, np.full_like(full, np.nan))
    batches = np.stack([estimate(part) for part in np.array_split(np.arange(num_draws),
                                                                   num_batches)])
    return Scores(full, batches.std(axis=0, ddof=1) / np.sqrt(num_batches))


def reward_eig(policies: np.ndarray, num_batches: int = 10) -> Scores:
    """Reward-EIG of each state from ``policies [D, S, A]`` (module docstring)."""

    def estimate(index):
        p = policies[index]
        return _entropy(p.mean(axis=0)) - _entropy(p).mean(axis=0)

    return _batched(estimate, len(policies), num_batches)


def action_entropy(policies: np.ndarray, num_batches: int = 10) -> Scores:
    """The entropy of the posterior predictive action at each state (uncertainty sampling)."""
    return _batched(lambda index: _entropy(policies[index].mean(axis=0)), len(policies),
                    num_batches)


def reward_variance(rewards: np.ndarray, num_batches: int = 10) -> Scores:
    """``Var_d R_d(s)`` of reward draws ``[D, S]`` or ``[D, S, A]`` (summed over actions)."""
    rewards = np.asarray(rewards)

    def estimate(index):
        variance = rewards[index].var(axis=0)
        return variance if variance.ndim == 1 else variance.sum(axis=1)

    return _batched(estimate, len(rewards), num_batches)


def random_scores(num_states: int, seed: int = 0) -> Scores:
    """Uniform random scores: the random-query baseline."""
    return Scores(np.random.default_rng(seed).uniform(size=num_states), np.zeros(num_states))


def visitation(mdp: TabularMDP, policy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """``[S]`` discounted state occupancy of the deterministic ``policy [S]`` from the start
    distribution ``start [S]``, normalised to sum to one (a sparse solve on the successor
    lists, so it runs at any size)."""
    from valuewalk.tabular.decisions.robust import occupancy

    visits = occupancy(mdp, np.eye(mdp.num_actions)[np.asarray(policy)],
                       np.asarray(start, np.float64)).sum(axis=1)
    return visits / visits.sum()


MAX_TARGETS = 256  # optimal-action EIG: the most visited target states it sums over


def optimal_action_eig(policies: np.ndarray, q_draws: np.ndarray, weights: np.ndarray,
                       num_batches: int = 10, max_targets: int | None = MAX_TARGETS
                       ) -> Scores:
    """The optimal-action EIG of each queried state (module docstring): ``policies`` and
    ``q_draws`` ``[D, S, A]``, ``weights [S]`` over the target states (e.g.
    :func:`visitation` of the posterior-mean apprentice). The sum runs over the states of
    positive weight, or over the ``max_targets`` of largest weight where there are more (None:
    all): a truncated sum, whose share of the weight :func:`target_states` gives. A target
    costs one ``[A, D] x [D, S * A]`` product."""
    greedy = np.asarray(q_draws).argmax(axis=-1)  # [D, S]
    num_states, num_actions = policies.shape[1:]
    targets = target_states(weights, max_targets)
    weights = np.asarray(weights, np.float64)
    chunk = max(1, 2**22 // max(1, num_actions * num_states * num_actions))  # ~32 MB a block

    def estimate(index):
        p, best = policies[index], greedy[index]  # [d, S, A], [d, S]
        count = len(p)
        flat = p.reshape(count, -1)
        marginal = _entropy(p.mean(axis=0))  # [S]
        total = np.zeros(num_states)
        for start in range(0, len(targets), chunk):
            block = targets[start:start + chunk]
            # [d, T * K]: draw i's greedy action at target t is k
            members = (best[:, block, None] == np.arange(num_actions)).reshape(count, -1)
            sizes = members.sum(axis=0)  # [T * K]
            means = (members.T.astype(np.float64) @ flat) / np.maximum(sizes, 1)[:, None]
            entropies = _entropy(means.reshape(-1, num_states, num_actions))  # [T * K, S]
            conditional = ((sizes / count)[:, None] * entropies).reshape(
                len(block), num_actions, num_states).sum(axis=1)  # [T, S]
            total += weights[block] @ (marginal[None] - conditional)
        return total

    return _batched(estimate, len(policies), num_batches)


def target_states(weights: np.ndarray, max_targets: int | None = MAX_TARGETS) -> np.ndarray:
    """The target states :func:`optimal_action_eig` sums over: those of positive weight, the
    ``max_targets`` largest where there are more (ascending state order)."""
    weights = np.asarray(weights, np.float64)
    targets = np.flatnonzero(weights > 0)
    if max_targets is not None and len(targets) > max_targets:
        if max_targets < 1:
            raise InputError(f"max_targets must be at least 1, got {max_targets}",
                             field="max_targets")
        targets = np.sort(targets[np.argsort(-weights[targets], kind="stable")[:max_targets]])
    return targets


def _simulate(mdp: TabularMDP, policy: np.ndarray, start: int, length: int,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``(states, actions)`` of up to ``length`` steps of the stochastic ``policy [S, A]`` from
    ``start``, stopping after a terminal state's step."""
    states, actions, state = [], [], start
    for _ in range(length):
        action = rng.choice(policy.shape[1], p=policy[state])
        states.append(state)
        actions.append(action)
        if mdp.terminal[state]:
            break
        state = rng.choice(mdp.num_states, p=mdp.transitions[state, action])
    return np.array(states), np.array(actions)


def trajectory_eig(mdp: TabularMDP, policies: np.ndarray, starts: np.ndarray, length: int,
                   num_outer: int = 200, num_inner: int | None = None, seed: int = 0,
                   num_batches: int = 10) -> Scores:
    """The nested Monte Carlo EIG of a ``length``-step demonstration from each state of
    ``starts`` (module docstring): ``num_outer`` simulated trajectories, each scored against
    ``num_inner`` other draws (default: all the others). ``value``: the leave-one-out estimate
    (biased high, unbounded); ``lower``: the prior-contrastive bound on the same trajectories
    (biased low, at most ``log(num_inner + 1)``)."""
    if length < 1:
        raise InputError(f"trajectory length must be at least 1, got {length}")
    num_draws = len(policies)
    if num_draws < 2:
        raise InputError("trajectory EIG needs at least 2 posterior draws")
    rng = np.random.default_rng(seed)
    log_policies = np.log(np.maximum(policies, 1e-300))
    values, errors, lowers = [], [], []
    for start in np.atleast_1d(starts):
        terms, bounds = [], []
        for _ in range(num_outer):
            outer = rng.integers(num_draws)
            states, actions = _simulate(mdp, policies[outer], int(start), length, rng)
            log_p = log_policies[:, states, actions].sum(axis=1)  # [D]
            others = np.delete(np.arange(num_draws), outer)
            if num_inner is not None and num_inner < len(others):
                others = rng.choice(others, size=num_inner, replace=False)
            terms.append(log_p[outer] - (logsumexp(log_p[others]) - np.log(len(others))))
            with_outer = np.append(log_p[others], log_p[outer])
            bounds.append(log_p[outer] - (logsumexp(with_outer) - np.log(len(with_outer))))
        terms = np.array(terms)
        values.append(terms.mean())
        lowers.append(np.mean(bounds))
        parts = np.array([part.mean() for part in np.array_split(terms, num_batches)])
        errors.append(parts.std(ddof=1) / np.sqrt(num_batches))
    return Scores(np.array(values), np.array(errors), np.array(lowers))


ACQUISITIONS = ("reward-eig", "optimal-action-eig", "action-entropy", "reward-variance",
                "random")


def posterior_rationality(posterior) -> float:
    """The rationality alpha the posterior was sampled with (its recorded configuration)."""
    import json

    attrs = inference_data_of(posterior).posterior.attrs
    configuration = json.loads(attrs.get("configuration", "{}"))
    alpha = configuration.get("model", {}).get("rationality")
    if alpha is None:
        raise InputError("the posterior file records no model rationality; pass it")
    return float(alpha)


def rank(mdp: TabularMDP, posterior, acquisition: str = "reward-eig",
         trajectory_length: int | None = None, rationality: float | None = None,
         seed: int = 0, max_draws: int = 1000, start_state: int | None = None,
         q_draws: np.ndarray | None = None):
    """Every state as a query, ranked by ``acquisition`` (one of :data:`ACQUISITIONS`; with
    ``trajectory_length`` H, each state as the start of an H-step demonstration, scored by its
    trajectory EIG, ``reward-eig``, or at random, ``random``):
    a DataFrame with ``state``, ``value`` and ``error`` (Monte Carlo standard error), and for
    trajectory EIG ``lower`` (its prior-contrastive lower bound), best first.
    ``rationality`` defaults to the posterior's own. ``optimal-action-eig`` weights the target
    states by the discounted visits of the mean-reward apprentice (the policy optimal for the
    posterior-mean reward, whose regret the active loop reports) from ``start_state``, or from
    a uniform start over the non-terminal states (the active loop's ``regret_uniform_start``)
    where it is None. ``q_draws``: ``Q*_R`` of the draws
    where the caller has them (:func:`posterior_q_draws` of the same posterior and
    ``max_draws``); computed here otherwise."""
    import pandas as pd

    if acquisition not in ACQUISITIONS:
        raise InputError(f"acquisition must be one of {', '.join(ACQUISITIONS)}, got "
                         f"{acquisition!r}", field="acquisition")
    posterior = inference_data_of(posterior)
    alpha = posterior_rationality(posterior) if rationality is None else rationality
    states = np.arange(mdp.num_states)
    if acquisition in ("reward-variance", "random"):  # no Q* of the draws needed
        policies = None
    else:
        if q_draws is None:
            q_draws = posterior_q_draws(mdp, posterior, max_draws)
        policies = boltzmann_policies(q_draws, alpha)
    target_note = None
    if trajectory_length is not None and acquisition not in ("reward-eig", "random"):
        raise InputError("trajectory_length scores trajectories by their reward EIG or at "
                         "random; give acquisition reward-eig or random",
                         field=("trajectory_length", "acquisition"))
    if trajectory_length is not None and acquisition == "reward-eig":
        scores = trajectory_eig(mdp, policies, states, trajectory_length, seed=seed)
    elif acquisition == "reward-eig":
        scores = reward_eig(policies)
    elif acquisition == "optimal-action-eig":
        from valuewalk.tabular.mdp import optimal_q_values

        rewards = posterior.posterior["reward"].values
        mean_reward = rewards.reshape((-1,) + rewards.shape[2:]).mean(axis=0)
        apprentice = optimal_q_values(mdp, mean_reward)[1]
        start = ((~mdp.terminal) / max(1, np.count_nonzero(~mdp.terminal)) if start_state is None
                 else np.eye(mdp.num_states)[start_state])
        weights = visitation(mdp, apprentice, start)
        scores = optimal_action_eig(policies, q_draws, weights)
        targets = target_states(weights)
        target_note = (f"targets: the {len(targets)} states the mean-reward apprentice visits "
                       f"most, {weights[targets].sum():.1%} of its visits"
                       if len(targets) < np.count_nonzero(weights > 0) else None)
    elif acquisition == "action-entropy":
        scores = action_entropy(policies)
    elif acquisition == "reward-variance":
        rewards = posterior.posterior["reward"].values
        scores = reward_variance(rewards.reshape((-1,) + rewards.shape[2:]))
    else:
        scores = random_scores(mdp.num_states, seed)
    table = pd.DataFrame({"state": states, "value": scores.value, "error": scores.error,
                          **({} if scores.lower is None else {"lower": scores.lower})})
    table = table[~mdp.terminal]  # the expert's answer in a terminal state carries nothing
    table = table.sort_values("value", ascending=False, kind="stable").reset_index(drop=True)
    if acquisition == "optimal-action-eig" and target_note is not None:
        table.attrs["note"] = target_note  # the truncated sum, said by valuewalk query
    return table
