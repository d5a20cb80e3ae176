"""The stages of one modal Newmark step (numba), in the order :func:`time_loop` calls them.

Notation (SI units): n modes, ``q, qd, qdd`` modal coordinates (kg^0.5 m, /s, /s^2); average
acceleration Newmark with ``a0 = 4/dt^2, a1 = 2/dt, a2 = 4/dt``; per mode the step
flexibility ``g_i = 1 / (w_i^2 + a1 c_i + a0)`` (s^2) and the predictor
``h_i = g_i ((a0 + a1 c_i) q_i + (a2 + c_i) qd_i + qdd_i)``, so that the new coordinates are
``q' = h + g * sum_j psi_j F_j`` for forces ``F_j`` acting along row vectors ``psi_j``.
Rows: ``psi_A, psi_B`` the contact points (Hermite weights on 8 shape rows), ``d_k`` the
monitored droppers (``fem.kernel_data.Droppers``). One step:

1. :func:`locate_contact` -- elements under the pantograph, Hermite weights, static height;
2. :func:`dropper_window` -- which droppers are monitored;
3. :func:`step_flexibility` -- ``G = psi^T diag(g) psi`` between contact points and droppers;
4. :func:`predict` and :func:`predict_pantograph` -- the step without the unknown forces;
5. :func:`solve_active_set` -- contact forces and slack corrections with both laws exact;
6. :func:`update_modes`, :func:`update_pantograph`, :func:`record_step` -- advance and record.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fem.kernel_algebra import couple4, gram8, hermite, residual_compliance, solve_dense

__all__ = ["predictor_coefficients", "time_loop"]


@njit(cache=True, fastmath=True)
def predictor_coefficients(g, cdamp, dt):
    """``c_q = g (a0 + a1 c)`` (-) and ``c_qd = g (a2 + c)`` (s) of the predictor, per mode."""
    a0 = 4.0 / (dt * dt)
    a1 = 2.0 / dt
    a2 = 4.0 / dt
    n = g.shape[0]
    c_q = np.empty(n)
    c_qd = np.empty(n)
    for i in range(n):
        c_q[i] = g[i] * (a0 + a1 * cdamp[i])
        c_qd[i] = g[i] * (a2 + cdamp[i])
    return c_q, c_qd


@njit(cache=True)
def locate_contact(wires, x, point):
    """Element of each contact wire containing x (m), its Hermite weights, static height.

    Per wire w, element [k, k+1] with ``node_x[k] <= x < node_x[k+1]`` (searched from the
    previous step's element), ``psi_w = sum_a N_a(x) Phi[row_a]`` over the rows (uz_k, beta_k,
    uz_k+1, beta_k+1), and the static height ``z_w(x) = (1 - xi) zref_k + xi zref_k+1 +
    N . (uz_k, beta_k, uz_k+1, beta_k+1)_static`` (m). Fixed DOFs get row 0 and weight 0.
    """
    node_x = wires.node_x
    for w in range(2):
        k = point.element[w]
        last = wires.wire_start[w + 1] - 2
        while k < last and node_x[k + 1] <= x:
            k += 1
        while k > wires.wire_start[w] and node_x[k] > x:
            k -= 1
        point.element[w] = k
        N1, N2, N3, N4 = hermite(x, node_x[k], node_x[k + 1], wires.node_h[k])
        xi = (x - node_x[k]) / (node_x[k + 1] - node_x[k])
        point.z_static[w] = (
            (1.0 - xi) * wires.zref[k]
            + xi * wires.zref[k + 1]
            + N1 * wires.uz_static[k]
            + N2 * wires.beta_static[k]
            + N3 * wires.uz_static[k + 1]
            + N4 * wires.beta_static[k + 1]
        )
        point.rows[4 * w + 0] = wires.row_uz[k]
        point.rows[4 * w + 1] = wires.row_beta[k]
        point.rows[4 * w + 2] = wires.row_uz[k + 1]
        point.rows[4 * w + 3] = wires.row_beta[k + 1]
        point.weights[4 * w + 0] = N1
        point.weights[4 * w + 1] = N2
        point.weights[4 * w + 2] = N3
        point.weights[4 * w + 3] = N4
    for j in range(8):
        if point.rows[j] < 0:
            point.rows[j] = 0
            point.weights[j] = 0.0


@njit(cache=True)
def dropper_window(droppers, slack, window, x, run):
    """Advance the monitored dropper range ``window = [lo, hi)`` to pantograph position x (m).

    A dropper enters when ``x_d <= x + window_ahead`` and leaves when ``x_d < x -
    window_behind`` *and* its slack state is back to the static one (a slack dropper is never
    released). Returns (lo, number monitored).
    """
    lo = window[0]
    hi = window[1]
    nd = droppers.x.shape[0]
    while hi < nd and droppers.x[hi] <= x + run.window_ahead:
        hi += 1
    while (
        lo < hi
        and droppers.x[lo] < x - run.window_behind
        and slack[lo] == droppers.slack_static[lo]
    ):
        lo += 1
    window[0] = lo
    window[1] = hi
    return lo, hi - lo


@njit(cache=True, fastmath=True)
def step_flexibility(modal, wires, droppers, point, lo, m, flex):
    """Step flexibilities (m/N) of the contact points and the m droppers from ``lo``.

    ``G_ww' = psi_w^T diag(g) psi_w' + N_w^T R N_w'`` (``R`` the banded residual flexibility
    of the truncated modes between wire nodes), ``G_kw = d_k^T diag(g) psi_w`` (+ the dropper
    residual flexibility within its band). ``psi_w^T diag(g) psi_w'`` is assembled from the
    8 x 8 Gram matrix of the element rows and ``d_k^T diag(g) psi_w`` from the 4 Gram sums of
    the dropper with the wire's rows, recomputed only when the pantograph enters a new element.
    """
    shapes = wires.shapes
    rows = point.rows
    weights = point.weights
    element = point.element
    g = modal.g
    P0, P1, P2, P3 = shapes[rows[0]], shapes[rows[1]], shapes[rows[2]], shapes[rows[3]]
    P4, P5, P6, P7 = shapes[rows[4]], shapes[rows[5]], shapes[rows[6]], shapes[rows[7]]
    if element[0] != flex.gram_element[0] or element[1] != flex.gram_element[1]:
        gram8(g, P0, P1, P2, P3, P4, P5, P6, P7, flex.gram)
        flex.gram_element[0] = element[0]
        flex.gram_element[1] = element[1]
    couple = flex.couple
    for k in range(m):
        d = lo + k
        if flex.couple_element[d, 0] != element[0]:
            couple4(g, droppers.rows[d], P0, P1, P2, P3, couple[d, 0:4])
            flex.couple_element[d, 0] = element[0]
        if flex.couple_element[d, 1] != element[1]:
            couple4(g, droppers.rows[d], P4, P5, P6, P7, couple[d, 4:8])
            flex.couple_element[d, 1] = element[1]
        to_a = 0.0
        to_b = 0.0
        for a in range(4):
            to_a += weights[a] * couple[d, a]
            to_b += weights[4 + a] * couple[d, 4 + a]
        flex.dropper_contact[k, 0] = to_a
        flex.dropper_contact[k, 1] = to_b
    gram = flex.gram
    g_aa = 0.0
    g_ab = 0.0
    g_bb = 0.0
    for a in range(4):
        for b in range(4):
            g_aa += weights[a] * gram[a, b] * weights[b]
            g_ab += weights[a] * gram[a, 4 + b] * weights[4 + b]
            g_bb += weights[4 + a] * gram[4 + a, 4 + b] * weights[4 + b]
    if wires.rf_ptr.shape[0] > 1:  # quasi-static residual flexibility of the truncated modes
        residual_compliance(
            wires.rf_ptr, wires.rf_neighbour, wires.rf_block, element, weights, flex.residual
        )
        g_aa += flex.residual[0, 0]
        g_ab += flex.residual[0, 1]
        g_bb += flex.residual[1, 1]
    flex.contact[0, 0] = g_aa
    flex.contact[0, 1] = g_ab
    flex.contact[1, 0] = g_ab
    flex.contact[1, 1] = g_bb
    rdc = droppers.rf_contact
    width = rdc.shape[2]
    if width > 0:  # residual flexibility dropper <-> contact points
        for k in range(m):
            d = lo + k
            for w in range(2):
                acc = 0.0
                for a in range(2):
                    j = element[w] + a - droppers.rf_contact_lo[d, w]
                    if j >= 0 and j < width:
                        acc += weights[4 * w + 2 * a] * rdc[d, w, j, 0]
                        acc += weights[4 * w + 2 * a + 1] * rdc[d, w, j, 1]
                flex.dropper_contact[k, w] += acc


@njit(cache=True, fastmath=True)
def predict(modal, wires, droppers, state, point, lo, m, pred):
    """Predictor ``h = c_q q + c_qd qd + g qdd`` (kg^0.5 m), the contact row vectors
    ``psi_w = sum_a N_a Phi[row_a]`` (1/sqrt(kg)) and the projections ``psi_w . h`` and
    ``d_k . h`` (m): the wire and dropper displacements the step makes without new forces."""
    shapes = wires.shapes
    rows = point.rows
    wt = point.weights
    P0, P1, P2, P3 = shapes[rows[0]], shapes[rows[1]], shapes[rows[2]], shapes[rows[3]]
    P4, P5, P6, P7 = shapes[rows[4]], shapes[rows[5]], shapes[rows[6]], shapes[rows[7]]
    w0, w1, w2, w3 = wt[0], wt[1], wt[2], wt[3]
    w4, w5, w6, w7 = wt[4], wt[5], wt[6], wt[7]
    q = state.q
    qd = state.qd
    qdd = state.qdd
    g = modal.g
    c_q = modal.c_q
    c_qd = modal.c_qd
    h = pred.h
    psi_a = pred.psi[0]
    psi_b = pred.psi[1]
    on_a = 0.0
    on_b = 0.0
    for i in range(q.shape[0]):
        hi = c_q[i] * q[i] + c_qd[i] * qd[i] + g[i] * qdd[i]
        pa = w0 * P0[i] + w1 * P1[i] + w2 * P2[i] + w3 * P3[i]
        pb = w4 * P4[i] + w5 * P5[i] + w6 * P6[i] + w7 * P7[i]
        h[i] = hi
        psi_a[i] = pa
        psi_b[i] = pb
        on_a += pa * hi
        on_b += pb * hi
    pred.contact[0] = on_a
    pred.contact[1] = on_b
    for k in range(m):
        row = droppers.rows[lo + k]
        s = 0.0
        for i in range(q.shape[0]):
            s += row[i] * h[i]
        pred.dropper[k] = s


@njit(cache=True)
def predict_pantograph(panto, state, point, dt, pred):
    """Pantograph predictor: after the step ``z = free + gain * (F_A + F_B)`` (m), from
    ``K_eff z' = M (a0 z + a2 zd + zdd) + C (a1 z + zd) + f_static e_3 - (F_A + F_B) e_1``;
    and the head-wire gaps without new forces ``h_ref + free_0 - z_static_w - psi_w . h`` (m)."""
    a0 = 4.0 / (dt * dt)
    a1 = 2.0 / dt
    a2 = 4.0 / dt
    free = pred.panto_free
    gain = pred.panto_gain
    ap0 = 0.0
    ap1 = 0.0
    ap2 = 0.0
    bp0 = 0.0
    bp1 = 0.0
    bp2 = 0.0
    if panto.integrated:
        z = state.z
        zd = state.zd
        zdd = state.zdd
        r = pred.panto_rhs
        for a in range(3):
            acc = 0.0
            for b in range(3):
                acc += panto.M[a, b] * (a0 * z[b] + a2 * zd[b] + zdd[b])
                acc += panto.C[a, b] * (a1 * z[b] + zd[b])
            r[a] = acc
        r[2] += panto.static_force
        kinv = panto.k_eff_inv
        ap0 = kinv[0, 0] * r[0] + kinv[0, 1] * r[1] + kinv[0, 2] * r[2]
        ap1 = kinv[1, 0] * r[0] + kinv[1, 1] * r[1] + kinv[1, 2] * r[2]
        ap2 = kinv[2, 0] * r[0] + kinv[2, 1] * r[1] + kinv[2, 2] * r[2]
        bp0 = -kinv[0, 0]
        bp1 = -kinv[1, 0]
        bp2 = -kinv[2, 0]
    free[0] = ap0
    free[1] = ap1
    free[2] = ap2
    gain[0] = bp0
    gain[1] = bp1
    gain[2] = bp2
    pred.gap_free[0] = panto.h_ref + ap0 - point.z_static[0] - pred.contact[0]
    pred.gap_free[1] = panto.h_ref + ap0 - point.z_static[1] - pred.contact[1]


@njit(cache=True)
def solve_active_set(droppers, panto, state, point, pred, flex, lo, m, max_iter, sys):
    """Contact forces and dropper slack corrections (N) with both laws exact after the step.

    Unknowns ``F_A, F_B`` and ``f_k`` (monitored dropper k). Contact w active:
    ``F_w = kc (z_head - z_w)`` with ``z_head = h_ref + free_0 + gain_0 (F_A + F_B)`` and
    ``z_w = z_static_w + psi_w . h + G_wA F_A + G_wB F_B + sum_k G_kw f_k``; inactive:
    ``F_w = 0``. Dropper k slack: ``f_k = kappa_k e_k + force_off_k`` with the elongation
    ``e_k = e_static_k + d_k . h + G_kA F_A + G_kB F_B + sum_k' G_kk' f_k'``; taut:
    ``f_k = force_off_k``. The active set starts from the previous step's and is updated
    (contact opens if F_w < 0, closes if it penetrates; dropper slack if e_k < 0, taut if
    e_k > 0) until it repeats. Returns (iterations, 1 if ``max_iter`` was hit else 0);
    the forces are in ``sys.force`` (0, 1: contacts; 2 + k: droppers).
    """
    A = sys.matrix
    rhs = sys.rhs
    F = sys.force
    act = sys.active
    G = flex.contact
    Gdc = flex.dropper_contact
    Gdd = droppers.flexibility
    kappa = droppers.kappa
    e_s = droppers.elongation_static
    c_off = droppers.force_off
    kc = panto.kc
    gain = pred.panto_gain[0]
    integrated = panto.integrated
    base0 = pred.gap_free[0]
    base1 = pred.gap_free[1]
    nu = m + 2
    start_active_set(state, lo, m, sys)
    it = 0
    failed = 0
    while True:
        it += 1
        for a in range(nu):
            rhs[a] = 0.0
            for b in range(nu):
                A[a, b] = 0.0
        if integrated:
            for w in range(2):
                if act[w]:
                    A[w, 0] += kc * (G[w, 0] - gain)
                    A[w, 1] += kc * (G[w, 1] - gain)
                    A[w, w] += 1.0
                    for k in range(m):
                        A[w, 2 + k] = kc * Gdc[k, w]
                    rhs[w] = kc * (base0 if w == 0 else base1)
                else:
                    A[w, w] = 1.0
        else:
            A[0, 0] = 1.0
            A[1, 1] = 1.0
            rhs[0] = panto.prescribed_force[0]
            rhs[1] = panto.prescribed_force[1]
        for k in range(m):
            a = 2 + k
            if act[a]:
                kap = kappa[lo + k]
                A[a, 0] = -kap * Gdc[k, 0]
                A[a, 1] = -kap * Gdc[k, 1]
                for k2 in range(m):
                    A[a, 2 + k2] = -kap * Gdd[lo + k, lo + k2]
                A[a, a] += 1.0
                rhs[a] = kap * (e_s[lo + k] + pred.dropper[k]) + c_off[lo + k]
            else:
                A[a, a] = 1.0
                rhs[a] = c_off[lo + k]
        for a in range(nu):
            F[a] = rhs[a]
        solve_dense(A, F, nu)
        if not update_active_set(droppers, panto, pred, flex, lo, m, sys):
            break
        if it >= max_iter:
            failed = 1
            break
    finish_forces(droppers, panto, lo, m, sys)
    return it, failed


@njit(cache=True)
def start_active_set(state, lo, m, sys):
    """The active set an active-set solve starts from: the previous step's contacts and the
    monitored droppers' slack state (``sys.active``: 0, 1 contacts, 2 + k droppers)."""
    act = sys.active
    act[0] = state.contact[0]
    act[1] = state.contact[1]
    for k in range(m):
        act[2 + k] = state.slack[lo + k]


