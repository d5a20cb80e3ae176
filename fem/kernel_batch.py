"""Batched modal time loop (numba): K candidate geometries advanced together over one basis.

The candidates of a batch share the basis and everything that depends only on the pantograph
position: the Newmark coefficients ``g, c_q, c_qd``, the contact point (element, Hermite
weights, the contact row vectors ``psi_A, psi_B``), the dropper and steady-arm rows, the Gram
sums of the step flexibility and the pantograph matrices. Per candidate: the static wire
height and slope at the nodes, the dropper static elongations (and their slack state in the
static state), the head height ``h_ref``, and the dynamic state, ``q[c]`` (K, n). Each pass
over the modes runs in blocks of :data:`BLOCK` modes: the block's shared rows are computed or
copied once into a small scratch that stays in cache, then the K candidates run through the
block one after the other (the candidate loop inside the block loop), so the shared bytes come
from memory once per step for all K.

Per candidate the scalar stages are those of the single run (``fem.kernel_stages``:
``locate_contact`` for its static height, ``dropper_window``, ``predict_pantograph``,
``update_pantograph``, ``record_step``), called on views of that candidate's arrays; its own
contact set, slack state, window and counts. The active set is solved on the unknown forces
only (``fem.kernel_active.solve_active_reduced``: the same laws and iteration, the known
forces of open contacts and taut droppers on the right-hand side). The step flexibility is the
single run's ``step_flexibility`` over the union of the candidates' windows (its entries
depend only on the dropper and the element, not on the window). The dropper and steady-arm
projections take :data:`GROUP` rows per sweep of a candidate's block (:func:`project_rows`).

Arithmetic order: every candidate's block goes through the same compiled loops with the same
trip counts (the block bounds are fixed multiples of :data:`BLOCK`; the row groups are padded
with zero rows, so a row's sum does not depend on its place in a group), and its block sums
are added in block order, so a candidate's bits do not depend on K or on its place.
The loops are vectorised (``fastmath``) like the single run's, whose reductions over all the
modes at once associate differently: a candidate differs from its single run by rounding
(``tests/test_batched_kernel.py`` asserts 1e-9 N on the filtered force).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fem import kernel_data as kd
from fem.kernel_active import solve_active_reduced
from fem.kernel_stages import (
    dropper_window,
    locate_contact,
    predict_pantograph,
    record_step,
    step_flexibility,
    update_pantograph,
)

__all__ = ["batch_time_loop"]


BLOCK = 512  # modes per block (128 measured slower: the per-block views cost more than L1 saves)
GROUP = 4  # rows projected together: one sweep of a candidate's block serves GROUP rows


def padded(n: int) -> int:
    """``n`` rows rounded up to a multiple of :data:`GROUP` (a row scratch's capacity)."""
    return max(GROUP, -(-n // GROUP) * GROUP)


@njit(cache=True, fastmath=True)
def project_rows(rb, m, hb, nb, out, c):
    """``out[k, c] += rb[k, :nb] . hb[:nb]`` for ``k < m``, :data:`GROUP` rows per sweep.

    The rows ``m .. padded(m)`` of ``rb`` are zero (:func:`copy_rows`), so every row goes
    through the same loop, in any place of its group: a row's sum depends only on the row and
    ``hb``, not on which rows share its group (the loop's lanes are independent)."""
    for k0 in range(0, m, GROUP):
        r0 = rb[k0]
        r1 = rb[k0 + 1]
        r2 = rb[k0 + 2]
        r3 = rb[k0 + 3]
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for i in range(nb):
            hi = hb[i]
            s0 += r0[i] * hi
            s1 += r1[i] * hi
            s2 += r2[i] * hi
            s3 += r3[i] * hi
        out[k0, c] += s0
        out[k0 + 1, c] += s1
        out[k0 + 2, c] += s2
        out[k0 + 3, c] += s3


@njit(cache=True)
def copy_rows(src, index, first, m, i0, nb, rb):
    """``rb[k, :nb] = src[index[first + k], i0:i0 + nb]`` for ``k < m``, then zero rows to
    the end of the last group."""
    for k in range(m):
        s = src[index[first + k], i0 : i0 + nb]
        r = rb[k]
        for i in range(nb):
            r[i] = s[i]
    for k in range(m, -(-m // GROUP) * GROUP):
        r = rb[k]
        for i in range(nb):
            r[i] = 0.0


@njit(cache=True, fastmath=True)
def predict_block(cqb, cqdb, gb, qc, qdc, qddc, pa, pb, hb, nb):
    """One candidate's predictor ``h = c_q q + c_qd qd + g qdd`` on a block (into ``hb``) and
    its projections on the contact rows, returned (m)."""
    s_a = 0.0
    s_b = 0.0
    for i in range(nb):
        hi = cqb[i] * qc[i] + cqdb[i] * qdc[i] + gb[i] * qddc[i]
        hb[i] = hi
        s_a += pa[i] * hi
        s_b += pb[i] * hi
    return s_a, s_b


@njit(cache=True, fastmath=True)
def predict_batch(modal, wires, droppers, point, bs, lo, m, psi, work, on, proj):
    """Shared contact rows ``psi_w`` (n,) and per candidate c the predictor
    ``h_c = c_q q_c + c_qd qd_c + g qdd_c`` projected on them, ``on[w, c] = psi_w . h_c`` (m),
    and on the dropper rows ``lo .. lo + m``, ``proj[k, c] = d_{lo+k} . h_c`` (m).

    Blocks of :data:`BLOCK` modes: per block the shared rows are computed or copied once
    (``work.rows``, zero-padded to whole groups), then each candidate's contiguous state runs
    through the same loops (:func:`predict_block`, :func:`project_rows`), so a candidate's sums
    are the same whatever K and its place (block sums added in order)."""
    shapes = wires.shapes
    rows = point.rows
    wt = point.weights
    P0, P1, P2, P3 = shapes[rows[0]], shapes[rows[1]], shapes[rows[2]], shapes[rows[3]]
    P4, P5, P6, P7 = shapes[rows[4]], shapes[rows[5]], shapes[rows[6]], shapes[rows[7]]
    w0, w1, w2, w3 = wt[0], wt[1], wt[2], wt[3]
    w4, w5, w6, w7 = wt[4], wt[5], wt[6], wt[7]
    nk, n = bs.q.shape
    hb = work.h
    rb = work.rows
    order = work.order
    for c in range(nk):
        on[0, c] = 0.0
        on[1, c] = 0.0
    for k in range(-(-m // GROUP) * GROUP):
        for c in range(nk):
            proj[k, c] = 0.0
    for i0 in range(0, n, BLOCK):
        i1 = min(i0 + BLOCK, n)
        nb = i1 - i0
        pa = psi[0, i0:i1]
        pb = psi[1, i0:i1]
        Q0, Q1, Q2, Q3 = P0[i0:i1], P1[i0:i1], P2[i0:i1], P3[i0:i1]
        Q4, Q5, Q6, Q7 = P4[i0:i1], P5[i0:i1], P6[i0:i1], P7[i0:i1]
        for i in range(nb):
            pa[i] = w0 * Q0[i] + w1 * Q1[i] + w2 * Q2[i] + w3 * Q3[i]
            pb[i] = w4 * Q4[i] + w5 * Q5[i] + w6 * Q6[i] + w7 * Q7[i]
        copy_rows(droppers.rows, order, lo, m, i0, nb, rb)
        gb = modal.g[i0:i1]
        cqb = modal.c_q[i0:i1]
        cqdb = modal.c_qd[i0:i1]
        for c in range(nk):
            s_a, s_b = predict_block(
                cqb, cqdb, gb, bs.q[c, i0:i1], bs.qd[c, i0:i1], bs.qdd[c, i0:i1], pa, pb, hb, nb
            )
            on[0, c] += s_a
            on[1, c] += s_b
            project_rows(rb, m, hb, nb, proj, c)


@njit(cache=True, fastmath=True)
def update_block(cqb, cqdb, gb, qc, qdc, qddc, lb, nb, dt):
    """Newmark update of one candidate's block with its load ``lb``: ``q' = h + g load``,
    ``qdd' = a0 (q' - q) - a2 qd - qdd``, ``qd' = qd + dt/2 (qdd + qdd')``."""
    a0 = 4.0 / (dt * dt)
    a2 = 4.0 / dt
    hdt = 0.5 * dt
    for i in range(nb):
        qi = qc[i]
        qdi = qdc[i]
        qddi = qddc[i]
        hi = cqb[i] * qi + cqdb[i] * qdi + gb[i] * qddi
        qn = hi + gb[i] * lb[i]
        qddn = a0 * (qn - qi) - a2 * qdi - qddi
        qdc[i] = qdi + hdt * (qddi + qddn)
        qddc[i] = qddn
        qc[i] = qn


@njit(cache=True, fastmath=True)
def load_block(pa, pb, fa, fb, rb, fu, c, n_loaded, lb, nb):
    """One candidate's generalised load on a block, ``F_A psi_A + F_B psi_B + sum_j f_j d_j``
    (N/sqrt(kg)) in dropper order, skipping zero forces."""
    for i in range(nb):
        lb[i] = fa * pa[i] + fb * pb[i]
    for j in range(n_loaded):
        f = fu[j, c]
        if f != 0.0:
            r = rb[j]
            for i in range(nb):
                lb[i] += f * r[i]


@njit(cache=True, fastmath=True)
def update_batch(modal, droppers, wires, arms, bs, psi, lo, loaded, n_loaded, fu, fc, dt, sa,
                 work, up):  # fmt: skip
    """Newmark update of all modes of every candidate with its solved forces, then the
    steady-arm uplift ``up[j, c] = Phi[row_sa] . q'`` (m) of arm ``sa[0] + j`` for
    ``j < sa[1] - sa[0]``.

    ``fc`` (K, 2) contact forces; ``fu[j, c]`` the force of dropper ``lo + loaded[j]`` (N,
    zero where the candidate does not monitor it). Per candidate the load is the single run's
    ``F_A psi_A + F_B psi_B + sum_k f_k d_k`` in dropper order, skipping zero forces
    (:func:`load_block`), then :func:`update_block`. Blocks of modes as :func:`predict_batch`.
    """
    nk, n = bs.q.shape
    lb = work.load
    rb = work.rows
    ab = work.arm_rows
    s0 = sa[0]
    n_arms = sa[1] - sa[0]
    for j in range(-(-n_arms // GROUP) * GROUP):
        for c in range(nk):
            up[j, c] = 0.0
    for i0 in range(0, n, BLOCK):
        i1 = min(i0 + BLOCK, n)
        nb = i1 - i0
        pa = psi[0, i0:i1]
        pb = psi[1, i0:i1]
        for j in range(n_loaded):
            src = droppers.rows[lo + loaded[j], i0:i1]
            r = rb[j]
            for i in range(nb):
                r[i] = src[i]
        copy_rows(wires.shapes, arms.row, s0, n_arms, i0, nb, ab)
        gb = modal.g[i0:i1]
        cqb = modal.c_q[i0:i1]
        cqdb = modal.c_qd[i0:i1]
        for c in range(nk):
            load_block(pa, pb, fc[c, 0], fc[c, 1], rb, fu, c, n_loaded, lb, nb)
            qc = bs.q[c, i0:i1]
            update_block(cqb, cqdb, gb, qc, bs.qd[c, i0:i1], bs.qdd[c, i0:i1], lb, nb, dt)
            project_rows(ab, n_arms, qc, nb, up, c)


@njit(cache=True)
def steady_arm_range(arms, x, window):
    """Steady arms ``[lo, hi)`` with ``|x_sa - x| <= window`` (m), as the single run's."""
    nsa = arms.x.shape[0]
    lo = 0
    while lo < nsa and arms.x[lo] < x - window:
        lo += 1
    hi = lo
    while hi < nsa and arms.x[hi] <= x + window:
        hi += 1
    return lo, hi


@njit(cache=True)
def _wires_of(w, uz_static, beta_static):
    return kd.ContactWires(
        w.wire_start, w.node_x, w.node_h, w.zref, uz_static, beta_static, w.row_uz,
        w.row_beta, w.shapes, w.rf_ptr, w.rf_neighbour, w.rf_block,
    )  # fmt: skip


@njit(cache=True)
def _droppers_of(d, elongation_static, force_off, slack_static):
    return kd.Droppers(
        d.rows, d.flexibility, d.x, d.kappa, elongation_static, force_off, slack_static,
        d.rf_contact_lo, d.rf_contact,
    )  # fmt: skip


@njit(cache=True)
def _point_of(p, z_static):
    return kd.ContactPoint(p.element, p.rows, p.weights, z_static)


@njit(cache=True)
def _panto_of(p, h_ref):
    return kd.Pantograph(
        p.k_eff_inv, p.M, p.C, p.static_force, p.kc, h_ref, p.integrated, p.prescribed_force
    )


@njit(cache=True)
def _pred_of(p, pan):
    """The single run's predictor tuple with candidate's pantograph rows ``pan`` (5, 3):
    free, gain, rhs, gap (2), contact projections (2)."""
    return kd.Predictor(p.h, p.psi, pan[4, :2], p.dropper, pan[0], pan[1], pan[2], pan[3, :2])


@njit(cache=True)
def _flex_of(f, off):
    return kd.StepFlexibility(
        f.contact, f.dropper_contact[off:], f.gram, f.gram_element, f.couple, f.couple_element,
        f.residual,
    )  # fmt: skip


@njit(cache=True)
def _state_of(bs, c, empty):
    return kd.StateArrays(
        empty, empty, empty, bs.z[c], bs.zd[c], bs.zdd[c], bs.contact[c], bs.slack[c],
        bs.window[c], bs.slack_count[c],
    )  # fmt: skip


@njit(cache=True)
def batch_time_loop(modal, wires, droppers, arms, panto, run, per, bs, out, work):
    """Advance the K candidates of ``bs`` by ``run.n_steps`` steps; per candidate the number
    of steps whose active set did not settle goes to ``out.n_fail[c]``.

    ``per`` = :class:`fem.kernel_data.BatchStatic` (each candidate's static arrays),
    ``bs`` = :class:`fem.kernel_data.BatchState`, ``out`` = :class:`fem.kernel_data.BatchOutputs`,
    ``work`` = :class:`fem.kernel_data.BatchWork` (the single run's scratch plus the batch's).
    """
    point, flex, pred, sys, upd = work.point, work.flex, work.pred, work.active, work.update
    psi, on, proj, pan = work.psi, work.on, work.proj, work.panto
    forces, actives, up, loaded, fu = (
        work.forces, work.actives, work.uplift, work.loaded, work.fu
    )  # fmt: skip
    nk = bs.q.shape[0]
    dt = run.dt
    los = np.zeros(nk, dtype=np.int64)
    ms = np.zeros(nk, dtype=np.int64)
    its = np.zeros(nk, dtype=np.int64)
    fc = np.zeros((nk, 2))
    sa = np.zeros(2, dtype=np.int64)
    empty = np.zeros(0)
    nsa = arms.x.shape[0]
    for s in range(run.n_steps):
        x = run.x[run.first_step + s + 1]
        lo_u = droppers.x.shape[0]
        hi_u = 0
        for c in range(nk):
            locate_contact(
                _wires_of(wires, per.uz_static[c], per.beta_static[c]), x,
                _point_of(point, per.point_z[c]),
            )  # fmt: skip
            drop_c = _droppers_of(
                droppers, per.elongation_static[c], per.force_off[c], per.slack_static[c]
            )
            lo, m = dropper_window(drop_c, bs.slack[c], bs.window[c], x, run)
            los[c] = lo
            ms[c] = m
            if m > 0:
                lo_u = min(lo_u, lo)
                hi_u = max(hi_u, lo + m)
        m_u = max(hi_u - lo_u, 0)
        if m_u == 0:
            lo_u = 0
        if point.element[0] != flex.gram_element[0] or point.element[1] != flex.gram_element[1]:
            out.stats[4] += 1
        step_flexibility(modal, wires, droppers, point, lo_u, m_u, flex)
        predict_batch(modal, wires, droppers, point, bs, lo_u, m_u, psi, work, on, proj)
        for c in range(nk):
            lo = los[c]
            m = ms[c]
            off = lo - lo_u if m > 0 else 0
            for k in range(m):
                pred.dropper[k] = proj[off + k, c]
            pan[c, 4, 0] = on[0, c]
            pan[c, 4, 1] = on[1, c]
            pred_c = _pred_of(pred, pan[c])
            state_c = _state_of(bs, c, empty)
            point_c = _point_of(point, per.point_z[c])
            panto_c = _panto_of(panto, per.h_ref[c])
            predict_pantograph(panto_c, state_c, point_c, dt, pred_c)
            drop_c = _droppers_of(
                droppers, per.elongation_static[c], per.force_off[c], per.slack_static[c]
            )
            sys_c = kd.ActiveSet(sys.matrix, sys.rhs, forces[c], actives[c])
            it, failed = solve_active_reduced(
                drop_c, panto_c, state_c, pred_c, _flex_of(flex, off), lo, m, run.max_iter,
                sys_c, work.index,
            )  # fmt: skip
            out.n_fail[c] += failed
            its[c] = it
            fc[c, 0] = forces[c, 0]
            fc[c, 1] = forces[c, 1]
        # the dropper forces of the union window; rows that no candidate loads are skipped
        n_loaded = 0
        for k in range(m_u):
            d = lo_u + k
            nonzero = False
            for c in range(nk):
                if ms[c] > 0 and los[c] <= d and d < los[c] + ms[c]:
                    if forces[c, 2 + d - los[c]] != 0.0:
                        nonzero = True
            if nonzero:
                loaded[n_loaded] = k
                for c in range(nk):
                    f = 0.0
                    if ms[c] > 0 and los[c] <= d and d < los[c] + ms[c]:
                        f = forces[c, 2 + d - los[c]]
                    fu[n_loaded, c] = f
                n_loaded += 1
        sa_lo, sa_hi = steady_arm_range(arms, x, run.window_steady_arm)
        sa[0] = sa_lo
        sa[1] = sa_hi
        out.stats[0] += 1
        out.stats[1] += m_u
        out.stats[2] += n_loaded
        out.stats[3] += sa_hi - sa_lo
        update_batch(modal, droppers, wires, arms, bs, psi, lo_u, loaded, n_loaded, fu, fc,
                     dt, sa, work, up)  # fmt: skip
        for c in range(nk):
            lo = los[c]
            m = ms[c]
            off = lo - lo_u if m > 0 else 0
            for j in range(nsa):
                out.uplift_sa[c, s, j] = up[j - sa_lo, c] if (j >= sa_lo and j < sa_hi) else np.nan
            pred_c = _pred_of(pred, pan[c])
            state_c = _state_of(bs, c, empty)
            sys_c = kd.ActiveSet(sys.matrix, sys.rhs, forces[c], actives[c])
            update_pantograph(_panto_of(panto, per.h_ref[c]), state_c, pred_c, sys_c, dt, upd)
            out_c = kd.Outputs(
                out.force[c], out.z[c], out.wire_z[c], out.uplift_sa[c], out.n_slack[c],
                out.n_iter[c],
            )  # fmt: skip
            record_step(droppers, state_c, _point_of(point, per.point_z[c]), pred_c,
                        _flex_of(flex, off), sys_c, lo, m, its[c], s, out_c)  # fmt: skip
