"""Batched static solves of Jacobian columns (``fem.static.solve_static_batch``): one
factorisation of the incumbent's tangent, K right-hand sides, each equal to its own solve."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from fem.static import solve_static, solve_static_batch, zero_deviations


@pytest.fixture(scope="module")
def columns(small):
    """An as-built incumbent of ca220-small and 0.2 mm columns in every kind of parameter,
    plus a far candidate (droppers of span 3 +25 mm) that leaves the batch."""
    model, design = small
    rng = np.random.default_rng(3)
    n_d, n_m = model.mesh.n_droppers, model.case.n_masts
    inc_dev = dataclasses.replace(zero_deviations(model), dropper=rng.uniform(-0.01, 0.01, n_d))
    incumbent = solve_static(model, design, inc_dev, MPI.COMM_SELF)
    devs = []
    for j in (0, 5, 17, 40):
        d = inc_dev.dropper.copy()
        d[j] += 2e-4
        devs.append(dataclasses.replace(inc_dev, dropper=d))
    for field in ("h_mw", "h_sa", "y_sa"):
        v = getattr(inc_dev, field).copy()
        v[n_m // 2] += 2e-4
        devs.append(dataclasses.replace(inc_dev, **{field: v}))
    far = inc_dev.dropper + 0.025 * (np.asarray(model.mesh.dropper_span) == 3)
    devs.append(dataclasses.replace(inc_dev, dropper=far))
    return model, design, incumbent, devs


def test_each_column_equals_its_full_solve(columns):
    model, design, incumbent, devs = columns
    batch = solve_static_batch(model, design, devs, MPI.COMM_SELF, initial=incumbent)
    worst = 0.0
    for dev, st in zip(devs, batch, strict=True):
        full = solve_static(model, design, dev, MPI.COMM_SELF)  # Newton from the design
        worst = max(worst, float(np.max(np.abs(st.u - full.u))))
        np.testing.assert_array_equal(st.dropper_length, full.dropper_length)
        np.testing.assert_array_equal(st.spring_offset, full.spring_offset)
        assert st.provenance == full.provenance
    print(f"max |u_batch - u_full| = {worst:.2e} m")
    assert worst < 1e-9  # m
    # a column that left the batch is the forward's own solve, bit for bit
    for dev, st in zip(devs, batch, strict=True):
        if st.report.factorisations == -1:
            own = solve_static(model, design, dev, MPI.COMM_SELF, u0=incumbent.u)
            np.testing.assert_array_equal(st.u, own.u)


def test_a_column_does_not_depend_on_the_batch(columns):
    model, design, incumbent, devs = columns
    a = solve_static_batch(model, design, devs[:3], MPI.COMM_SELF, initial=incumbent)
    b = solve_static_batch(model, design, [devs[2]], MPI.COMM_SELF, initial=incumbent)
    assert np.max(np.abs(a[2].u - b[0].u)) < 1e-12  # m


def test_columns_converge_with_the_incumbents_tangent(columns):
    """The 0.2 mm columns (droppers: their first step on the incumbent's taut branch; mast
    parameters: a level max norm for one step is not a stall) converge in the batch, with no
    factorisation of their own; the far candidate may leave it."""
    model, design, incumbent, devs = columns
    batch = solve_static_batch(model, design, devs, MPI.COMM_SELF, initial=incumbent)
    for st in batch[:-1]:
        assert st.report.factorisations == 0
        assert st.report.iterations <= 5
        assert st.report.residual_norm < 1e-6  # N