@njit(cache=True)
def update_active_set(droppers, panto, pred, flex, lo, m, sys):
    """Check the laws with the forces in ``sys.force`` and update ``sys.active``: a contact in
    tension (F < 0) opens, an open one whose gap closes (penetration > 0) closes; a slack
    dropper whose elongation turns positive goes taut, a taut one whose elongation turns
    negative goes slack. Returns whether any changed (the active-set solves' one law check)."""
    F = sys.force
    act = sys.active
    G = flex.contact
    Gdc = flex.dropper_contact
    Gdd = droppers.flexibility
    e_s = droppers.elongation_static
    gain = pred.panto_gain[0]
    changed = False
    total = F[0] + F[1]
    if panto.integrated:
        for w in range(2):
            base = pred.gap_free[0] if w == 0 else pred.gap_free[1]
            pen = base + gain * total - G[w, 0] * F[0] - G[w, 1] * F[1]
            for k in range(m):
                pen -= Gdc[k, w] * F[2 + k]
            if act[w] and F[w] < 0.0:
                act[w] = 0
                changed = True
            elif (not act[w]) and pen > 0.0:
                act[w] = 1
                changed = True
    for k in range(m):
        a = 2 + k
        e = e_s[lo + k] + pred.dropper[k] + Gdc[k, 0] * F[0] + Gdc[k, 1] * F[1]
        for k2 in range(m):
            e += Gdd[lo + k, lo + k2] * F[2 + k2]
        if act[a] and e > 0.0:
            act[a] = 0
            changed = True
        elif (not act[a]) and e < 0.0:
            act[a] = 1
            changed = True
    return changed


