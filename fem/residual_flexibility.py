"""Residual (static) flexibility of the contact wires: the quasi-static part of truncated modes.

A modal basis of the lowest ``n`` modes misses the compliance ``R = K^-1 - Phi Omega^-2 Phi^T``
of the modes it leaves out; for a point load (the penalty contact force) that series converges
like ``1/n``. The mode-acceleration correction adds ``R f`` to the displacement: quasi-static,
so it changes no Newmark recursion, only the small contact system of each step.

``R`` is stored for the vertical interaction DOFs of both contact wires (``uz`` and ``beta`` of
every node), *banded*: for each node the 2x2 blocks with every node of either wire within
``band`` m in x. It is computed with one sparse LU of the linearised stiffness ``K`` (unit loads
solved in blocks) minus the modal part. The kernel reads only the blocks between the nodes of
the two elements under the pantograph, so any ``band >= 2 * max element length`` gives the
same simulation; a wider band is only storage.

Both are derived once per basis and static state: :func:`save_residual_flexibility` and
:func:`load_residual_flexibility` keep them in one ``.npz`` file (beside the cached basis,
``fem.modal_basis.derived_path``) under a key and a sha256 of every array, so a stale,
truncated or corrupt file is detected (ValueError) and recomputed by the caller.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from fem.array_file import load_checked_npz, save_checked_npz
from fem.errors import UserError

__all__ = [
    "DropperResidualFlexibility",
    "ResidualFlexibility",
    "dropper_residual_flexibility",
    "interpolate_compliance",
    "load_residual_flexibility",
    "residual_flexibility",
    "save_residual_flexibility",
    "stiffness_inverse",
]

RF_FORMAT = "catenary-residual-flexibility/1"


@dataclass(frozen=True, eq=False)
class ResidualFlexibility:
    """Banded residual flexibility between contact-wire nodes (CSR over node pairs).

    Attributes
    ----------
    node_x : (n_nodes,) node x (m), in the node order the caller gave (both wires).
    ptr : (n_nodes + 1,) int64; the neighbours of node a are ``nbr[ptr[a]:ptr[a+1]]``, sorted.
    nbr : (nnz,) int64 neighbour node indices.
    block : (nnz, 2, 2) ``R[(uz, beta) of a, (uz, beta) of b]`` (m/N, 1/N, 1/N, 1/(N m));
        zero rows/columns for fixed DOFs.
    band : m, half-width of the band.
    n_modes : modes of the basis the modal part was removed for.
    """

    node_x: np.ndarray
    ptr: np.ndarray
    nbr: np.ndarray
    block: np.ndarray
    band: float
    n_modes: int

    def block_of(self, a: int, b: int) -> np.ndarray:
        """2x2 block between nodes a and b (KeyError outside the band)."""
        lo, hi = self.ptr[a], self.ptr[a + 1]
        j = lo + int(np.searchsorted(self.nbr[lo:hi], b))
        if j >= hi or self.nbr[j] != b:
            raise KeyError(f"node pair ({a}, {b}) outside the band of {self.band} m")
        return self.block[j]

    @property
    def nbytes(self) -> int:
        return int(self.ptr.nbytes + self.nbr.nbytes + self.block.nbytes + self.node_x.nbytes)


def _chunked_solve(lu, B: np.ndarray, chunk: int = 32) -> np.ndarray:
    """``K^-1 B`` with a SuperLU factor, ``chunk`` columns at a time (SuperLU's multi-RHS
    solve slows down per column beyond about 64 columns: 6 ms at 64, 190 ms at 256, ca220)."""
    B = np.asarray(B, dtype=float)
    if B.ndim == 1 or B.shape[1] <= chunk:
        return lu.solve(B)
    return np.concatenate([lu.solve(B[:, c : c + chunk]) for c in range(0, B.shape[1], chunk)], 1)


def stiffness_inverse(
    K: sp.spmatrix,
    node_dofs: np.ndarray,
    node_x: np.ndarray,
    band: float,
    dof_x: np.ndarray | None = None,
):
    """What :func:`residual_flexibility` and :func:`dropper_residual_flexibility` invert ``K``
    with: the banded selected inverse (:mod:`fem.banded_inverse`, DOFs ordered by ``dof_x``, m)
    when ``K`` is positive definite, else a SuperLU factorisation."""
    from fem.banded_inverse import banded_inverse_for_pairs

    inv = banded_inverse_for_pairs(K, node_dofs, node_x, band, dof_x)
    return inv if inv is not None else splu(sp.csc_matrix(K))


def residual_flexibility(
    K: sp.spmatrix,
    node_dofs: np.ndarray,
    node_x: np.ndarray,
    phi_rows: np.ndarray,
    omega2: np.ndarray,
    *,
    band: float = 5.0,
    block_size: int = 64,
    lu=None,
) -> ResidualFlexibility:
    """Banded ``R = K^-1 - Phi Omega^-2 Phi^T`` on the (uz, beta) DOFs of contact-wire nodes.

    Parameters
    ----------
    K : (n_dof, n_dof) linearised stiffness (N/m), nonsingular.
    node_dofs : (n_nodes, 2) global DOFs of uz and beta per node, -1 if fixed.
    node_x : (n_nodes,) node x (m).
    phi_rows : (n_nodes, 2, n_modes) mass-normalised shape rows of those DOFs (0 if fixed).
    omega2 : (n_modes,) squared circular frequencies (rad^2/s^2), > 0.
    band : m, keep the blocks of node pairs with ``|x_a - x_b| <= band``.
    block_size : nodes per block (modal part as one matrix product per block).
    lu : how to invert ``K``: a :class:`fem.banded_inverse.BandedInverse` covering the pairs
        (its entries are read, no solves), or a ``scipy.sparse.linalg.splu`` factor (unit loads
        solved); default :func:`stiffness_inverse` with the reverse Cuthill-McKee ordering.
    """
    from fem.banded_inverse import BandedInverse

    node_dofs = np.asarray(node_dofs, dtype=np.int64)
    node_x = np.asarray(node_x, dtype=float)
    nn = node_dofs.shape[0]
    if not band > 0.0:
        raise UserError(f"residual_flexibility: band: must be > 0 m, got {band}")
    if np.any(omega2 <= 0.0):
        raise UserError("residual_flexibility: omega2: the basis holds a zero-frequency mode")
    order = np.argsort(node_x, kind="stable")
    xs = node_x[order]
    lu = stiffness_inverse(K, node_dofs, node_x, band) if lu is None else lu
    selected = isinstance(lu, BandedInverse)
    n = K.shape[0]
    inv_w2 = 1.0 / np.asarray(omega2, dtype=float)
    nbr_lists: list[np.ndarray] = [np.zeros(0, np.int64)] * nn
    blk_lists: list[np.ndarray] = [np.zeros((0, 2, 2))] * nn
    for c0 in range(0, nn, block_size):
        cols = order[c0 : c0 + block_size]  # nodes of this block, by x
        lo = int(np.searchsorted(xs, xs[c0] - band, side="left"))
        hi = int(np.searchsorted(xs, xs[min(c0 + block_size, nn) - 1] + band, side="right"))
        win = order[lo:hi]  # nodes within the band of some node of the block
        cd = node_dofs[cols].ravel()
        ok = cd >= 0
        pw = phi_rows[win].reshape(2 * len(win), -1)
        pc = phi_rows[cols].reshape(2 * len(cols), -1)
        Rw = -((pw * inv_w2) @ pc.T)  # modal part, (2 nw, 2 nc)
        if not selected:
            rhs = np.zeros((n, cd.size))
            rhs[cd[ok], np.flatnonzero(ok)] = 1.0
            X = _chunked_solve(lu, rhs)  # (n, 2 nc)
            wd = node_dofs[win].ravel()
            Rw += np.where((wd >= 0)[:, None], X[np.maximum(wd, 0)], 0.0)
            Rw[:, ~ok] = 0.0
        Rw = Rw.reshape(len(win), 2, len(cols), 2)
        for j, a in enumerate(cols):
            near = np.abs(node_x[win] - node_x[a]) <= band
            b = win[near]
            srt = np.argsort(b)
            nbr_lists[a] = b[srt]
            # block[a, b][p, q] = R[dof_p(a), dof_q(b)]: rows of Rw are b, columns a
            blk = np.transpose(Rw[near][srt][:, :, j, :], (0, 2, 1))
            if selected:
                da = node_dofs[a][None, :, None]  # (1, p, 1)
                db = node_dofs[b[srt]][:, None, :]  # (nb, 1, q)
                ia, ib = np.broadcast_arrays(da, db)
                free = (ia >= 0) & (ib >= 0)
                blk = np.where(free, blk, 0.0)
                blk[free] += lu.entries(ia[free], ib[free])
            blk_lists[a] = blk
    ptr = np.zeros(nn + 1, dtype=np.int64)
    ptr[1:] = np.cumsum([len(b) for b in nbr_lists])
    block = np.ascontiguousarray(np.concatenate(blk_lists), dtype=np.float64)
    # symmetrise (K^-1 and the modal part are symmetric; removes solve rounding)
    nbr = np.concatenate(nbr_lists).astype(np.int64)
    src = np.repeat(np.arange(nn), np.diff(ptr))
    key = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(src, nbr, strict=True))}
    tr = np.array([key[(int(b), int(a))] for a, b in zip(src, nbr, strict=True)])
    block = 0.5 * (block + np.transpose(block[tr], (0, 2, 1)))
    return ResidualFlexibility(node_x.copy(), ptr, nbr, block, float(band), int(len(omega2)))


def interpolate_compliance(
    rf: ResidualFlexibility, nodes: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """Compliance (m/N) between load points: ``r_ij = N_i^T R N_j``.

    ``nodes`` (n_pts, 2): the two nodes of the element of each point; ``weights`` (n_pts, 4):
    Hermite weights on (uz_a, beta_a, uz_b, beta_b). Returns (n_pts, n_pts).
    """
    n_pts = nodes.shape[0]
    out = np.zeros((n_pts, n_pts))
    for i in range(n_pts):
        for j in range(n_pts):
            s = 0.0
            for a in range(2):
                for b in range(2):
                    blk = rf.block_of(int(nodes[i, a]), int(nodes[j, b]))
                    s += weights[i, 2 * a : 2 * a + 2] @ blk @ weights[j, 2 * b : 2 * b + 2]
            out[i, j] = s
    return out


@dataclass(frozen=True, eq=False)
class DropperResidualFlexibility:
    """Residual flexibility of the dropper axial load pairs (droppers in the caller's order).

    Attributes
    ----------
    dd : (n_d, n_d) between droppers (m/N): elongation of d per unit tension pair of d'.
    dc_lo : (n_d, 2) int64 first node (index into the node arrays) of each wire in the band.
    dc : (n_d, 2, width, 2) elongation of d per unit load on (uz, beta) of the nodes
        ``dc_lo[d, w] + j`` (m/N, 1/N), zero past the band ``|x_node - x_d| <= band``.
    band : m.
    """

    dd: np.ndarray
    dc_lo: np.ndarray
    dc: np.ndarray
    band: float


def dropper_residual_flexibility(
    K: sp.spmatrix,
    B: np.ndarray,
    d_rows: np.ndarray,
    d_x: np.ndarray,
    node_dofs: np.ndarray,
    node_x: np.ndarray,
    wire_start: np.ndarray,
    phi_rows: np.ndarray,
    omega2: np.ndarray,
    *,
    band: float = 5.0,
    lu=None,
) -> DropperResidualFlexibility:
    """Residual flexibility of droppers with droppers and with the contact-wire nodes.

    Parameters
    ----------
    K : linearised stiffness (N/m). B : (n_dof, n_d) dropper axial vectors (unit tension pair:
        ``+n`` on the contact end, ``-n`` on the messenger end). d_rows : (n_d, n_modes)
        their modal rows ``Phi^T b_d``. d_x : (n_d,) dropper x (m).
    node_dofs, node_x, phi_rows, omega2 : as :func:`residual_flexibility`; wire_start (3,)
        the node offsets of the two wires (nodes sorted by x within a wire).
    band : m, dropper-node couplings kept for ``|x_node - x_d| <= band``.
    lu : a ``BandedInverse`` or SuperLU factor of ``K`` (as :func:`residual_flexibility`).
    """
    from fem.banded_inverse import BandedInverse

    lu = splu(sp.csc_matrix(K)) if lu is None else lu
    inv_w2 = 1.0 / np.asarray(omega2, dtype=float)
    nd = B.shape[1]
    if not nd:
        X = np.zeros((K.shape[0], 0))
    elif isinstance(lu, BandedInverse):
        X = lu.solve(B)
    else:
        X = _chunked_solve(lu, B)
    dr = np.asarray(d_rows, dtype=float)
    dd = B.T @ X - (dr * inv_w2) @ dr.T
    dd = 0.5 * (dd + dd.T)
    lo = np.zeros((nd, 2), dtype=np.int64)
    cnt = np.zeros((nd, 2), dtype=np.int64)
    for w in range(2):
        a, b = int(wire_start[w]), int(wire_start[w + 1])
        xw = node_x[a:b]
        lo[:, w] = a + np.searchsorted(xw, d_x - band, side="left")
        cnt[:, w] = a + np.searchsorted(xw, d_x + band, side="right") - lo[:, w]
    width = int(cnt.max()) if nd else 0
    dc = np.zeros((nd, 2, width, 2))
    nn = phi_rows.shape[0]
    # modal part of every dropper with every node: one matrix product (n_d, n_nodes, 2)
    modal = ((dr * inv_w2) @ phi_rows.reshape(2 * nn, -1).T).reshape(nd, nn, 2)
    for d in range(nd):
        for w in range(2):
            nodes = lo[d, w] + np.arange(cnt[d, w])
            dofs = node_dofs[nodes]  # (c, 2)
            v = np.where(dofs >= 0, X[np.maximum(dofs, 0), d], 0.0)
            dc[d, w, : cnt[d, w]] = v - modal[d, nodes]
    return DropperResidualFlexibility(dd, lo, dc, float(band))


_RF_FIELDS = ("node_x", "ptr", "nbr", "block")
_RFD_FIELDS = ("dd", "dc_lo", "dc")


def save_residual_flexibility(
    path: str | os.PathLike,
    rf: ResidualFlexibility,
    rfd: DropperResidualFlexibility,
    key: str,
) -> Path:
    """Write both residual flexibilities to ``path`` (``.npz``) atomically, with ``key`` (what
    they were computed from) and a sha256 of the arrays. One process."""
    path = Path(path)
    arrays = {f"rf_{k}": getattr(rf, k) for k in _RF_FIELDS}
    arrays |= {f"rfd_{k}": getattr(rfd, k) for k in _RFD_FIELDS}
    arrays["scalars"] = np.array([rf.band, rf.n_modes, rfd.band], dtype=np.float64)
    return save_checked_npz(path, RF_FORMAT, key, arrays)


def load_residual_flexibility(
    path: str | os.PathLike, key: str
) -> tuple[ResidualFlexibility, DropperResidualFlexibility]:
    """Read a file of :func:`save_residual_flexibility`; ValueError if it is absent, of another
    format or key (stale), or its arrays do not match their sha256 (truncated, corrupt)."""
    _, arrays = load_checked_npz(path, "residual flexibility", RF_FORMAT, key)
    band, n_modes, dband = arrays["scalars"]
    rf = ResidualFlexibility(
        *(arrays[f"rf_{k}"] for k in _RF_FIELDS), band=float(band), n_modes=int(n_modes)
    )
    rfd = DropperResidualFlexibility(*(arrays[f"rfd_{k}"] for k in _RFD_FIELDS), band=float(dband))
    return rf, rfd
