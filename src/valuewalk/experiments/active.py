"""A simulated active-learning loop on a tabular MDP with a known true reward.

Each round: rank the states by an acquisition (:func:`valuewalk.tabular.decisions.active.rank`),
ask the
simulated expert at the best one (an action from ``softmax(alpha Q*_true(s, .))``, and its next
state from the dynamics; with ``trajectory_length`` H, an H-step demonstration from that start),
add the answer to the demonstrations, and sample the new posterior. Round 0 runs its own
tuning warmup. With ``warm_start`` (the default) every round after it starts from the previous
round's chains (their last values) and tuned step size, with the mass matrix of the previous
round's draws in this round's whitened coordinates, and its warmup is ``WARM_WARMUP``
iterations that re-tune the step size by dual averaging
(:func:`valuewalk.tabular.inference.valuewalk.sampling.sample_warm`); without it every round
runs its own tuning warmup. Each round is an exact run on its own data either way, drawn on to
the convergence rule (what the warm start saves, and whether its rounds converged:
``benchmarks/RESULTS.md``, "active rounds paper"). ``Q*`` of the draws is computed once a
round, for the regret and the ranking alike, and the rounds share their programs (the
likelihood's rows padded to what the last round needs): a warm loop compiles in rounds 0 and
1 only.

What each round records (:class:`ActiveConfig`, :func:`run_active`):

* ``regret_mean_reward``: ``V*_true(s0) - V^pi_true(s0)`` of the apprentice that acts optimally
  for the posterior-mean reward. With known dynamics the expected return under the posterior is
  linear in the reward, so this policy is also the posterior's Bayes-optimal policy.
* ``regret_mean_q``: the same for the greedy policy of the posterior mean of ``Q*_R``.
* ``regret_uniform_start``: the mean-reward apprentice's regret averaged over the non-terminal
  start states (what a query teaches away from ``start_state`` shows here).
* ``reward_variance``: the sum over states of the posterior variance of the reward.
* ``max_rhat``, ``min_ess``, ``converged`` (R-hat at most 1.01 and ESS at least
  ``ROUND_ESS``) of the round's posterior, and its ``seconds`` (posterior and acquisition).
* Where the posterior's seconds went: ``warmup_seconds`` (the warmup, with the compilation of
  a round that compiles), ``draw_seconds`` (the draws after it, on to the rule), ``draws``
  (a chain's draws) and ``leapfrog_steps`` (the sampler's integration steps a draw, the mean
  over the chains; NaN for a sampler that records none).

Each round's chains (``ACTIVE_CHAINS``: 4 chains, 300 warmup iterations, at least 300 draws)
draw on until the rewards converge by that rule or ``ROUND_MINUTES`` have passed, so a round
that stops short of the rule is reported as not converged. The rounds' samplers are compiled
once per shape, not once per round: the demonstrations and the whitening enter them as
arguments (:class:`valuewalk.tabular.inference.valuewalk.target.ValueWalkModel`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.options import option
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.decisions.active import ACQUISITIONS, rank
from valuewalk.tabular.mdp import TabularMDP, boltzmann_policy, optimal_q_values, policy_q_values

__all__ = ["ActiveConfig", "ACTIVE_CHAINS", "ROUND_ESS", "WARM_WARMUP", "PAPER_VARIANT",
           "VARIANTS", "EIG_STARTS", "answer", "apprentice_regret", "run_active"]

ROUND_ESS = 200.0
ROUND_MINUTES = 5.0
WARM_WARMUP = 50  # a warm round's warmup iterations, from the previous round's parameters
ACTIVE_CHAINS = ChainConfig(num_chains=4, num_warmup=300, num_samples=300, progress=False,
                            target_ess=ROUND_ESS, max_minutes=ROUND_MINUTES)


# the ValueWalkConfig options of the paper's variant (also benchmarks/scaling.py's "paper" rows)
PAPER_VARIANT = {"policy": "soft", "policy_temperature": 10.0, "jacobian": False}
VARIANTS = ("exact", "paper")
# where the optimal-action EIG's weights (the mean-reward apprentice's visits) start: the loop's
# start state (the regret regret_mean_reward measures) or uniform (regret_uniform_start's)
EIG_STARTS = ("state", "uniform")


@dataclass(frozen=True)
class ActiveConfig:
    """One simulated loop.

    Attributes
    ----------
    acquisition : one of :data:`~valuewalk.tabular.decisions.active.ACQUISITIONS`.
    rounds : queries asked.
    rationality : alpha of the simulated expert and of the model.
    initial_pairs : demonstration pairs before the first query (from the start state).
    trajectory_length : None (one action per query) or H (an H-step demonstration).
    start_state : where the apprentice's return (and the initial demonstrations) start.
    chains : the chains of each round's posterior (round 0's warmup; warm rounds take
        ``WARM_WARMUP`` iterations from the previous round's parameters instead).
    warm_start : rounds after the first start from the previous round's chains and tuned
        parameters (module docstring; the default); False: every round a fresh run with its
        own tuning warmup.
    variant : each round's posterior: ``exact`` (the hard policy with the Jacobian, the
        exact reward posterior) or ``paper`` (:data:`PAPER_VARIANT`: the softmax policy at
        inverse temperature 10 without the Jacobian, the paper's cheaper approximation).
    eig_start : the start distribution of the visits that weight ``optimal-action-eig``'s
        target states (:data:`EIG_STARTS`): ``state`` (``start_state``, the regret
        ``regret_mean_reward`` measures) or ``uniform`` (every non-terminal state alike, the
        regret ``regret_uniform_start`` measures). Other acquisitions ignore it.
    seed : of the answers, the initial demonstrations and the chains.
    """

    acquisition: str = option("reward-eig", "acquisition function", choices=ACQUISITIONS)
    rounds: int = option(10, "queries to ask")
    rationality: float = option(1.0, "alpha of the simulated expert and of the model")
    initial_pairs: int = option(5, "demonstration pairs before the first query")
    trajectory_length: int | None = option(
        None, "ask for an H-step demonstration from the chosen start instead of one action")
    start_state: int = option(0, "start state of the apprentice's return")
    chains: ChainConfig = field(default=ACTIVE_CHAINS)
    warm_start: bool = option(True, "give every round its own tuning warmup, instead of "
                              "starting each round after the first from the previous round's "
                              "chains and step size with the mass matrix of its draws "
                              "(benchmarks/RESULTS.md, \"active rounds paper\")")
    variant: str = option("exact", "each round's posterior: exact (hard policy, Jacobian) or "
                          "the paper's approximation (softmax policy at temperature 10, no "
                          "Jacobian)", choices=VARIANTS)
    eig_start: str = option("state", "where the visits that weight optimal-action-eig's targets "
                            "start: state (--start-state) or uniform (every non-terminal "
                            "state)", choices=EIG_STARTS)
    seed: int = option(0, "random seed")

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got "
                             f"{self.variant!r}", field="variant")
        if self.eig_start not in EIG_STARTS:
            raise InputError(f"eig_start must be one of {', '.join(EIG_STARTS)}, got "
                             f"{self.eig_start!r}", field="eig_start")
        if self.acquisition not in ACQUISITIONS:
            raise InputError(f"acquisition must be one of {', '.join(ACQUISITIONS)}, got "
                             f"{self.acquisition!r}", field="acquisition")
        for name in ("rounds", "initial_pairs"):
            if getattr(self, name) < 1:
                raise InputError(f"{name} must be at least 1, got {getattr(self, name)}",
                                 field=name)


def answer(mdp: TabularMDP, true_q: np.ndarray, rationality: float, start: int, length: int,
           rng: np.random.Generator) -> Demonstrations:
    """The simulated expert's answer: ``length`` steps (1: one action) of the Boltzmann expert
    of ``true_q`` from ``start``, with their next states; a terminal state ends it."""
    policy = boltzmann_policy(true_q, rationality)
    states, actions, next_states, state = [], [], [], start
    for _ in range(length):
        action = int(rng.choice(mdp.num_actions, p=policy[state]))
        following = int(rng.choice(mdp.num_states, p=mdp.transitions[state, action]))
        states.append(state)
        actions.append(action)
        next_states.append(following)
        if mdp.terminal[state]:
            break
        state = following
    return Demonstrations(states, actions, next_states=next_states)


def apprentice_regret(mdp: TabularMDP, true_reward: np.ndarray, policy: np.ndarray,
                      start: int | None) -> float:
    """``V*_true(start) - V^policy_true(start)`` (0 for an optimal ``policy [S]``); for
    ``start`` None, its mean over the non-terminal states (a uniform start)."""
    optimal, best = optimal_q_values(mdp, true_reward)
    value = policy_q_values(mdp, true_reward, policy)
    states = np.arange(mdp.num_states)
    gaps = optimal[states, best] - value[states, policy]
    return float(gaps[start] if start is not None else gaps[~mdp.terminal].mean())


def _time_split(posterior) -> dict:
    """The round's ``warmup_seconds``, ``draw_seconds``, ``draws`` and ``leapfrog_steps``
    (module docstring), read from the posterior file's records."""
    attrs = posterior.posterior.attrs
    stats = getattr(posterior, "sample_stats", None)
    steps = (float(stats["n_steps"].mean()) if stats is not None and "n_steps" in stats
             else float("nan"))
    return {"warmup_seconds": float(attrs.get("warmup_time", float("nan"))),
            "draw_seconds": float(attrs.get("draw_time", float("nan"))),
            "draws": int(posterior.posterior.sizes["draw"]), "leapfrog_steps": steps}


def _joined(first: Demonstrations, second: Demonstrations) -> Demonstrations:
    return Demonstrations(np.r_[first.states, second.states], np.r_[first.actions,
                                                                     second.actions],
                          next_states=np.r_[first.next_states, second.next_states])


def run_active(mdp: TabularMDP, true_reward: np.ndarray, config: ActiveConfig,
               report: Callable[[str], None] | None = None):
    """The loop of the module docstring; a DataFrame with one row per round (round 0: the
    initial demonstrations, before any query)."""
    import pandas as pd

    from valuewalk.core.diagnostics import diagnose
    from valuewalk.tabular.decisions.active import posterior_q_draws
    from valuewalk.tabular.inference.valuewalk import ValueWalkConfig
    from valuewalk.tabular.inference.valuewalk.sampling import sample_warm
    from valuewalk.tabular.model import ModelConfig

    rng = np.random.default_rng(config.seed)
    true_q, _ = optimal_q_values(mdp, true_reward)
    demos = answer(mdp, true_q, config.rationality, config.start_state, config.initial_pairs,
                   rng)
    chains = dataclasses.replace(config.chains, seed=config.seed)
    warm_chains = dataclasses.replace(chains, num_warmup=WARM_WARMUP)
    model = ModelConfig(rationality=config.rationality)
    # every round's likelihood reads as many rows as the last round's can need: one shape
    most_pairs = config.initial_pairs + config.rounds * (config.trajectory_length or 1)
    valuewalk = ValueWalkConfig(likelihood_rows=min(most_pairs, mdp.num_states),
                                **(PAPER_VARIANT if config.variant == "paper" else {}))
    rows, queried, warm = [], None, None
    for round_index in range(config.rounds + 1):
        start = time.perf_counter()
        if queried is not None:
            demos = _joined(demos, answer(mdp, true_q, config.rationality, queried,
                                          config.trajectory_length or 1, rng))
        posterior, ended = sample_warm(mdp, demos, model, valuewalk,
                                       chains if warm is None else warm_chains, warm_start=warm)
        warm = ended if config.warm_start else None
        rewards = posterior.posterior["reward"].values.reshape((-1, mdp.num_states))
        mean_policy = optimal_q_values(mdp, rewards.mean(axis=0))[1]
        q_draws = posterior_q_draws(mdp, posterior)  # once a round: the regret and the rank
        mean_q = q_draws.mean(0)
        diagnosis = diagnose(posterior, target_ess=ROUND_ESS)
        row = {"round": round_index, "variant": config.variant, "pairs": len(demos),
               "queried_state": -1 if queried is None else queried,
               "regret_mean_reward": apprentice_regret(mdp, true_reward, mean_policy,
                                                       config.start_state),
               "regret_mean_q": apprentice_regret(mdp, true_reward, mean_q.argmax(axis=1),
                                                  config.start_state),
               "regret_uniform_start": apprentice_regret(mdp, true_reward, mean_policy, None),
               "reward_variance": float(rewards.var(axis=0).sum()),
               "max_rhat": diagnosis.max_rhat, "min_ess": diagnosis.min_ess,
               "converged": diagnosis.converged, **_time_split(posterior)}
        if round_index < config.rounds:
            table = rank(mdp, posterior, config.acquisition, config.trajectory_length,
                         config.rationality, seed=config.seed + round_index,
                         start_state=(config.start_state if config.eig_start == "state"
                                      else None), q_draws=q_draws)
            queried = int(table["state"].iloc[0])
        row["seconds"] = time.perf_counter() - start
        rows.append(row)
        if report is not None:
            report(f"round {round_index}: {row['pairs']} pairs, regret "
                   f"{row['regret_mean_reward']:.3f} (mean reward) / "
                   f"{row['regret_mean_q']:.3f} (mean Q), reward variance "
                   f"{row['reward_variance']:.2f}, R-hat {row['max_rhat']:.3f}, ESS "
                   f"{row['min_ess']:.0f}" + ("" if row["converged"] else " NOT CONVERGED")
                   + f"; {row['seconds']:.1f} s (warmup {row['warmup_seconds']:.1f} s, "
                   f"{row['draws']} draws a chain in {row['draw_seconds']:.1f} s, "
                   f"{row['leapfrog_steps']:.0f} leapfrog steps a draw)"
                   + (f"; next query: state {queried}" if round_index < config.rounds else ""))
    return pd.DataFrame(rows)