@njit(cache=True)
def finish_forces(droppers, panto, lo, m, sys):
    """The known forces of the final active set: 0 (N) at an open contact, ``force_off`` at a
    taut dropper (its slack correction)."""
    F = sys.force
    act = sys.active
    if panto.integrated:
        for w in range(2):
            if not act[w]:
                F[w] = 0.0
    for k in range(m):
        if not act[2 + k]:
            F[2 + k] = droppers.force_off[lo + k]


@njit(cache=True, fastmath=True)
def update_modes(modal, droppers, state, pred, sys, lo, m, dt, work):
    """Newmark update of all modes with the solved forces:
    ``q' = h + g (F_A psi_A + F_B psi_B + sum_k f_k d_k)``, ``qdd' = a0 (q' - q) - a2 qd - qdd``,
    ``qd' = qd + dt/2 (qdd + qdd')``."""
    a0 = 4.0 / (dt * dt)
    a2 = 4.0 / dt
    hdt = 0.5 * dt
    F = sys.force
    fa = F[0]
    fb = F[1]
    psi_a = pred.psi[0]
    psi_b = pred.psi[1]
    load = work.load
    n = state.q.shape[0]
    for i in range(n):  # generalised load: contacts, then the slack corrections
        load[i] = fa * psi_a[i] + fb * psi_b[i]
    for k in range(m):
        fk = F[2 + k]
        if fk != 0.0:
            row = droppers.rows[lo + k]
            for i in range(n):
                load[i] += fk * row[i]
    q = state.q
    qd = state.qd
    qdd = state.qdd
    g = modal.g
    h = pred.h
    for i in range(n):
        qn = h[i] + g[i] * load[i]
        qddn = a0 * (qn - q[i]) - a2 * qd[i] - qdd[i]
        qd[i] = qd[i] + hdt * (qdd[i] + qddn)
        qdd[i] = qddn
        q[i] = qn


