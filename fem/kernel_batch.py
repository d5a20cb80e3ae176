"""Batched modal time loop (numba): K candidate geometries advanced together over one basis.

The candidates of a batch share the basis and everything that depends only on the pantograph
position: the Newmark coefficients ``g, c_q, c_qd``, the contact point (element, Hermite
weights, the contact row vectors ``psi_A, psi_B``), the dropper and steady-arm rows, the Gram
sums of the step flexibility and the pantograph matrices. Per candidate: the static wire
height and slope at the nodes, the dropper static elongations (and their slack state in the
static state), the head height ``h_ref``, and the dynamic state. The modal state is stored
mode-major, ``q[i, c]`` (n, K), so one pass over the modes reads each shared row value once
and updates all K candidates with it (the loop over candidates innermost, contiguous).

Per candidate the scalar stages are those of the single run (``fem.kernel_stages``:
``locate_contact`` for its static height, ``dropper_window``, ``predict_pantograph``,
``solve_active_set``, ``update_pantograph``, ``record_step``), called on views of that
candidate's arrays; its own contact set, slack state, window and counts. The step
flexibility is the single run's ``step_flexibility`` over the union of the candidates'
windows (its entries depend only on the dropper and the element, not on the window).

Arithmetic order: the passes over the modes are compiled without ``fastmath``, so each
candidate's sums over the modes run in mode order, elementwise across candidates: a
candidate's bits do not depend on K or on its place in the batch. The single run's kernel
reduces with ``fastmath`` (vectorised, reassociated), so a candidate differs from its single
run by rounding (``tests/test_batched_kernel.py`` asserts 1e-9 N on the filtered force).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fem import kernel_data as kd
from fem.kernel_stages import (
    dropper_window,
    locate_contact,
    predict_pantograph,
    record_step,
    solve_active_set,
    step_flexibility,
    update_pantograph,
)

__all__ = ["batch_time_loop"]


@njit(cache=True)
def predict_batch(modal, wires, droppers, point, bs, lo, m, psi, h_buf, on, proj):
    """Shared contact rows ``psi_w`` (n,) and per candidate c the predictor
    ``h_c = c_q q_c + c_qd qd_c + g qdd_c`` projected on them, ``on[c, w] = psi_w . h_c`` (m),
    and on the dropper rows ``lo .. lo + m``, ``proj[k, c] = d_{lo+k} . h_c`` (m)."""
    shapes = wires.shapes
    rows = point.rows
    wt = point.weights
    P0, P1, P2, P3 = shapes[rows[0]], shapes[rows[1]], shapes[rows[2]], shapes[rows[3]]
    P4, P5, P6, P7 = shapes[rows[4]], shapes[rows[5]], shapes[rows[6]], shapes[rows[7]]
    w0, w1, w2, w3 = wt[0], wt[1], wt[2], wt[3]
    w4, w5, w6, w7 = wt[4], wt[5], wt[6], wt[7]
    q = bs.q
    qd = bs.qd
    qdd = bs.qdd
    g = modal.g
    c_q = modal.c_q
    c_qd = modal.c_qd
    drows = droppers.rows
    n, nk = q.shape
    psi_a = psi[0]
    psi_b = psi[1]
    for c in range(nk):
        on[0, c] = 0.0
        on[1, c] = 0.0
    for k in range(m):
        for c in range(nk):
            proj[k, c] = 0.0
    for i in range(n):
        pa = w0 * P0[i] + w1 * P1[i] + w2 * P2[i] + w3 * P3[i]
        pb = w4 * P4[i] + w5 * P5[i] + w6 * P6[i] + w7 * P7[i]
        psi_a[i] = pa
        psi_b[i] = pb
        gi = g[i]
        cq = c_q[i]
        cqd = c_qd[i]
        # 2-D indexing, no row views: a view in this loop costs a reference count per mode
        for c in range(nk):
            hc = cq * q[i, c] + cqd * qd[i, c] + gi * qdd[i, c]
            h_buf[c] = hc
            on[0, c] += pa * hc
            on[1, c] += pb * hc
        for k in range(m):
            r = drows[lo + k, i]
            for c in range(nk):
                proj[k, c] += r * h_buf[c]


@njit(cache=True)
def update_batch(modal, droppers, wires, arms, bs, psi, lo, loaded, n_loaded, fu, fc, dt, sa,
                 load, up):  # fmt: skip
    """Newmark update of all modes of every candidate with its solved forces, then the
    steady-arm uplift ``Phi[row_sa] . q'`` (m) for the arms ``sa[0] .. sa[1]``.

    ``fc`` (K, 2) contact forces; ``fu[j, c]`` the force of dropper ``lo + loaded[j]`` (N,
    zero where the candidate does not monitor it). Per candidate the load is the single run's
    ``F_A psi_A + F_B psi_B + sum_k f_k d_k`` in dropper order (a zero force adds nothing);
    ``q' = h + g load``, ``qdd' = a0 (q' - q) - a2 qd - qdd``, ``qd' = qd + dt/2 (qdd + qdd')``.
    """
    a0 = 4.0 / (dt * dt)
    a2 = 4.0 / dt
    hdt = 0.5 * dt
    q = bs.q
    qd = bs.qd
    qdd = bs.qdd
    g = modal.g
    c_q = modal.c_q
    c_qd = modal.c_qd
    drows = droppers.rows
    shapes = wires.shapes
    psi_a = psi[0]
    psi_b = psi[1]
    n, nk = q.shape
    for j in range(sa[0], sa[1]):
        for c in range(nk):
            up[j, c] = 0.0
    for i in range(n):
        pa = psi_a[i]
        pb = psi_b[i]
        for c in range(nk):
            load[c] = fc[c, 0] * pa + fc[c, 1] * pb
        for j in range(n_loaded):
            r = drows[lo + loaded[j], i]
            for c in range(nk):
                load[c] += fu[j, c] * r
        gi = g[i]
        cq = c_q[i]
        cqd = c_qd[i]
        for c in range(nk):
            qic = q[i, c]
            qdic = qd[i, c]
            qddic = qdd[i, c]
            hc = cq * qic + cqd * qdic + gi * qddic
            qn = hc + gi * load[c]
            qddn = a0 * (qn - qic) - a2 * qdic - qddic
            qd[i, c] = qdic + hdt * (qddic + qddn)
            qdd[i, c] = qddn
            q[i, c] = qn
        for j in range(sa[0], sa[1]):
            r = shapes[arms.row[j], i]
            for c in range(nk):
                up[j, c] += r * q[i, c]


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
def _wires_of(w, z_static, slope_static):
    return kd.ContactWires(
        w.wire_start, w.node_x, w.node_h, w.zref, z_static, slope_static, w.row_uz,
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
    psi, h_buf, on, proj, pan = work.psi, work.h, work.on, work.proj, work.panto
    forces, actives, load, up, loaded, fu = (
        work.forces, work.actives, work.load, work.uplift, work.loaded, work.fu
    )  # fmt: skip
    nk = bs.q.shape[1]
    dt = run.dt
    los = np.zeros(nk, dtype=np.int64)
    ms = np.zeros(nk, dtype=np.int64)
    its = np.zeros(nk, dtype=np.int64)
    fc = np.zeros((nk, 2))
    sa = np.zeros(2, dtype=np.int64)
    empty = np.zeros(0)
    nsa = arms.x.shape[0]
    for s in range(run.n_steps):
        x = run.x_start + run.speed * ((run.first_step + s + 1) * dt)
        lo_u = droppers.x.shape[0]
        hi_u = 0
        for c in range(nk):
            locate_contact(
                _wires_of(wires, per.z_static[c], per.slope_static[c]), x,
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
        predict_batch(modal, wires, droppers, point, bs, lo_u, m_u, psi, h_buf, on, proj)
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
            it, failed = solve_active_set(
                drop_c, panto_c, state_c, point_c, pred_c, _flex_of(flex, off), lo, m,
                run.max_iter, sys_c,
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
                     dt, sa, load, up)  # fmt: skip
        for c in range(nk):
            lo = los[c]
            m = ms[c]
            off = lo - lo_u if m > 0 else 0
            for j in range(nsa):
                out.uplift_sa[c, s, j] = up[j, c] if (j >= sa_lo and j < sa_hi) else np.nan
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
