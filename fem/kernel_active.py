"""The active-set solve of one candidate's step on its unknown forces only (numba).

The single run's :func:`fem.kernel_stages.solve_active_set` solves the full system of the
``m + 2`` forces (contacts A, B, the ``m`` monitored droppers) although the forces of an open
contact (0) and of a taut dropper (``force_off``, 0 unless statically slack) are known: their
rows are the identity. Here the known forces go to the right-hand side and the dense solve
runs over the active contacts and slack droppers only (typically the 2 contacts instead of
``m + 2 ~ 13`` unknowns). The laws, the active-set updates and the result are those of
``solve_active_set``; the forces differ by rounding (another elimination order).
"""

from __future__ import annotations

from numba import njit

from fem.kernel_algebra import solve_dense
from fem.kernel_stages import finish_forces, start_active_set, update_active_set

__all__ = ["solve_active_reduced"]


@njit(cache=True)
def _coefficient(a, b, kc, gain, G, Gdc, Gdd, kappa, lo):
    """Entry (a, b) of the full system of ``solve_active_set`` (row a active): contact rows
    ``F_w + kc (G_w0 - gain) F_A + kc (G_w1 - gain) F_B + kc sum_k G_kw f_k``, dropper rows
    ``f_k - kappa_k (G_kA F_A + G_kB F_B + sum_k' G_kk' f_k')`` (-, N/N)."""
    if a < 2:
        if b < 2:
            v = kc * (G[a, b] - gain)
            return v + 1.0 if a == b else v
        return kc * Gdc[b - 2, a]
    k = a - 2
    kap = kappa[lo + k]
    if b < 2:
        return -kap * Gdc[k, b]
    v = -kap * Gdd[lo + k, lo + b - 2]
    return v + 1.0 if a == b else v


@njit(cache=True)
def solve_active_reduced(droppers, panto, state, pred, flex, lo, m, max_iter, sys, index):
    """Contact forces and dropper slack corrections (N), as
    :func:`fem.kernel_stages.solve_active_set` (same laws, same active-set iteration, same
    outputs in ``sys``), solving only for the unknown forces. ``index`` (2, m + 2) int64
    scratch: the unknowns' numbers and each force's position among them (-1: known).
    Returns (iterations, 1 if ``max_iter`` was hit else 0)."""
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
    unknown = index[0]
    place = index[1]
    nu = m + 2
    start_active_set(state, lo, m, sys)
    it = 0
    failed = 0
    while True:
        it += 1
        # the known forces, and the unknowns: active contacts, slack droppers
        na = 0
        for a in range(nu):
            place[a] = -1
            if a < 2 and not integrated:
                F[a] = panto.prescribed_force[a]
            elif not act[a]:
                F[a] = 0.0 if a < 2 else c_off[lo + a - 2]
            else:
                unknown[na] = a
                place[a] = na
                na += 1
        for r in range(na):
            a = unknown[r]
            if a < 2:
                acc = kc * (base0 if a == 0 else base1)
            else:
                acc = (
                    kappa[lo + a - 2] * (e_s[lo + a - 2] + pred.dropper[a - 2]) + c_off[lo + a - 2]
                )
            for b in range(nu):
                v = _coefficient(a, b, kc, gain, G, Gdc, Gdd, kappa, lo)
                if place[b] >= 0:
                    A[r, place[b]] = v
                elif F[b] != 0.0:
                    acc -= v * F[b]
            rhs[r] = acc
        solve_dense(A, rhs, na)
        for r in range(na):
            F[unknown[r]] = rhs[r]
        if not update_active_set(droppers, panto, pred, flex, lo, m, sys):
            break
        if it >= max_iter:
            failed = 1
            break
    finish_forces(droppers, panto, lo, m, sys)
    return it, failed
