"""Static solves of a candidate started from the incumbent (modified Newton, reused tangent)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from fem import static as st
from fem.newton import FactorisedJacobian, newton_solve
from fem.static import solve_static, zero_deviations

TIGHT = 1e-8  # N: Newton tolerance (its rounding floor here) far below the 1e-9 m comparison


@pytest.fixture(scope="module")
def incumbent(small):
    """An as-built draw of ca220-small (droppers +-10 mm, one bracket 20 mm high)."""
    model, design = small
    rng = np.random.default_rng(5)
    dev = zero_deviations(model)
    h_sa = dev.h_sa.copy()
    h_sa[3] = 0.02
    dev = dataclasses.replace(
        dev, dropper=rng.uniform(-0.01, 0.01, model.mesh.n_droppers), h_sa=h_sa
    )
    return dev, solve_static(model, design, dev, MPI.COMM_SELF, atol=TIGHT)


def _candidate(model, dev, scale=1.0):
    """A few millimetres on three droppers of span 3 and on the height of bracket 4."""
    mesh = model.mesh
    idx = np.flatnonzero(mesh.dropper_span == 3)[[1, 4, 6]]
    dropper = dev.dropper.copy()
    dropper[idx] += scale * np.array([0.004, -0.003, 0.002])
    h_mw = dev.h_mw.copy()
    h_mw[4] += scale * 0.005
    return dataclasses.replace(dev, dropper=dropper, h_mw=h_mw)


def test_from_incumbent_equals_full_newton(small, incumbent):
    model, design = small
    dev_inc, inc = incumbent
    cand = _candidate(model, dev_inc)
    full = solve_static(model, design, cand, MPI.COMM_SELF, atol=TIGHT)
    fast = solve_static(model, design, cand, MPI.COMM_SELF, initial=inc, atol=TIGHT)
    moved = np.max(np.abs(full.u - inc.u))
    assert moved > 1e-3  # m: the candidate really differs from the incumbent
    assert np.max(np.abs(fast.u - full.u)) < 1e-9  # m
    assert fast.report.residual_norm < 0.1 * 1e-6  # N, below the default tolerance
    np.testing.assert_allclose(fast.dropper_tension, full.dropper_tension, atol=1e-6)
    assert fast.provenance == full.provenance
    # the incumbent's factorisation was used, and not every iteration factorised anew
    J = st.incumbent_tangent(model, inc, MPI.COMM_SELF)
    assert J.n_solves >= 1
    assert 0 <= fast.report.factorisations < fast.report.iterations


def test_full_newton_from_the_incumbent_equals_the_solve_from_the_design(small, incumbent):
    """``u0=incumbent.u``: full Newton from the incumbent's displacement (the cheapest start
    for a candidate a few millimetres away) gives the solve from the design, in fewer steps."""
    model, design = small
    dev_inc, inc = incumbent
    cand = _candidate(model, dev_inc)
    full = solve_static(model, design, cand, MPI.COMM_SELF, atol=TIGHT)
    near = solve_static(model, design, cand, MPI.COMM_SELF, u0=inc.u, atol=TIGHT)
    assert np.max(np.abs(full.u - inc.u)) > 1e-3  # m: the candidate moves the wires
    assert np.max(np.abs(near.u - full.u)) < 1e-9  # m
    assert near.report.iterations < full.report.iterations
    assert near.provenance == full.provenance


def test_result_does_not_depend_on_what_ran_before(small, incumbent):
    model, design = small
    dev_inc, inc = incumbent
    a = solve_static(model, design, _candidate(model, dev_inc), MPI.COMM_SELF, initial=inc)
    solve_static(model, design, _candidate(model, dev_inc, -2.0), MPI.COMM_SELF, initial=inc)
    st._TANGENTS.clear()  # a fresh process: the tangent is factorised again
    b = solve_static(model, design, _candidate(model, dev_inc), MPI.COMM_SELF, initial=inc)
    np.testing.assert_array_equal(a.u, b.u)


def test_far_start_falls_back_to_full_newton(small, incumbent):
    """From a state 25 mm away on every dropper the frozen tangent may not contract; the
    answer is the full Newton solve's either way."""
    model, design = small
    dev_inc, inc = incumbent
    far = dataclasses.replace(dev_inc, dropper=dev_inc.dropper + 0.025)
    full = solve_static(model, design, far, MPI.COMM_SELF, atol=TIGHT)
    fast = solve_static(model, design, far, MPI.COMM_SELF, initial=inc, atol=TIGHT)
    assert np.max(np.abs(fast.u - full.u)) < 1e-9


def test_modified_newton_refactorises_only_when_it_stops_contracting():
    import scipy.sparse as sp

    def residual(x):
        return x**3 - 8.0

    def jacobian(x):
        return sp.csr_matrix(np.array([[3.0 * x[0] ** 2]]))

    comm = MPI.COMM_SELF
    exact = FactorisedJacobian(jacobian(np.array([2.0])), comm)  # the tangent at the root
    x, rep = newton_solve(residual, jacobian, np.array([2.1]), comm, first=exact, atol=1e-12)
    assert x[0] == pytest.approx(2.0, abs=1e-12)
    assert rep.factorisations == 0 and rep.iterations >= 3  # linear rate, one factorisation
    poor = FactorisedJacobian(jacobian(np.array([0.5])), comm)  # 16x too soft
    x, rep = newton_solve(
        residual, jacobian, np.array([0.5]), comm, first=poor, atol=1e-12, max_step=100.0
    )
    assert x[0] == pytest.approx(2.0, abs=1e-12) and rep.factorisations >= 1
