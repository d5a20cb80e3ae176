"""The batched time loop (``fem.kernel_batch``): K candidate geometries over one basis in one
call, each equal to its own run, its bits independent of K and of its place in the batch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

from fem.dynamics import simulate, simulate_batch
from fem.run_settings import RunSettings
from fem.static import solve_static, zero_deviations

X_END = 112.0  # m: from mast 2 into span 3, past mast 3 (95 m)
RESTART = 80.0  # m: 20 m before span 3's droppers (from 99.5 m)
SETTINGS = RunSettings(float32_rows=False, x_end=X_END)


@pytest.fixture(scope="module")
def batch(dense):
    """Incumbent run saved at RESTART and four candidates changing span 3's droppers: 0.2 mm
    (a Jacobian column), -20 mm, +30 mm, and an alternating +30 / -20 mm pattern."""
    small = dense
    m = small.model
    span3 = np.asarray(m.mesh.dropper_span) == 3
    alternating = np.where(np.arange(span3.size) % 2 == 0, 0.03, -0.02)
    statics = []
    for dev in (0.0002, -0.02, 0.03, alternating):
        d = dataclasses.replace(zero_deviations(m), dropper=np.where(span3, dev, 0.0))
        statics.append(solve_static(m, small.design, d, MPI.COMM_SELF))
    base = simulate(m, small.static, small.basis, SETTINGS, save_state_at=RESTART)
    kw = dict(state=base, history=base, basis_static=small.static)
    singles = [simulate(m, s, small.basis, SETTINGS, **kw) for s in statics]
    return small, statics, base, kw, singles


def _run(batch, order):
    small, statics, _base, kw, _singles = batch
    return simulate_batch(small.model, [statics[i] for i in order], small.basis, SETTINGS, **kw)


def test_each_candidate_equals_its_single_run(batch):
    _small, _statics, _base, _kw, singles = batch
    runs = _run(batch, [0, 1, 2, 3])
    for single, run in zip(singles, runs, strict=True):
        df = np.max(
            np.abs(run.contact_force_filtered.values - single.contact_force_filtered.values)
        )
        assert df < 1e-9  # N
        np.testing.assert_array_equal(run.n_slack_droppers.values, single.n_slack_droppers.values)
        np.testing.assert_array_equal(
            run.dropper_slack_count.values, single.dropper_slack_count.values
        )
        dz = np.max(
            np.abs(run.wire_height_at_contact.values - single.wire_height_at_contact.values)
        )
        assert dz < 1e-12  # m
        for k in ("contact_force_wire", "pantograph_displacement", "uplift_steady_arm"):
            np.testing.assert_allclose(run[k].values, single[k].values, rtol=0, atol=1e-9)
        assert (
            run.x.size == single.x.size and run.attrs["restart_x_m"] == single.attrs["restart_x_m"]
        )


def test_candidates_lose_contact_and_slacken_differently(batch):
    """The batch's candidates differ in what is nonlinear: the contact is lost at different
    steps, and different droppers slacken; each keeps its own set (the 0.2 mm column may
    share the incumbent's)."""
    runs = _run(batch, [0, 1, 2, 3])
    restart = runs[0].x.values >= RESTART
    lost = [tuple(np.flatnonzero(r.contact_force_wire.values[restart] == 0.0)) for r in runs]
    assert len(set(lost)) >= 3 and all(len(s) > 0 for s in lost)
    counts = [tuple(r.dropper_slack_count.values) for r in runs]
    assert len(set(counts[1:])) == 3
    slack = [tuple(r.n_slack_droppers.values[restart]) for r in runs]
    assert len(set(slack[1:])) == 3


def test_a_candidate_does_not_depend_on_the_batch(batch):
    """Bit for bit: candidate 3 alone, second of two, last of four."""
    alone = _run(batch, [3])
    two = _run(batch, [1, 3])
    four = _run(batch, [0, 1, 2, 3])
    also = _run(batch, [3, 2, 0])
    for k in ("contact_force_filtered", "contact_force_wire", "wire_height_at_contact",
              "pantograph_displacement", "n_slack_droppers", "dropper_slack_count"):  # fmt: skip
        np.testing.assert_array_equal(two[1][k].values, four[3][k].values)
        np.testing.assert_array_equal(also[0][k].values, four[3][k].values)
        np.testing.assert_array_equal(two[0][k].values, four[1][k].values)
        np.testing.assert_array_equal(alone[0][k].values, four[3][k].values)


def test_a_batch_of_one_runs_the_batched_loop(batch):
    """K = 1 is the batched loop (the same bits as in any batch), equal to the single run to
    rounding."""
    small, statics, _base, kw, singles = batch
    one = simulate_batch(small.model, [statics[2]], small.basis, SETTINGS, **kw)[0]
    three = simulate_batch(small.model, statics[:3], small.basis, SETTINGS, **kw)[2]
    for k in ("contact_force_filtered", "wire_height_at_contact", "dropper_slack_count"):
        np.testing.assert_array_equal(one[k].values, three[k].values)
    df = np.abs(one.contact_force_filtered.values - singles[2].contact_force_filtered.values)
    assert 0.0 < np.max(df) < 1e-9  # N: the two kernels' reductions differ in order only


def test_the_batched_kernel_alone_matches_a_batch_of_one_state(batch):
    """``run_modal_batch`` at K = 1 against K = 3 with the same candidate in the middle, and
    the state it leaves equal to the single kernel's to rounding."""
    from fem.dynamic_state import DynamicState
    from fem.modal_system import batch_member, modal_system
    from fem.newmark_kernel import run_modal, run_modal_batch
    from fem.restart import follow_static_change

    small, statics, base, _kw, _singles = batch
    m = small.model
    shared, _geo, pm = modal_system(m, small.static, small.basis, basis_static=small.static,
                                    float32_rows=False)  # fmt: skip
    members = [batch_member(shared, m, s, True) for s in statics[1:4]]
    st = DynamicState.from_dataset(base)
    states = [follow_static_change(st, geo, pm) for _sys, geo in members]
    n = 400
    opts = dict(float32_rows=False)
    three = run_modal_batch([s for s, _g in members], [s.copy() for s in states], n, **opts)
    mid = [states[1].copy()]
    one = run_modal_batch([members[1][0]], mid, n, **opts)
    np.testing.assert_array_equal(one[0].force, three[1].force)
    np.testing.assert_array_equal(one[0].n_slack, three[1].n_slack)
    ref = states[1].copy()
    single = run_modal(members[1][0], ref, n, **opts)
    assert np.max(np.abs(single.force - one[0].force)) < 1e-9  # N, raw
    assert np.max(np.abs(ref.q - mid[0].q)) < 1e-12 and ref.step == mid[0].step
    np.testing.assert_array_equal(ref.slack_count, mid[0].slack_count)
    np.testing.assert_array_equal(ref.window, mid[0].window)


def test_a_batch_needs_the_basis_state(batch):
    from fem.errors import UserError

    small, statics, base, _kw, _singles = batch
    with pytest.raises(UserError, match="basis_static"):
        simulate_batch(small.model, statics[:2], small.basis, SETTINGS, state=base)


def test_float32_rows_batch_equals_single_runs(batch):
    small, statics, base, kw, _singles = batch
    f32 = dataclasses.replace(SETTINGS, float32_rows=True)
    runs = simulate_batch(small.model, statics[1:3], small.basis, f32, **kw)
    for s, run in zip(statics[1:3], runs, strict=True):
        single = simulate(small.model, s, small.basis, f32, **kw)
        df = np.max(
            np.abs(run.contact_force_filtered.values - single.contact_force_filtered.values)
        )
        assert df < 1e-9  # N
        np.testing.assert_array_equal(
            run.dropper_slack_count.values, single.dropper_slack_count.values
        )
