"""``log|det(I - diag(c) P_pi)|`` for a deterministic policy, by a sparse LU on the host.

The exact ValueWalk target needs this log determinant at every leapfrog point (see
:mod:`valuewalk.tabular.valuewalk`). For the hard greedy policy it is piecewise constant in the
chain variable, so only its *value* is needed, never its gradient, and the value depends on the
greedy policy ``pi [S]`` alone. That allows two things a dense ``slogdet`` in JAX cannot do:

* **sparse LU.** ``I - diag(c) P_pi`` has as many non-zeros per row as ``(s, pi(s))`` has
  successors (5 on the gridworlds), so SuperLU (SciPy) factorises it at a fraction of the dense
  cost once the state space is a few hundred states (figures in ``benchmarks/RESULTS.md``,
  section "determinant"). It runs on the host through ``jax.pure_callback``, one call for all
  vmapped chains.
* **low-rank updates.** Consecutive leapfrog points often differ in the greedy action of a
  few states only; each chain keeps a few recent factors and updates the closest by the matrix
  determinant lemma (:func:`policy_log_abs_det_fn`).

The densities stay pure functions of the position: the kept factors change the cost, never a
value. Below a few hundred states a dense LU in JAX is cheaper than SuperLU's fixed overhead.

The sampler uses it above 300 states where the MDP's band is too wide for the block-tridiagonal
elimination of :mod:`valuewalk.tabular.banded` (``determinant="auto"``, the default). With factors
kept between calls (``references_per_slot > 0``), the process's memory grew by about 1 MB per
factorisation inside a sampling run (576 and 2,304 states; several GB within minutes), although
the same calls outside the sampler do not grow it; without kept factors it stayed flat. The
cause is not found (issue 11), so the sampler keeps no factors (``REFERENCES_PER_SLOT = 0``: a fresh
factorisation at every point) and the low-rank updates are measured by
``benchmarks/determinant.py`` only.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from valuewalk.tabular.mdp import TabularMDP

DETERMINANTS = ("auto", "dense", "banded", "sparse")
MAX_UPDATE_RANK = 16
REFERENCES_PER_SLOT = 0  # kept factors leak memory inside the sampler (module docstring)


class PolicyRows:
    """The rows of ``I - diag(c) P_a`` for every state-action pair, merged and sorted.

    Row ``(s, a)`` holds ``count[s, a]`` entries from ``start[s, a]`` on in ``columns`` and
    ``values`` (the diagonal ``1`` and ``-c(s) P(s'|s, a)`` summed where ``s' = s``).
    """

    def __init__(self, mdp: TabularMDP):
        indices, probabilities = mdp.successors
        num_states, num_actions, _ = indices.shape
        states = np.broadcast_to(np.arange(num_states)[:, None, None], (num_states, num_actions, 1))
        columns = np.concatenate([states, indices], axis=-1)
        values = np.concatenate([
            np.ones(states.shape),
            -mdp.continuation[:, None, None] * probabilities], axis=-1)
        columns = np.where(values != 0, columns, states)  # padding merges into the diagonal
        rows = np.broadcast_to(np.arange(num_states * num_actions).reshape(
            num_states, num_actions, 1), columns.shape)
        keys, inverse = np.unique(rows.ravel().astype(np.int64) * num_states + columns.ravel(),
                                  return_inverse=True)
        self.columns = (keys % num_states).astype(np.int32)
        self.values = np.bincount(inverse, weights=values.ravel(), minlength=len(keys))
        count = np.bincount(keys // num_states, minlength=num_states * num_actions)
        self.count = count.reshape(num_states, num_actions)
        self.start = (np.cumsum(count) - count).reshape(num_states, num_actions)
        self.num_states, self.num_actions = num_states, num_actions

    def transposed_matrix(self, policy: np.ndarray) -> scipy.sparse.csc_matrix:
        """``(I - diag(c) P_policy)^T`` as CSC (row ``s`` of the matrix is column ``s``)."""
        states = np.arange(self.num_states)
        count = self.count[states, policy]
        pointers = np.concatenate([[0], np.cumsum(count)])
        positions = np.repeat(self.start[states, policy] - pointers[:-1], count) + np.arange(
            pointers[-1])
        return scipy.sparse.csc_matrix(
            (self.values[positions], self.columns[positions], pointers),
            shape=(self.num_states, self.num_states))


def sparse_factor(rows: PolicyRows, policy: np.ndarray) -> tuple[object, float]:
    """SuperLU factor of ``(I - diag(c) P_policy)^T`` and ``log|det|`` (``det M^T = det M``;
    L has a unit diagonal and the permutations have determinant +-1)."""
    factor = scipy.sparse.linalg.splu(rows.transposed_matrix(policy),
                                      permc_spec="MMD_AT_PLUS_A")
    return factor, float(np.sum(np.log(np.abs(factor.U.diagonal()))))


class DeterminantStatistics:
    """What a determinant function did (for benchmarks): ``factorizations`` (sparse LUs),
    ``updates`` (low-rank updates of a kept factor) and ``repeats`` (a kept policy again);
    with ``record = n``, ``policies`` keeps the last ``n`` batches it was called with (int
    [B, S] each)."""

    def __init__(self, record: int = 0) -> None:
        self.factorizations = 0
        self.updates = 0
        self.repeats = 0
        self.policies: deque[np.ndarray] | None = deque(maxlen=record) if record else None

    @property
    def calls(self) -> int:
        return self.factorizations + self.updates + self.repeats


class _Reference(NamedTuple):
    policy: np.ndarray
    factor: object
    log_det: float


def policy_log_abs_det_fn(
    mdp: TabularMDP, max_rank: int = MAX_UPDATE_RANK,
    references_per_slot: int = REFERENCES_PER_SLOT,
    statistics: DeterminantStatistics | None = None,
) -> Callable[[jax.Array], jax.Array]:
    """``policy int [S] -> log|det(I - diag(c) P_policy)|`` as a JAX function (any batch shape
    under ``vmap``; float64 scalar), evaluated on the host.

    Each slot of the batch (a vmapped chain) keeps up to ``references_per_slot`` sparse LU
    factors of recent policies. A policy that differs from the closest of them in ``k <=
    max_rank`` states ``D`` costs ``k`` triangular solves: by the matrix determinant lemma
    ``det M = det M_ref det(M[D, :] M_ref^-1 E_D)`` (``E_D`` the columns of the identity at
    ``D``; ``M - M_ref`` is non-zero in the rows ``D`` only, and ``M_ref[D, :] M_ref^-1 E_D =
    I``). Otherwise the policy is factorised afresh and replaces the least recently used
    reference. Every value comes from a fresh factor and one ``k x k`` determinant, so errors
    do not accumulate; the references change the cost, never the value (to rounding).

    It has no gradient (the policy is an integer array); callers wrap the value in
    ``stop_gradient`` where it sits in a differentiated density.
    """
    rows = PolicyRows(mdp)
    references: dict[tuple, list[_Reference]] = {}
    statistics = statistics if statistics is not None else DeterminantStatistics()

    def one(slot: tuple, policy: np.ndarray) -> float:
        kept = references.setdefault(slot, [])
        best, changed = None, None
        for index, reference in enumerate(kept):
            differ = np.flatnonzero(reference.policy != policy)
            if changed is None or len(differ) < len(changed):
                best, changed = index, differ
        if changed is not None and len(changed) <= max_rank:
            reference = kept.pop(best)
            kept.append(reference)  # most recently used last
            if len(changed) == 0:
                statistics.repeats += 1
                return reference.log_det
            statistics.updates += 1
            return reference.log_det + _update_log_det(rows, reference, policy, changed)
        statistics.factorizations += 1
        factor, log_det = sparse_factor(rows, policy)
        kept.append(_Reference(policy.copy(), factor, log_det))
        if len(kept) > references_per_slot:
            kept.pop(0)
        return log_det

    def host(policies):
        policies = np.asarray(policies, dtype=np.int32)
        flat = policies.reshape(-1, rows.num_states)
        if statistics.policies is not None:
            statistics.policies.append(flat.copy())
        values = [one((flat.shape[0], index), policy) for index, policy in enumerate(flat)]
        return np.array(values).reshape(policies.shape[:-1])

    def log_abs_det(policy: jax.Array) -> jax.Array:
        policy = jax.lax.stop_gradient(policy).astype(jnp.int32)
        result = jax.ShapeDtypeStruct(policy.shape[:-1], jnp.float64)
        return jax.pure_callback(host, result, policy, vmap_method="expand_dims")

    return log_abs_det


def _update_log_det(rows: PolicyRows, reference: _Reference, policy: np.ndarray,
                    changed: np.ndarray) -> float:
    """``log|det(M[D, :] M_ref^-1 E_D)|`` for the changed states ``D`` (see above)."""
    k = len(changed)
    unit = np.zeros((rows.num_states, k))
    unit[changed, np.arange(k)] = 1.0
    solved = reference.factor.solve(unit, trans="T")  # M_ref^-1 E_D: the factor is of M_ref^T
    count = rows.count[changed, policy[changed]]
    width = np.arange(rows.count.max())
    entries = np.minimum(rows.start[changed, policy[changed]][:, None] + width,
                         len(rows.values) - 1)  # [k, W]
    present = width < count[:, None]
    values = np.where(present, rows.values[entries], 0.0)
    small = np.einsum("kw,kwj->kj", values, solved[rows.columns[entries]])  # M[D, :] M_ref^-1 E_D
    return float(np.linalg.slogdet(small)[1])
