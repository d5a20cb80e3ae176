"""Entries of ``K^-1`` near the diagonal of a banded SPD matrix, without solving for columns.

A catenary is long and thin: with its DOFs ordered along the track, the stiffness ``K`` is a
band matrix whose half-bandwidth ``b`` covers about one element of three wires. The entries of
``K^-1`` between DOFs a few metres apart lie in a band of such an ordering too, and the
*selected inversion* of Takahashi et al. (1973) computes exactly the entries of ``K^-1`` inside
the band of the Cholesky factor ``K = L L^T`` from the recurrence (``Z = K^-1``)::

    Z[i, j] = -(1 / L[j, j]) sum_{k = j+1}^{j+b} Z[i, k] L[k, j]          (i > j)
    Z[j, j] = 1 / L[j, j]^2 - (1 / L[j, j]) sum_{k = j+1}^{j+b} Z[j, k] L[k, j]

run backwards over ``j``, which reads only entries within the band: ``n b^2`` multiply-adds,
against ``n b`` per right-hand side for a triangular solve. Widening the band to the
DOF pairs needed (filling ``L`` with zeros) makes those entries exact as well.

Units are those of ``K`` inverted (m/N for translations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numba import njit
from threadpoolctl import threadpool_limits

__all__ = [
    "BandedCholesky",
    "BandedInverse",
    "banded_cholesky",
    "banded_inverse",
    "banded_inverse_for_pairs",
    "half_bandwidth",
    "pair_bandwidth",
    "track_order",
]


def track_order(dof_x: np.ndarray | None, K: sp.spmatrix) -> np.ndarray:
    """Permutation (new index -> DOF) ordering the DOFs by ``dof_x`` (m, ties by DOF number),
    or by reverse Cuthill-McKee of ``K``'s graph when ``dof_x`` is None."""
    if dof_x is not None:
        return np.lexsort((np.arange(len(dof_x)), np.asarray(dof_x, dtype=float)))
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    return np.asarray(reverse_cuthill_mckee(sp.csr_matrix(K), symmetric_mode=True), np.int64)


def half_bandwidth(K: sp.spmatrix, pos: np.ndarray) -> int:
    """Half-bandwidth of ``K`` with DOF ``d`` at index ``pos[d]``."""
    C = sp.coo_matrix(K)
    return int(np.max(np.abs(pos[C.row] - pos[C.col]), initial=0))


