"""Modal dynamics on the reduced CA-220 case against the direct FE integrator, restart, windows.

The modal basis here is the complete one (dense generalised eigh of the linearised K, M of a
coarse 2 m mesh, 2151 DOFs), so the modal run must equal the reference run to rounding.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr
from mpi4py import MPI

from fem.dynamic_state import DynamicState
from fem.dynamics import simulate
from fem.errors import UserError
from fem.reference_integrator import simulate_reference
from fem.run_settings import RunSettings
from fem.static import solve_static, zero_deviations

X_END = 112.0  # m: from mast 2 (40 m) into span 3, past mast 3 (95 m, start of the sector)
RUN = RunSettings(x_end=X_END)


@pytest.fixture(scope="module")
def small(dense):
    """ca220-small on a 2 m mesh with its complete modal basis (tests/support/dense_small.py)."""
    return dense


@pytest.fixture(scope="module")
def reference(small):
    return simulate_reference(small.model, small.static, x_end=X_END)


# windows wide enough to hold everything, shape rows in float64: the exact modal algebra
WIDE = RunSettings(window_behind=1e4, window_ahead=1e4, window_steady_arm=1e4, float32_rows=False)
WIDE_X = replace(WIDE, x_end=X_END)


@pytest.mark.slow
def test_full_modal_basis_equals_direct_integration(small, reference):
    ds = simulate(small.model, small.static, small.basis, WIDE_X)
    assert ds.time.size == reference.time.size
    diff = np.abs(ds.contact_force.values - reference.contact_force.values)
    assert diff.max() < 1e-6  # N, same physics, same algebra up to rounding
    assert ds.attrs["active_set_failures"] == 0 and reference.attrs["active_set_failures"] == 0
    # the run is not trivial: droppers slackened, force varied
    assert int(ds.dropper_slack_count.sum()) > 10
    assert float(ds.std_contact_force) > 5.0
    for v in list(ds.data_vars) + list(ds.coords):
        if not v.startswith(("panto_dof",)):
            assert "units" in ds[v].attrs, v


def test_contact_law_holds_exactly_each_step(small):
    """Per wire and step: ``F_w = kc max(0, z_head - z_wire_w)`` with the head height
    ``h_ref + z_0`` and the wire height at the contact point after the step, on both wires
    (the touching one and the one that has lifted off)."""
    ds = simulate(small.model, small.static, small.basis, RUN)
    kc = small.case.pantograph.contact_stiffness
    F = ds.contact_force_wire.values
    head = ds.attrs["h_ref_m"] + ds.pantograph_displacement.values[:, 0]
    gap = head[:, None] - ds.wire_height_at_contact.values  # m, > 0: penetration
    assert F.min() >= 0.0
    touching = F > 0.0
    # both wires touch most of the time, and each of them lifts off at some steps
    assert (touching.all(axis=1)).mean() > 0.5
    assert (~touching[:, 0]).sum() > 0 and (~touching[:, 1]).sum() > 0
    # one ulp of a 5.3 m height is 8.9e-16 m: kc * 1e-14 m = 5e-10 N
    np.testing.assert_allclose(F[touching], kc * gap[touching], rtol=0, atol=5e-9)
    assert np.all(gap[~touching] <= 1e-14)  # the open wire does not penetrate the head


def test_mean_force_equals_static_uplift(small):
    ds = simulate(small.model, small.static, small.basis, WIDE)  # default: to mast 5 + 5 m
    assert float(ds.mean_contact_force) == pytest.approx(
        small.case.pantograph.static_force, abs=2.0
    )
    s = ds
    assert float(s.stat_max_contact_force) == pytest.approx(
        float(s.mean_contact_force) + 3 * float(s.std_contact_force)
    )
    assert 0.0 < float(ds.max_uplift_steady_arm) < 0.2


def test_restart_reproduces_uninterrupted_run(small):
    base = simulate(small.model, small.static, small.basis, RUN, save_state_at=80.0)
    st = DynamicState.from_dataset(base)
    assert st.x == pytest.approx(80.0, abs=0.03)
    again = simulate(small.model, small.static, small.basis, RUN, state=st, history=base)
    assert again.time.size == base.time.size
    np.testing.assert_array_equal(again.contact_force.values, base.contact_force.values)
    np.testing.assert_array_equal(
        again.contact_force_filtered.values, base.contact_force_filtered.values
    )
    assert float(again.std_contact_force) == float(base.std_contact_force)
    assert int(again.dropper_slack_count.sum()) == int(base.dropper_slack_count.sum())


def test_saved_state_carries_the_static_wire_height(small, tmp_path):
    """The state saved at 80 m holds both wires' static height and slope there (what a restart
    on another static state needs), through a netCDF file."""
    from fem.modal_system import modal_system
    from fem.path_geometry import wire_static_at

    base = simulate(small.model, small.static, small.basis, RUN, save_state_at=80.0)
    base.to_netcdf(tmp_path / "run.nc")
    with xr.open_dataset(tmp_path / "run.nc") as ds:
        st = DynamicState.from_dataset(ds.load())
    _, geo, _ = modal_system(small.model, small.static, small.basis)
    np.testing.assert_allclose(st.wire_static, wire_static_at(geo, st.x), rtol=0, atol=1e-12)
    assert 4.0 < st.wire_static[0, 0] < 7.0  # m, contact-wire height
    assert abs(st.wire_static[0, 1]) < 0.01  # slope


def test_restart_with_geometry_changed_ahead(small):
    """Droppers of span 3 (from x = 99.5 m) 20 mm longer; restarts from the nominal run.

    Measured (filtered, x > 95 m), restart at 45 / 60 / 80 / 95 m against the full run, for an
    8.1 N rms effect of the change: 0.16 / 0.93 / 1.7 / 35 N rms error with the pantograph left
    where the nominal run had it; 0.036 / 0.078 / 0.095 / 5.4 N with it carried over to the
    changed static height (``follow_static_change``). 4.5 m before the span (95 m) the change
    is 20 mm at the next dropper: restart well before.
    """
    m = small.model
    dev = zero_deviations(m)
    ahead = np.asarray(m.mesh.dropper_span) == 3
    dev = replace(dev, dropper=np.where(ahead, 0.02, 0.0))
    st2 = solve_static(m, small.design, dev, MPI.COMM_SELF)
    full = simulate(m, st2, small.basis, RUN)
    sel = full.x.values > 95.0

    def rms(a, b):
        fa, fb = a.contact_force_filtered.values[sel], b.contact_force_filtered.values[sel]
        return float(np.sqrt(np.mean((fa - fb) ** 2)))

    errs = []
    for x_r in (45.0, 60.0, 80.0, 95.0):
        base = simulate(m, small.static, small.basis, RUN, save_state_at=x_r)
        rest = simulate(m, st2, small.basis, RUN, state=base, history=base)
        errs.append(rms(rest, full))
    change = rms(full, base)
    print(f"restart errors {np.round(errs, 4)} N rms vs effect of the change {change:.3f} N rms")
    assert change > 1.0  # the deviation matters
    # the restart from the nominal run is close to the full run from 20 m before the span on
    assert max(errs[:3]) < 0.02 * change


def test_dropper_window_widening_changes_little(small):
    wide = simulate(small.model, small.static, small.basis, WIDE_X)
    res = {}
    for w in (5.0, 20.0):
        run = replace(RUN, window_behind=w, window_ahead=w)
        ds = simulate(small.model, small.static, small.basis, run)
        d = ds.contact_force_filtered.values - wide.contact_force_filtered.values
        res[w] = float(np.sqrt(np.mean(d**2)))
    print("window error (N rms, filtered):", res)
    assert res[20.0] < 0.05
    assert res[20.0] <= res[5.0]


def test_no_slack_differs_and_coarse_step_warns(small):
    lin = simulate(small.model, small.static, small.basis, replace(RUN, slack=False))
    sl = simulate(small.model, small.static, small.basis, RUN)
    d = np.abs(lin.contact_force_filtered.values - sl.contact_force_filtered.values).max()
    assert d > 1.0
    assert int(lin.dropper_slack_count.sum()) == 0
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        simulate(small.model, small.static, small.basis, replace(RUN, time_step=4e-3))
    assert any("coarse" in str(r.message) for r in rec)


@pytest.mark.slow
def test_static_correction_converges_to_reference(small, reference):
    """Modal truncation vs the direct FE run, filtered force, rms over x > 95 m (N).

    Measured (2151 modes in all; slack droppers; f = highest kept frequency):
    modes (f)       400 (17 Hz)  800 (33 Hz)  1200 (52 Hz)  1600 (81 Hz)  1900 (454 Hz)
    no correction   21.1         10.1         2.76          1.18          0.057
    with correction 11.2          4.49        2.01          1.24          0.057
    The remaining error below ~1900 modes is the dynamic (not quasi-static) response of the
    omitted 80-450 Hz modes, mostly to dropper slackening.
    """
    sel = reference.x.values > 95.0
    fr = reference.contact_force_filtered.values[sel]
    curve = {}
    for n in (400, 800, 1200, 1900):
        for sc in (False, True):
            run = replace(WIDE_X, n_modes=n, static_correction=sc)
            ds = simulate(small.model, small.static, small.basis, run)
            d = ds.contact_force_filtered.values[sel] - fr
            curve[n, sc] = float(np.sqrt(np.mean(d**2)))
    print("rms error (N) [modes, corrected]:", {k: round(v, 4) for k, v in curve.items()})
    c = [curve[n, True] for n in (400, 800, 1200, 1900)]
    assert all(b < a for a, b in zip(c[:-1], c[1:], strict=True))  # the curve shrinks
    assert c[-1] < 0.5
    for n in (400, 800, 1200):
        assert curve[n, True] < 0.8 * curve[n, False]  # the correction helps


def test_float32_rows_cost_is_small(small):
    """The default (shape rows in float32, states and sums in float64) against float64 rows."""
    f32 = simulate(small.model, small.static, small.basis, RUN)
    f64 = simulate(small.model, small.static, small.basis, replace(RUN, float32_rows=False))
    assert f32.attrs["float32_rows"] == 1 and f64.attrs["float32_rows"] == 0
    d = f32.contact_force_filtered.values - f64.contact_force_filtered.values
    print(f"float32 rows: max |dF_filtered| = {np.abs(d).max():.2e} N")
    assert 0.0 < np.abs(d).max() < 1e-3  # N; different arithmetic, same physics


def test_static_correction_independent_of_band(small):
    run = replace(RUN, n_modes=800, float32_rows=False)
    a = simulate(small.model, small.static, small.basis, replace(run, residual_band=4.0))
    b = simulate(small.model, small.static, small.basis, replace(run, residual_band=9.0))
    off = simulate(small.model, small.static, small.basis, replace(run, static_correction=False))
    np.testing.assert_allclose(a.contact_force.values, b.contact_force.values, atol=1e-8)
    assert np.abs(a.contact_force.values - off.contact_force.values).max() > 1.0
    with pytest.raises(UserError):
        simulate(small.model, small.static, small.basis, replace(run, residual_band=3.0))