@njit(cache=True, fastmath=True)
def steady_arm_uplift(wires, arms, state, x, run, work, out_row):
    """Dynamic uplift ``Phi[row_sa] . q`` (m) of the steady arms with ``|x_sa - x| <=
    window_steady_arm`` after the step; NaN for the others."""
    nsa = arms.x.shape[0]
    lo = 0
    while lo < nsa and arms.x[lo] < x - run.window_steady_arm:
        lo += 1
    hi = lo
    while hi < nsa and arms.x[hi] <= x + run.window_steady_arm:
        hi += 1
    q = state.q
    for j in range(lo, hi):
        row = wires.shapes[arms.row[j]]
        acc = 0.0
        for i in range(q.shape[0]):
            acc += row[i] * q[i]
        work.uplift[j] = acc
    for j in range(nsa):
        out_row[j] = work.uplift[j] if (j >= lo and j < hi) else np.nan


@njit(cache=True)
def update_pantograph(panto, state, pred, sys, dt, work):
    """Pantograph after the step: ``z' = free + gain (F_A + F_B)``, then Newmark rates
    ``zdd' = a0 (z' - z) - a2 zd - zdd``, ``zd' = zd + dt/2 (zdd + zdd')``."""
    if not panto.integrated:
        return
    a0 = 4.0 / (dt * dt)
    a2 = 4.0 / dt
    total = sys.force[0] + sys.force[1]
    z = state.z
    zd = state.zd
    zdd = state.zdd
    z_new = work.z_new
    for b in range(3):
        z_new[b] = pred.panto_free[b] + pred.panto_gain[b] * total
    for b in range(3):
        zddn = a0 * (z_new[b] - z[b]) - a2 * zd[b] - zdd[b]
        zd[b] = zd[b] + 0.5 * dt * (zdd[b] + zddn)
        zdd[b] = zddn
        z[b] = z_new[b]