@njit(cache=True)
def _takahashi(L: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Lower band of ``K^-1`` (LAPACK lower band storage, as ``L``) from ``K = L L^T``."""
    b = L.shape[0] - 1
    n = L.shape[1]
    Z = np.zeros_like(L)
    v = np.zeros(b)
    col = np.zeros(b)
    for j in range(n - 1, -1, -1):
        m = min(b, n - 1 - j)
        d = L[0, j]
        for t in range(m):
            v[t] = L[t + 1, j] / d
        # Z[j+1+s, j] = -sum_t Z[j+1+s, j+1+t] v[t]
        for s in range(m):
            i = j + 1 + s
            acc = 0.0
            for t in range(m):
                k = j + 1 + t
                if k <= i:
                    acc += Z[i - k, k] * v[t]
                else:
                    acc += Z[k - i, i] * v[t]
            col[s] = -acc
        acc = 0.0
        for s in range(m):
            Z[s + 1, j] = col[s]
            acc += col[s] * v[s]
        Z[0, j] = 1.0 / (d * d) - acc
    return Z


@dataclass(frozen=True, eq=False)
class BandedInverse:
    """``K = L L^T`` in a track ordering and the band of ``K^-1`` of the same width.

    Attributes
    ----------
    pos : (n,) index of each DOF in the ordering.
    perm : (n,) DOF at each index.
    chol : (b + 1, n) lower band Cholesky factor (LAPACK storage ``chol[i - j, j] = L[i, j]``).
    inv_band : (b + 1, n) ``K^-1`` in the same storage.
    """

    pos: np.ndarray
    perm: np.ndarray
    chol: np.ndarray
    inv_band: np.ndarray
    structural_bandwidth: int = -1  # of K (and L): solves use only these rows of ``chol``

    @property
    def bandwidth(self) -> int:
        return int(self.chol.shape[0] - 1)

    def entries(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """``K^-1[i, j]`` for DOF arrays ``i``, ``j`` (same shape); ValueError outside the band."""
        pi, pj = self.pos[np.asarray(i)], self.pos[np.asarray(j)]
        lo, off = np.minimum(pi, pj), np.abs(pi - pj)
        if np.any(off > self.bandwidth):
            raise ValueError(f"K^-1 entries requested outside the band {self.bandwidth}")
        return self.inv_band[off, lo]

    def solve(self, B: np.ndarray) -> np.ndarray:
        """``K^-1 B`` for a dense ``B`` (n, k) or (n,)."""
        with threadpool_limits(limits=1, user_api="blas"):
            # L has no fill outside K's band: the rows beyond it are zeros
            L = (
                self.chol
                if self.structural_bandwidth < 0
                else self.chol[: self.structural_bandwidth + 1]
            )
            X = sla.cho_solve_banded((L, True), np.asarray(B, dtype=float)[self.perm])
        out = np.empty_like(X)
        out[self.perm] = X
        return out


def banded_inverse(
    K: sp.spmatrix, perm: np.ndarray, min_bandwidth: int = 0
) -> BandedInverse | None:
    """Factorise ``K`` (SPD) in the ordering ``perm`` with half-bandwidth at least
    ``min_bandwidth`` and compute the band of ``K^-1``; None if ``K`` is not positive definite
    in floating point (the caller falls back to sparse solves)."""
    n = K.shape[0]
    perm = np.asarray(perm, dtype=np.int64)
    pos = np.empty(n, dtype=np.int64)
    pos[perm] = np.arange(n)
    b_k = half_bandwidth(K, pos)
    b = max(b_k, int(min_bandwidth))
    C = sp.coo_matrix(K)
    C.sum_duplicates()
    low = pos[C.row] >= pos[C.col]
    ab = np.zeros((b + 1, n))
    ab[pos[C.row[low]] - pos[C.col[low]], pos[C.col[low]]] = C.data[low]
    try:
        # one BLAS thread: a narrow band gains nothing from threads, and on a loaded machine
        # OpenBLAS's spinning threads made this 10-60x slower (measured)
        with threadpool_limits(limits=1, user_api="blas"):
            L = sla.cholesky_banded(ab, lower=True, overwrite_ab=True, check_finite=False)
    except sla.LinAlgError:
        return None
    return BandedInverse(pos, perm, L, _takahashi(L), b_k)


def pair_bandwidth(node_dofs: np.ndarray, node_x: np.ndarray, band: float, pos: np.ndarray) -> int:
    """Largest index distance in the ordering ``pos`` between the DOFs (``node_dofs``, -1
    fixed) of two nodes at most ``band`` m apart in ``node_x``."""
    node_dofs = np.asarray(node_dofs, dtype=np.int64)
    free = node_dofs >= 0
    p = np.where(free, pos[np.maximum(node_dofs, 0)], 0)
    big = np.iinfo(np.int64).max
    pmin = np.where(free, p, big).min(axis=1)
    pmax = np.where(free, p, -1).max(axis=1)
    order = np.argsort(node_x, kind="stable")
    xs = np.asarray(node_x, dtype=float)[order]
    lo = np.searchsorted(xs, xs - band, side="left")
    hi = np.searchsorted(xs, xs + band, side="right")
    need = 0
    for k in range(len(order)):
        a = order[k]
        if pmax[a] < 0:
            continue
        w = order[lo[k] : hi[k]]
        wmax, wmin = pmax[w].max(), pmin[w].min()
        need = max(need, int(wmax - pmin[a]), int(pmax[a] - wmin) if wmin != big else 0)
    return need


def banded_inverse_for_pairs(
    K: sp.spmatrix,
    node_dofs: np.ndarray,
    node_x: np.ndarray,
    band: float,
    dof_x: np.ndarray | None = None,
    *,
    max_bytes: float = 2e9,
) -> BandedInverse | None:
    """:func:`banded_inverse` wide enough for every DOF pair of nodes ``band`` m apart, in
    the track ordering of ``dof_x`` (m per DOF; None: reverse Cuthill-McKee). None if ``K`` is
    not positive definite or the band would take more than ``max_bytes``."""
    perm = track_order(dof_x, K)
    pos = np.empty(len(perm), dtype=np.int64)
    pos[perm] = np.arange(len(perm))
    b = max(half_bandwidth(K, pos), pair_bandwidth(node_dofs, node_x, band, pos))
    if 3.0 * 8.0 * (b + 1) * K.shape[0] > max_bytes:
        return None
    return banded_inverse(K, perm, b)


@dataclass(frozen=True, eq=False)
class BandedCholesky:
    """``K = L L^T`` of an SPD sparse matrix in a bandwidth-reducing ordering; ``solve(b)``.

    For the serial Newton solves of the catenary (half-bandwidth about 30 in track order):
    one factorisation costs ``n b^2`` flops, a few milliseconds on full ``ca220``.
    """

    pos: np.ndarray
    perm: np.ndarray
    chol: np.ndarray

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``K^-1 b`` for b (n,) or (n, k)."""
        with threadpool_limits(limits=1, user_api="blas"):
            x = sla.cho_solve_banded((self.chol, True), np.asarray(b, dtype=float)[self.perm])
        out = np.empty_like(x)
        out[self.perm] = x
        return out


def banded_cholesky(K: sp.spmatrix, perm: np.ndarray) -> BandedCholesky | None:
    """Factorise the symmetric ``K`` (its lower triangle in the ordering ``perm`` is read) ;
    None if it is not positive definite."""
    n = K.shape[0]
    perm = np.asarray(perm, dtype=np.int64)
    pos = np.empty(n, dtype=np.int64)
    pos[perm] = np.arange(n)
    C = sp.csr_matrix(K)  # no copy for a CSR matrix (the tangents are)
    if not C.has_canonical_format:  # duplicates summed, so each band entry is set once
        C = C.copy()
        C.sum_duplicates()
    row = np.repeat(np.arange(n, dtype=np.int64), np.diff(C.indptr))
    pr, pc = pos[row], pos[C.indices]
    low = pr >= pc
    d, col = pr[low] - pc[low], pc[low]
    b = int(np.max(d, initial=0))
    ab = np.zeros((b + 1, n))
    ab[d, col] = C.data[low]
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            L = sla.cholesky_banded(ab, lower=True, overwrite_ab=True, check_finite=False)
    except sla.LinAlgError:
        return None
    return BandedCholesky(pos, perm, L)
