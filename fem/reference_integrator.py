"""Reference integrator for tests: the same physics as ``fem.dynamics`` on the full FE model.

Physical coordinates (displacement ``u`` from the static state), average-acceleration Newmark on
``M u'' + C u' + K u = f`` with ``(K, M) = fem.assembly.linearised_operators(model, static)`` and
Rayleigh ``C = alpha M + beta K``, one sparse LU of ``K + 2C/dt + 4M/dt^2``. Per step the
displacement is ``u = h + sum_j X_j F_j`` with ``X_j = Keff^-1 b_j`` for the contact force
vectors (cubic Hermite weights on the element's uz, beta) and every dropper's axial vector,
and the contact forces, *all* droppers' slack corrections and the pantograph are solved together
by an active-set iteration (no window). Slow (a Python loop), exact, independent of the modal
code. The slack correction is ``T(e) - T(e_s) - k_b (e - e_s)`` with ``k_b`` the branch stiffness
of the static state (which is what the linearised K holds).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import xarray as xr
from scipy.sparse.linalg import splu

from fem.assembly import linearised_operators
from fem.pantograph import pantograph_matrices
from fem.path_geometry import path_geometry
from fem.restart import initial_contact
from fem.signal import lowpass
from fem.time_grid import time_grid

__all__ = ["simulate_reference"]


def simulate_reference(
    model,
    static,
    *,
    speed_kmh: float | None = None,
    time_step: float | None = None,
    x_start: float | None = None,
    x_end: float | None = None,
    slack: bool = True,
    max_iter: int = 50,
) -> xr.Dataset:
    """Direct Newmark simulation (see module doc); returns time, x, contact forces (N)."""
    case = model.case
    sim = case.simulation
    grid = time_grid(case, speed_kmh=speed_kmh, time_step=time_step, x_start=x_start, x_end=x_end)
    dt, v, xs, n_steps = grid.time_step, grid.speed, grid.x_start, grid.n_steps
    geo = path_geometry(model, static)
    pm = pantograph_matrices(case.pantograph)
    K, M = linearised_operators(model, static)
    C = sim.rayleigh_alpha * M + sim.rayleigh_beta * K
    a0, a1, a2 = 4.0 / dt**2, 2.0 / dt, 4.0 / dt
    t0 = time.perf_counter()
    lu = splu(sp.csc_matrix(K + a1 * C + a0 * M))
    n = K.shape[0]
    cache: dict[int, np.ndarray] = {}

    def x_of(dof: int) -> np.ndarray:
        if dof not in cache:
            e = np.zeros(n)
            e[dof] = 1.0
            cache[dof] = lu.solve(e)
        return cache[dof]

    # droppers: axial vectors b_d (generalised force of a unit tension correction is -b_d)
    nd = len(geo.d_x) if slack else 0
    B = np.zeros((n, nd))
    for d in range(nd):
        for c in range(3):
            if geo.d_dof_c[d, c] >= 0:
                B[geo.d_dof_c[d, c], d] += geo.d_n[d, c]
            if geo.d_dof_m[d, c] >= 0:
                B[geo.d_dof_m[d, c], d] -= geo.d_n[d, c]
    XB = lu.solve(B) if nd else np.zeros((n, 0))
    GBB = B.T @ XB
    bars = static.bars.dropper
    k_b = np.asarray(bars["k_axial"])[geo.d_order] if nd else np.zeros(0)
    k_t, e_s, r = geo.k_d[:nd], geo.e_s[:nd], geo.r

    def corr(e):  # generalised multiplier F_d (force = F_d * b_d) and its slope dF/de
        T = np.where(e >= 0, k_t * e, r * k_t * e)
        Ts = np.where(e_s >= 0, k_t * e_s, r * k_t * e_s)
        return -(T - Ts - k_b * (e - e_s))

    # pantograph
    pK = pm.K + a1 * pm.C + a0 * pm.M
    pKinv = np.linalg.inv(pK)
    H, F0w, z = initial_contact(geo, pm, xs)
    h_ref = H - z[0]
    zd, zdd = np.zeros(3), np.zeros(3)
    kc = pm.contact_stiffness
    # catenary initial state: at rest, accelerations consistent with the initial contact force
    u, ud = np.zeros(n), np.zeros(n)
    f0 = np.zeros(n)
    for w in range(2):
        dofs, N = geo.hermite_dofs(w, xs)
        for dof, nw in zip(dofs, N, strict=True):
            if dof >= 0:
                f0[dof] += F0w[w] * nw
    udd = splu(sp.csc_matrix(M)).solve(f0)
    Mm, Cm = M.tocsr(), C.tocsr()
    act_c = F0w > 0
    act_d = e_s < 0
    out_F = np.zeros((n_steps + 1, 2))
    out_z = np.zeros((n_steps + 1, 3))
    out_F[0], out_z[0] = F0w, z
    n_fail = 0
    for s in range(1, n_steps + 1):
        x = xs + v * s * dt
        h = lu.solve(Mm @ (a0 * u + a2 * ud + udd) + Cm @ (a1 * u + ud))
        rp = pm.M @ (a0 * z + a2 * zd + zdd) + pm.C @ (a1 * z + zd)
        rp[2] += pm.static_force
        ap = pKinv @ rp
        bp = -pKinv[:, 0]
        Xc = np.zeros((n, 2))
        Bc = []
        zs = np.zeros(2)
        for w in range(2):
            dofs, N = geo.hermite_dofs(w, x)
            bw = {int(dd): nw for dd, nw in zip(dofs, N, strict=True) if dd >= 0}
            Bc.append(bw)
            for dd, nw in bw.items():
                Xc[:, w] += nw * x_of(dd)
            zs[w] = geo.static_height(w, x)
        yh_c = np.array([sum(nw * h[dd] for dd, nw in bw.items()) for bw in Bc])
        Gcc = np.array(
            [[sum(nw * Xc[dd, j] for dd, nw in bw.items()) for j in range(2)] for bw in Bc]
        )
        Gdc = B.T @ Xc  # (nd, 2)
        yh_d = B.T @ h
        # unknowns: F_c (2), slack multipliers F_d (nd); laws with (F_c, F_d):
        #   y_c = yh_c + Gcc F_c + Gdc^T F_d ; e = e_s + yh_d + Gdc F_c + GBB F_d
        Fc = np.where(act_c, 1.0, 0.0)
        for _it in range(max_iter):
            # linear system for this active set
            A = np.zeros((2 + nd, 2 + nd))
            rhs = np.zeros(2 + nd)
            for w in range(2):
                if act_c[w]:
                    # F_w = kc (h_ref + ap0 + bp0 sum F_c - zs - y_w)
                    A[w, :2] = kc * (Gcc[w] - bp[0])
                    A[w, w] += 1.0
                    A[w, 2:] = kc * Gdc[:, w]
                    rhs[w] = kc * (h_ref + ap[0] - zs[w] - yh_c[w])
                else:
                    A[w, w] = 1.0
            slope = np.where(act_d, -(r * k_t - k_b), -(k_t - k_b))  # dF_d/de on each branch
            off = corr(np.where(act_d, -1.0, 1.0)) - slope * np.where(act_d, -1.0, 1.0)
            for d in range(nd):
                # F_d = off_d + slope_d * e_d
                A[2 + d, 2 + d] = 1.0
                A[2 + d, :2] -= slope[d] * Gdc[d]
                A[2 + d, 2:] -= slope[d] * GBB[d]
                rhs[2 + d] = off[d] + slope[d] * (e_s[d] + yh_d[d])
            sol = np.linalg.solve(A, rhs)
            Fc, Fd = sol[:2], sol[2:]
            pen = h_ref + ap[0] + bp[0] * Fc.sum() - zs - (yh_c + Gcc @ Fc + Gdc.T @ Fd)
            e = e_s + yh_d + Gdc @ Fc + GBB @ Fd
            new_c = np.where(act_c, Fc >= 0.0, pen > 0.0)
            new_d = np.where(act_d, e <= 0.0, e < 0.0)
            if np.array_equal(new_c, act_c) and np.array_equal(new_d, act_d):
                break
            act_c, act_d = new_c, new_d
        else:
            n_fail += 1
        Fc = np.where(act_c, Fc, 0.0)
        u_new = h + Xc @ Fc + XB @ Fd
        udd_new = a0 * (u_new - u) - a2 * ud - udd
        ud = ud + 0.5 * dt * (udd + udd_new)
        udd, u = udd_new, u_new
        z_new = ap + bp * Fc.sum()
        zdd_new = a0 * (z_new - z) - a2 * zd - zdd
        zd = zd + 0.5 * dt * (zdd + zdd_new)
        zdd, z = zdd_new, z_new
        out_F[s], out_z[s] = Fc, z
    wall = time.perf_counter() - t0
    t = np.arange(n_steps + 1) * dt
    Ftot = out_F.sum(axis=1)
    return xr.Dataset(
        {
            "contact_force": ("time", Ftot, {"units": "N"}),
            "contact_force_wire": (("time", "wire"), out_F, {"units": "N"}),
            "contact_force_filtered": (
                "time",
                lowpass(Ftot, dt, sim.filter_cutoff_hz),
                {"units": "N"},
            ),
            "pantograph_displacement": (("time", "panto_dof"), out_z, {"units": "m"}),
        },
        coords={
            "time": ("time", t, {"units": "s"}),
            "x": ("time", xs + v * t, {"units": "m"}),
            "wire": ("wire", [1, 2]),
            "panto_dof": ("panto_dof", ["head", "upper_frame", "lower_frame"]),
        },
        attrs={"wall_time_s": wall, "active_set_failures": n_fail, "time_step_s": dt},
    )
