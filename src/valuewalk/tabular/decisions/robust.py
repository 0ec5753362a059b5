r"""Acting under the posterior's uncertainty: the BROIL apprentice.

A quantile of each state's reward is not a risk measure of a policy's return. BROIL (Brown,
Niekum and Petrik, *Bayesian Robust Optimization for Imitation Learning*, NeurIPS 2020) picks
the policy that maximises

.. math::

    \lambda\, \mathbb E_R[\rho(\pi, R)] + (1 - \lambda)\, \mathrm{CVaR}_\alpha[\rho(\pi, R)]

over the posterior's reward draws :math:`R_d` (equal weights),
:math:`\rho(\pi, R) = \sum_{s,a} u(s, a) R(s, a)` the return from the start distribution,
:math:`u` the policy's discounted occupancy. In a finite MDP this is one linear programme over
occupancy measures (Rockafellar and Uryasev's CVaR form, a variable :math:`\sigma` and one
slack :math:`z_d` per draw):

.. math::

    \max_{u, \sigma, z}\ & \lambda \frac1D \sum_d r_d^\top u
        + (1 - \lambda) \Big(\sigma - \frac{1}{D (1 - \alpha)} \sum_d z_d\Big) \\
    \text{s.t.}\ & z_d \ge \sigma - r_d^\top u, \quad z_d \ge 0, \quad u \ge 0, \\
    & \sum_a u(s, a) - \sum_{s', a'} c(s') P(s \mid s', a')\, u(s', a') = p_0(s)
      \quad \text{for every } s,

with :math:`c = \gamma (1 - \text{terminal})`; SciPy's HiGHS solves it. The policy is
:math:`\pi(a \mid s) = u(s, a) / \sum_a u(s, a)` (uniform where a state is never reached).
:math:`\alpha` is the CVaR level (0.95: the mean of the worst 5% of the draws' returns);
:math:`\lambda = 1` is the posterior-mean-reward policy, :math:`\lambda = 0` the most robust
one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from valuewalk.core.errors import InputError
from valuewalk.tabular.mdp import TabularMDP, state_action_reward

__all__ = ["RobustPolicy", "occupancy", "solve_flow", "ITERATIVE_FROM_STATES", "returns_of",
           "cvar", "evaluate", "broil_policy"]


class RobustPolicy(NamedTuple):
    """``policy [S, A]`` (stochastic), and under the posterior draws its ``expected_return``
    and ``cvar`` (at the programme's alpha)."""

    policy: np.ndarray
    expected_return: float
    cvar: float


def _flow_matrix(mdp: TabularMDP) -> scipy.sparse.csr_matrix:
    """``[S, S * A]`` (sparse, from the successor lists): ``sum_a u(s, a) - sum_{s', a'} c(s')
    P(s | s', a') u(s', a')``."""
    num_states, num_actions = mdp.num_states, mdp.num_actions
    columns = np.arange(num_states * num_actions)
    outflow = scipy.sparse.csr_matrix((np.ones(columns.size), (columns // num_actions, columns)),
                                      shape=(num_states, columns.size))
    indices, probabilities = mdp.successors
    weights = probabilities * mdp.continuation[:, None, None]
    inflow = scipy.sparse.csr_matrix(
        (weights.ravel(), (indices.ravel(), np.repeat(columns, indices.shape[2]))),
        shape=(num_states, columns.size))
    return (outflow - inflow).tocsr()


def occupancy(mdp: TabularMDP, policy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """``[S, A]`` discounted occupancy of the stochastic ``policy [S, A]`` from ``start
    [S]`` (a sparse solve of ``(I - P_pi^T C) d = start``)."""
    # u = d[:, None] * policy meets the flow constraints: (flow diag(policy) K) d = start, K the
    # [S * A, S] map from a pair to its state
    flow = _flow_matrix(mdp)
    per_state = flow.multiply(np.asarray(policy).ravel()[None]) @ scipy.sparse.kron(
        scipy.sparse.identity(mdp.num_states), np.ones((mdp.num_actions, 1)))
    visits = solve_flow(per_state, np.asarray(start, np.float64))
    return np.asarray(visits)[:, None] * policy


# from this many states the occupancy is solved by GMRES: a sparse LU of a random MDP's
# flow matrix fills in (24M non-zeros at 10,000 states), an iteration costs its S K entries
ITERATIVE_FROM_STATES = 5000


def solve_flow(matrix, right_hand_side: np.ndarray) -> np.ndarray:
    """``x`` with ``matrix x = right_hand_side`` for a sparse ``[S, S]`` flow matrix ``I - (c
    P_pi)^T``: a direct sparse solve below :data:`ITERATIVE_FROM_STATES` states; above, GMRES
    to a relative residual of 1e-12, taken where its residual is within 1e-9 of the right-hand
    side's norm, the direct solve otherwise."""
    if matrix.shape[0] < ITERATIVE_FROM_STATES:
        return scipy.sparse.linalg.spsolve(matrix.tocsc(), right_hand_side)
    matrix = matrix.tocsr()
    # GMRES: BiCGSTAB broke down on a one-hot start at 10,000 states
    solution, info = scipy.sparse.linalg.gmres(matrix, right_hand_side, rtol=1e-12, atol=0.0,
                                               restart=100, maxiter=100)
    scale = max(float(np.linalg.norm(right_hand_side)), 1e-300)
    if info == 0 and np.all(np.isfinite(solution)) and \
            np.linalg.norm(matrix @ solution - right_hand_side) <= 1e-9 * scale:
        return solution
    return scipy.sparse.linalg.spsolve(matrix.tocsc(), right_hand_side)


def returns_of(mdp: TabularMDP, policy: np.ndarray, rewards: np.ndarray,
               start: np.ndarray) -> np.ndarray:
    """``[D]`` returns of ``policy [S, A]`` under reward draws ``[D, S]`` or ``[D, S, A]``."""
    u = occupancy(mdp, policy, start)
    per_action = np.stack([state_action_reward(mdp, r) for r in np.asarray(rewards)])
    return np.einsum("dsa,sa->d", per_action, u)


def cvar(values: np.ndarray, alpha: float) -> float:
    """The mean of the worst ``1 - alpha`` share of ``values`` (equal weights; the
    Rockafellar-Uryasev value, so fractional draws count in part)."""
    values = np.sort(np.asarray(values, dtype=np.float64))
    tail = (1.0 - alpha) * len(values)
    whole = int(np.floor(tail))
    total = values[:whole].sum() + (tail - whole) * (values[whole] if whole < len(values) else 0)
    return float(total / tail)


def evaluate(mdp: TabularMDP, policy: np.ndarray, rewards: np.ndarray, start: np.ndarray,
             cvar_alpha: float = 0.95) -> RobustPolicy:
    """``policy [S, A]`` with its mean return and CVaR over reward draws ``[D, S]`` or
    ``[D, S, A]`` from ``start [S]``."""
    values = returns_of(mdp, policy, rewards, start)
    return RobustPolicy(policy, float(values.mean()), cvar(values, cvar_alpha))


def broil_policy(mdp: TabularMDP, rewards: np.ndarray, start: np.ndarray,
                 risk_weight: float = 0.5, cvar_alpha: float = 0.95) -> RobustPolicy:
    """The BROIL policy of the module docstring for reward draws ``[D, S]`` or ``[D, S, A]``,
    start distribution ``start [S]``, ``risk_weight`` lambda in [0, 1] and CVaR level
    ``cvar_alpha`` in [0, 1)."""
    from scipy.optimize import linprog

    if not 0.0 <= risk_weight <= 1.0:
        raise InputError(f"risk_weight must lie in [0, 1], got {risk_weight}",
                         field="risk_weight")
    if not 0.0 <= cvar_alpha < 1.0:
        raise InputError(f"cvar_alpha must lie in [0, 1), got {cvar_alpha}", field="cvar_alpha")
    start = np.asarray(start, dtype=np.float64)
    if start.shape != (mdp.num_states,) or np.any(start < 0) or abs(start.sum() - 1) > 1e-9:
        raise InputError("the start distribution must be [S] non-negative and sum to one")
    draws = np.stack([state_action_reward(mdp, r).ravel() for r in np.asarray(rewards)])
    num_draws, width = draws.shape
    # variables: u [S * A], sigma, z [D]; linprog minimises
    objective = np.concatenate([-risk_weight * draws.mean(axis=0), [-(1 - risk_weight)],
                                np.full(num_draws, (1 - risk_weight) / ((1 - cvar_alpha)
                                                                        * num_draws))])
    # sigma - r_d^T u - z_d <= 0
    upper = scipy.sparse.hstack([scipy.sparse.csr_matrix(-draws), np.ones((num_draws, 1)),
                                 -scipy.sparse.identity(num_draws)]).tocsr()
    equality = scipy.sparse.hstack([_flow_matrix(mdp), scipy.sparse.csr_matrix(
        (mdp.num_states, 1 + num_draws))]).tocsr()
    bounds = [(0, None)] * width + [(None, None)] + [(0, None)] * num_draws
    # HiGHS's interior point, with its crossover to a vertex: the same optimum as its simplex,
    # several times faster on the navigation task's grid programme
    solved = linprog(objective, A_ub=upper, b_ub=np.zeros(num_draws), A_eq=equality,
                     b_eq=start, bounds=bounds, method="highs-ipm")
    if not solved.success:  # pragma: no cover - the programme is feasible and bounded
        raise RuntimeError(f"the BROIL linear programme failed: {solved.message}")
    u = solved.x[:width].reshape(mdp.num_states, mdp.num_actions)
    visits = u.sum(axis=1, keepdims=True)
    policy = np.where(visits > 1e-12, u / np.maximum(visits, 1e-300), 1.0 / mdp.num_actions)
    return evaluate(mdp, policy, rewards, start, cvar_alpha)