@njit(cache=True)
def record_step(droppers, state, point, pred, flex, sys, lo, m, it, s, out):
    """Keep the active set in the state (counting taut -> slack transitions) and write step
    s's outputs: contact forces (N), pantograph z (m), wire height at the contact point after
    the step ``z_static_w + psi_w . q'`` (m, exact: ``psi_w . h + sum_j G_wj F_j``), the number
    of slack droppers and of active-set iterations."""
    act = sys.active
    F = sys.force
    state.contact[0] = act[0]
    state.contact[1] = act[1]
    n_slack = 0
    for k in range(m):
        d = lo + k
        if act[2 + k] and state.slack[d] == 0:
            state.slack_count[d] += 1
        state.slack[d] = act[2 + k]
        n_slack += act[2 + k]
    G = flex.contact
    y_a = pred.contact[0] + G[0, 0] * F[0] + G[0, 1] * F[1]
    y_b = pred.contact[1] + G[0, 1] * F[0] + G[1, 1] * F[1]
    for k in range(m):
        y_a += flex.dropper_contact[k, 0] * F[2 + k]
        y_b += flex.dropper_contact[k, 1] * F[2 + k]
    out.force[s, 0] = F[0]
    out.force[s, 1] = F[1]
    out.z[s, 0] = state.z[0]
    out.z[s, 1] = state.z[1]
    out.z[s, 2] = state.z[2]
    out.wire_z[s, 0] = point.z_static[0] + y_a
    out.wire_z[s, 1] = point.z_static[1] + y_b
    out.n_slack[s] = n_slack
    out.n_iter[s] = it


