"""Moving constant load on a taut pinned string: modal Newmark kernel against closed forms.

String of length L, tension T, mass per length rho (wave speed c = sqrt(T/rho)); exact modes
``phi_n = sqrt(2/(rho L)) sin(n pi x / L)``, ``w_n = n pi c / L``. A load P moving at v < c has
the steady (particular) solution ``q_n = sqrt(2/(rho L)) P sin(W_n t) / (w_n^2 - W_n^2)``,
``W_n = n pi v / L``; since ``W_n / w_n = v / c`` for every n, the deflection under the load is
the static one divided by ``1 - v^2/c^2``:
``w(a) = sum_n 2 P sin^2(n pi a/L) / (rho L w_n^2 (1 - v^2/c^2))``
``     = P a (L - a) / (T L (1 - v^2/c^2))``.
"""

from __future__ import annotations

import numpy as np
import pytest

from fem.newmark_kernel import ModalSystem, initial_state, run_modal

L, T, RHO = 100.0, 20000.0, 1.35
C = np.sqrt(T / RHO)


def string_system(n_modes: int, n_nodes: int = 1001, damping=(0.0, 0.0)) -> ModalSystem:
    """Two identical, independent pinned strings (wires A, B) with exact sine modes.

    Modes 0..n-1 belong to string A, n..2n-1 to string B. Rows: uz then beta of every node of A,
    then of B. Static height 0, flat.
    """
    xs = np.linspace(0.0, L, n_nodes)
    k = np.arange(1, n_modes + 1) * np.pi / L
    amp = np.sqrt(2.0 / (RHO * L))
    uz = amp * np.sin(np.outer(xs, k))
    beta = amp * np.cos(np.outer(xs, k)) * k
    nm = 2 * n_modes
    Phi = np.zeros((4 * n_nodes, nm))
    Phi[0:n_nodes, :n_modes] = uz
    Phi[n_nodes : 2 * n_nodes, :n_modes] = beta
    Phi[2 * n_nodes : 3 * n_nodes, n_modes:] = uz
    Phi[3 * n_nodes :, n_modes:] = beta
    w = np.concatenate([k, k]) * C
    alpha, beta_r = damping
    idx = np.arange(n_nodes)
    h = np.diff(xs)
    return ModalSystem(
        omega2=w**2,
        cdamp=alpha + beta_r * w**2,
        Phi=np.ascontiguousarray(Phi),
        wire_start=np.array([0, n_nodes, 2 * n_nodes], dtype=np.int64),
        node_x=np.concatenate([xs, xs]),
        node_h=np.concatenate([h, [0.0], h, [0.0]]),
        row_uz=np.concatenate([idx, 2 * n_nodes + idx]).astype(np.int64),
        row_beta=np.concatenate([n_nodes + idx, 3 * n_nodes + idx]).astype(np.int64),
        zref_node=np.zeros(2 * n_nodes),
        uz_static=np.zeros(2 * n_nodes),
        beta_static=np.zeros(2 * n_nodes),
        D=np.zeros((0, nm)),
        d_x=np.zeros(0),
        kappa=np.zeros(0),
        e_s=np.zeros(0),
        c_off=np.zeros(0),
        act_static=np.zeros(0, dtype=np.uint8),
        sa_row=np.zeros(0, dtype=np.int64),
        sa_x=np.zeros(0),
        pM=np.eye(3),
        pC=np.zeros((3, 3)),
        pK=np.eye(3),
        f_static=0.0,
        kc=1.0,
    )


def test_moving_load_steady_state_matches_closed_form():
    n, P, v, dt = 400, 100.0, 0.5 * C, 1.0e-4
    sys = string_system(n)
    k = np.arange(1, n + 1) * np.pi / L
    wn, Wn = k * C, k * v
    st = initial_state(sys, time_step=dt, speed=v, x_start=0.0, contact=False)
    st.qd[:n] = np.sqrt(2.0 / (RHO * L)) * P * Wn / (wn**2 - Wn**2)  # steady state at t = 0
    n_steps = int(0.95 * L / v / dt)
    out = run_modal(sys, st, n_steps, pantograph=False, prescribed_force=(P, 0.0))
    a = v * dt * np.arange(1, n_steps + 1)
    closed = P * a * (L - a) / (T * L * (1.0 - v**2 / C**2))
    sel = (a > 0.1 * L) & (a < 0.9 * L)
    rel = np.abs(out.wire_z[sel, 0] - closed[sel]) / closed[sel]
    assert rel.max() < 0.01
    # the moving-load factor is really there: the static deflection is 25 % lower
    static = P * a * (L - a) / (T * L)
    assert np.all(np.abs(out.wire_z[sel, 0] - static[sel]) / closed[sel] > 0.2)
    # the unloaded string B stays at rest
    assert np.abs(out.wire_z[:, 1]).max() == 0.0
    # mid-span value against the truncated modal series (same modes, exact in time)
    imid = np.argmin(np.abs(a - 0.5 * L))
    series = np.sum(2 * P * np.sin(k * a[imid]) ** 2 / (RHO * L * (wn**2 - Wn**2)))
    assert abs(out.wire_z[imid, 0] - series) / series < 2e-3


def _exact_from_rest(n, P, v, t):
    """Modal coordinates of string A at time t, load P entering x=0 at t=0 from rest."""
    k = np.arange(1, n + 1) * np.pi / L
    wn, Wn = k * C, k * v
    A = np.sqrt(2.0 / (RHO * L)) * P / (wn**2 - Wn**2)
    return A * (np.sin(Wn * t) - Wn / wn * np.sin(wn * t))


def test_time_step_convergence_is_second_order():
    n, P, v, t_end = 20, 100.0, 0.4 * C, 0.8
    sys = string_system(n, n_nodes=2001)
    exact = _exact_from_rest(n, P, v, t_end)
    dts = np.array([4e-3, 2e-3, 1e-3, 5e-4])
    errs = []
    for dt in dts:
        st = initial_state(sys, time_step=dt, speed=v, x_start=0.0, contact=False)
        run_modal(sys, st, int(round(t_end / dt)), pantograph=False, prescribed_force=(P, 0.0))
        errs.append(np.linalg.norm(st.q[:n] - exact) / np.linalg.norm(exact))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert errs[-1] < 1e-3
    assert slope == pytest.approx(2.0, abs=0.1)
