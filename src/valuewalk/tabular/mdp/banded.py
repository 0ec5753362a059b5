"""``log|det(I - diag(c) P_pi)|`` by block-tridiagonal elimination, in JAX.

Every policy's ``I - diag(c) P_pi`` has its non-zeros inside the *union pattern*: the diagonal
and every ``(s, s')`` with ``s'`` a successor slot of some ``(s, a)``. Ordered so that the
pattern has a small bandwidth ``b`` (reverse Cuthill-McKee, or the given order when that is
narrower), the matrix cut into ``b x b`` blocks is block tridiagonal, and

    log|det M| = sum_i log|det S_i|,   S_1 = M_11,   S_i = M_ii - M_i,i-1 S_i-1^-1 M_i-1,i

costs ``n_blocks`` small LUs, ``S b^2`` operations against ``S^3 / 3`` for a dense LU (a
``w x w`` gridworld has ``b = w``). No pivoting across blocks is needed: ``M`` is strictly
row diagonally dominant (``sum_s' c(s) P_pi(s, s') = c(s) < 1``), and so is every Schur
complement, so every ``S_i`` is non-singular (within a block, the LU pivots).

The function is a differentiable JAX function of the probabilities and the policy weights
(soft policies, the soft-determinant guide, Bayesian dynamics), vmaps over chains and needs no
host call. Its reverse rule is written out (:func:`block_tridiagonal_log_abs_det`: selected
inversion, ``M^-T`` on the block pattern) rather than left to reverse mode through the LUs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

__all__ = [
    "BlockLayout", "union_pattern", "block_layout", "block_matrix", "block_log_abs_det",
    "BlockFactor", "block_factor", "block_solve", "block_tridiagonal_log_abs_det",
]


class BlockLayout(NamedTuple):
    """Where each entry of ``I - diag(c) P_pi`` sits in the block-tridiagonal array
    ``[num_blocks, 3, block_size, block_size]`` (index 0: the block left of the diagonal,
    1: the diagonal block, 2: the block right of it), as flat indices.

    Attributes
    ----------
    slot_positions : int [S, A, K], the flat position of successor slot ``(s, a, k)``; absent
        slots (padding) point one past the array's end, a position that is dropped.
    diagonal_positions : int [num_blocks * block_size], the diagonal of the padded matrix
        (padding rows beyond ``S`` are the identity).
    order : int [S], the states in elimination order.
    """

    slot_positions: np.ndarray
    diagonal_positions: np.ndarray
    order: np.ndarray
    block_size: int
    num_blocks: int

    @property
    def num_states(self) -> int:
        return int(self.order.shape[0])


def _bandwidth(pattern: scipy.sparse.coo_matrix, rank: np.ndarray) -> int:
    return int(np.max(np.abs(rank[pattern.row] - rank[pattern.col]), initial=0))


def union_pattern(successor_indices: np.ndarray, present: np.ndarray) -> scipy.sparse.csr_matrix:
    """``[S, S]`` 0/1 matrix: the diagonal and every ``(s, s')`` with ``s'`` in a ``present``
    successor slot of some ``(s, a)`` (``successor_indices`` int [S, A, K], ``present`` bool
    [S, A, K]); where any policy's ``I - diag(c) P_pi`` can be non-zero."""
    indices = np.asarray(successor_indices)
    present = np.asarray(present, dtype=bool)
    num_states = indices.shape[0]
    rows = np.broadcast_to(np.arange(num_states)[:, None, None], indices.shape)
    pattern = scipy.sparse.coo_matrix(
        (np.ones(int(present.sum()) + num_states),
         (np.concatenate([rows[present], np.arange(num_states)]),
          np.concatenate([indices[present], np.arange(num_states)]))),
        shape=(num_states, num_states)).tocsr()
    pattern.data[:] = 1.0  # repeated entries were summed
    return pattern


def block_layout(successor_indices: np.ndarray, present: np.ndarray,
                 block_size: int | None = None) -> BlockLayout:
    """The block-tridiagonal layout for successor lists ``int [S, A, K]`` whose slots
    ``present`` (bool [S, A, K]) may carry probability (see the module docstring); the others
    must have probability zero. The block size is the union pattern's bandwidth in the better
    of the given order and reverse Cuthill-McKee (at least 1), or ``block_size`` where that is
    larger (fewer, larger blocks: measured slower on gridworlds, kept for tests)."""
    indices = np.asarray(successor_indices)
    present = np.asarray(present, dtype=bool)
    num_states = indices.shape[0]
    pattern = union_pattern(indices, present)
    pattern = (pattern + pattern.T).tocoo()
    natural = np.arange(num_states)
    order = scipy.sparse.csgraph.reverse_cuthill_mckee(pattern.tocsr(), symmetric_mode=True)
    rank = np.empty(num_states, dtype=np.int64)
    rank[order] = natural
    if _bandwidth(pattern, rank) >= _bandwidth(pattern, natural):
        order, rank = natural, natural.copy()
    block = max(_bandwidth(pattern, rank), 1, block_size or 0)
    num_blocks = -(-num_states // block)

    def position(row_rank, column_rank):
        block_row = row_rank // block
        offset = column_rank // block - block_row + 1  # 0, 1 or 2 within the bandwidth
        return ((block_row * 3 + offset) * block + row_rank % block) * block + column_rank % block

    slot_positions = position(np.broadcast_to(rank[:, None, None], indices.shape), rank[indices])
    slot_positions = np.where(present, slot_positions, num_blocks * 3 * block * block)
    padded = np.arange(num_blocks * block)
    return BlockLayout(slot_positions.astype(np.int64), position(padded, padded).astype(np.int64),
                       order.astype(np.int64), block, num_blocks)


def block_matrix(layout: BlockLayout, successor_probabilities: jax.Array,
                 continuation: jax.Array, weights: jax.Array) -> jax.Array:
    """``I - diag(c) P_pi`` in elimination order as ``blocks [n, 3, b, b]`` (see
    :func:`block_tridiagonal_log_abs_det`), for ``P [S, A, K]`` on the layout's successor
    slots, ``continuation`` c [S] and policy ``weights [S, A]``; state ``s`` is row
    ``rank[s]`` of the padded matrix, ``rank`` the inverse of ``layout.order``."""
    size, count = layout.block_size, layout.num_blocks
    mass = continuation[:, None, None] * weights[:, :, None] * successor_probabilities
    flat = jnp.zeros(count * 3 * size * size + 1, mass.dtype)  # the last entry takes padding
    flat = flat.at[layout.diagonal_positions].add(1.0)
    flat = flat.at[layout.slot_positions.ravel()].add(-mass.ravel())
    return flat[:-1].reshape(count, 3, size, size)


def block_log_abs_det(layout: BlockLayout, successor_probabilities: jax.Array,
                      continuation: jax.Array, weights: jax.Array) -> jax.Array:
    """``log|det(I - diag(c) P_pi)|`` for ``P [S, A, K]`` on the layout's successor slots,
    ``continuation`` c [S] and policy ``weights [S, A]``; float scalar, differentiable."""
    return block_tridiagonal_log_abs_det(
        block_matrix(layout, successor_probabilities, continuation, weights))


class BlockFactor(NamedTuple):
    """The block LU ``M = L U`` of a block-tridiagonal ``M`` (:func:`block_factor`), kept for
    solves: ``inverses [n, b, b]`` the Schur complements' inverses ``S_i^-1``, ``left [n, b, b]``
    ``F_i = M_i,i-1 S_i-1^-1`` (``F_0 = 0``), ``right [n, b, b]`` ``G_i = S_i^-1 M_i,i+1``
    (``G_n-1 = 0``), and ``log_abs_det`` = ``sum_i log|det S_i|``. ``3 n b^2`` numbers, against
    ``(n b)^2`` for a dense inverse."""

    inverses: jax.Array
    left: jax.Array
    right: jax.Array
    log_abs_det: jax.Array


def block_factor(blocks: jax.Array) -> BlockFactor:
    """The :class:`BlockFactor` of ``blocks [n, 3, b, b]``: the forward elimination of
    :func:`block_tridiagonal_log_abs_det` keeping every ``S_i^-1`` (no pivoting across blocks;
    the module docstring says why every ``S_i`` is non-singular here), then the couplings."""
    log_abs_det, inverses = _eliminate(blocks, keep_inverses=True)
    left = jnp.concatenate([jnp.zeros_like(inverses[:1]), blocks[1:, 0] @ inverses[:-1]])
    right = jnp.concatenate([inverses[:-1] @ blocks[:-1, 2], jnp.zeros_like(inverses[:1])])
    return BlockFactor(inverses, left, right, log_abs_det)


def block_solve(factor: BlockFactor, rhs: jax.Array) -> jax.Array:
    """``M^-1 rhs`` for ``rhs [n * b]`` in elimination order (padding rows included): a forward
    sweep ``z_i = rhs_i - F_i z_i-1`` and a backward one ``x_i = S_i^-1 z_i - G_i x_i+1``,
    ``3 n b^2`` multiply-adds."""
    count, size = factor.inverses.shape[0], factor.inverses.shape[-1]

    def forward(previous, inputs):
        left, block = inputs
        solved = block - left @ previous
        return solved, solved

    _, forward_solved = jax.lax.scan(forward, jnp.zeros(size, rhs.dtype),
                                     (factor.left, rhs.reshape(count, size)))

    def backward(following, inputs):
        inverse, right, block = inputs
        solved = inverse @ block - right @ following
        return solved, solved

    _, solved = jax.lax.scan(backward, jnp.zeros(size, rhs.dtype),
                             (factor.inverses, factor.right, forward_solved), reverse=True)
    return solved.reshape(-1)


def _eliminate(blocks: jax.Array, keep_inverses: bool):
    """Forward elimination: the log|det S_i| sum and, if asked, every ``S_i^-1 [n, b, b]``."""
    size = blocks.shape[-1]

    def eliminate(carry, block_row):
        previous_factor, previous_pivots, previous_upper = carry
        lower, diagonal, upper = block_row[0], block_row[1], block_row[2]
        coupling = jax.scipy.linalg.lu_solve((previous_factor, previous_pivots), previous_upper)
        schur = diagonal - lower @ coupling
        factor, pivots = jax.scipy.linalg.lu_factor(schur)
        log_det = jnp.sum(jnp.log(jnp.abs(jnp.diagonal(factor))))
        inverse = (jax.scipy.linalg.lu_solve((factor, pivots), jnp.eye(size, dtype=schur.dtype))
                   if keep_inverses else None)
        return (factor, pivots, upper), (log_det, inverse)

    start = (jnp.eye(size, dtype=blocks.dtype), jnp.arange(size, dtype=jnp.int32),
             jnp.zeros((size, size), blocks.dtype))
    _, (log_dets, inverses) = jax.lax.scan(eliminate, start, blocks)
    return jnp.sum(log_dets), inverses


@jax.custom_vjp
def block_tridiagonal_log_abs_det(blocks: jax.Array) -> jax.Array:
    """``log|det M|`` of the block-tridiagonal ``M`` given as ``blocks [n, 3, b, b]`` (row i:
    ``M_i,i-1``, ``M_ii``, ``M_i,i+1``; the first row's left and the last row's right blocks
    are not part of ``M``). Float scalar.

    Its gradient is ``M^-T`` on the block pattern, by selected inversion: with ``G = M^-1``,
    ``G_nn = S_n^-1`` and, from the last block row up,
    ``G_i,i+1 = -S_i^-1 M_i,i+1 G_i+1,i+1``, ``G_i+1,i = -G_i+1,i+1 M_i+1,i S_i^-1`` and
    ``G_ii = S_i^-1 + S_i^-1 M_i,i+1 G_i+1,i+1 M_i+1,i S_i^-1``: a few ``b x b`` products per
    block, cheaper than reverse mode through the LUs (``benchmarks/RESULTS.md``, "Development
    measurements").
    """
    return _eliminate(blocks, keep_inverses=False)[0]


def _log_abs_det_forward(blocks):
    value, inverses = _eliminate(blocks, keep_inverses=True)
    return value, (blocks, inverses)


def _log_abs_det_backward(residuals, cotangent):
    blocks, inverses = residuals
    lower_next = jnp.concatenate([blocks[1:, 0], jnp.zeros_like(blocks[:1, 0])])  # M_i+1,i

    def select(next_inverse_block, inputs):
        """Carry G_i+1,i+1; give (G_ii, G_i,i+1, G_i+1,i) of block row i."""
        inverse, upper, lower = inputs
        right = inverse @ upper  # S_i^-1 M_i,i+1
        left = lower @ inverse  # M_i+1,i S_i^-1
        above = -right @ next_inverse_block  # G_i,i+1
        below = -next_inverse_block @ left  # G_i+1,i
        diagonal = inverse - above @ left
        return diagonal, (diagonal, above, below)

    last = inverses[-1]
    _, (diagonal, above, below) = jax.lax.scan(
        select, last, (inverses[:-1], blocks[:-1, 2], lower_next[:-1]), reverse=True)
    diagonal = jnp.concatenate([diagonal, last[None]])
    zero = jnp.zeros_like(last)[None]
    # d log|det M| / d M_jk = G_kj: transposes, placed where each block sits in ``blocks``
    gradient = jnp.stack([
        jnp.concatenate([zero, jnp.swapaxes(above, -1, -2)]),  # M_i,i-1 <- G_i-1,i ^T
        jnp.swapaxes(diagonal, -1, -2),
        jnp.concatenate([jnp.swapaxes(below, -1, -2), zero]),  # M_i,i+1 <- G_i+1,i ^T
    ], axis=1)
    return (cotangent * gradient,)


block_tridiagonal_log_abs_det.defvjp(_log_abs_det_forward, _log_abs_det_backward)