@njit(cache=True)
def time_loop(modal, wires, droppers, arms, panto, run, state, out, work):
    """Advance ``state`` by ``run.n_steps`` steps (see the module doc); returns the number of
    steps whose active set did not settle within ``run.max_iter`` iterations.

    ``work`` = (ContactPoint, StepFlexibility, Predictor, ActiveSet, Update) scratch.
    """
    point, flex, pred, sys, upd = work
    dt = run.dt
    n_fail = 0
    for s in range(run.n_steps):
        x = run.x[run.first_step + s + 1]
        locate_contact(wires, x, point)
        lo, m = dropper_window(droppers, state.slack, state.window, x, run)
        step_flexibility(modal, wires, droppers, point, lo, m, flex)
        predict(modal, wires, droppers, state, point, lo, m, pred)
        predict_pantograph(panto, state, point, dt, pred)
        it, failed = solve_active_set(
            droppers, panto, state, point, pred, flex, lo, m, run.max_iter, sys
        )
        n_fail += failed
        update_modes(modal, droppers, state, pred, sys, lo, m, dt, upd)
        steady_arm_uplift(wires, arms, state, x, run, upd, out.uplift_sa[s])
        update_pantograph(panto, state, pred, sys, dt, upd)
        record_step(droppers, state, point, pred, flex, sys, lo, m, it, s, out)
    return n_fail
