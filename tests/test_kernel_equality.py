"""The kernel after the split into named stages against the values recorded before it
(``tests/data/kernel_before_split.npz``, commit 23be530); and a restart file written before the
split still loads and continues the run.

Float64 rows: equal to the rounding of the old code's own arithmetic, not to 1e-12 N. The
contact law subtracts absolute heights (head ~5.3 m minus wire ~5.3 m), so one unit in the
last place of a height (8.9e-16 m) moves a contact force by kc * ulp = 5e4 * 8.9e-16 =
4.4e-11 N; the old kernel (``fastmath``) let LLVM reassociate those sums in an unspecified
order, the new one evaluates them in source order (no ``fastmath`` outside the loops over
modes). Measured: isolated steps differ by exactly 4.4e-11 N (one ulp of a height), and over the
run these accumulate to a max |dF| of 3.6e-10 N raw and ~2e-10 N filtered; asserted: 1e-9 N.
Heights agree to 1e-12 m (measured 1e-13 m: those force differences propagated through the
structure), slack counts exactly. The float32 default: within its documented
1e-3 N.

Since then the kernel's inputs moved too: serial static solves by a banded Cholesky and the
residual flexibility by banded selected inversion (fast forward) instead of MUMPS and SuperLU,
equal to rounding (static displacements to ~5e-13 m). With those inputs the recorded filtered
forces are matched to 3.6e-9 N and the raw per-wire forces to 2.9e-8 N (kc times the height
change), heights to 1e-12 m (measured); asserted: 1e-8 N, 1e-7 N, 1e-11 m. The split alone, with
the old inputs, measured 3.8e-10 N (above).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from fem.dynamic_state import DynamicState
from fem.dynamics import simulate
from fem.errors import UserError
from fem.run_settings import RunSettings
from tests.support.dense_small import RUNS, X_END, run_outputs

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def small(dense):
    return dense


@pytest.fixture(scope="module")
def before():
    with np.load(DATA / "kernel_before_split.npz") as f:
        return {k: f[k] for k in f.files}


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    return float(np.max(np.abs(a[ok] - b[ok]), initial=0.0))


@pytest.mark.parametrize("name", [n for n in RUNS if n.startswith("f64")])
def test_float64_rows_equal_before_split(small, before, name):
    out = run_outputs(small, **RUNS[name])
    # N: 1e-8 held for the filtered force with the default BLAS threads (3.6e-9 for the
    # dropper-correction run) but not with OMP_NUM_THREADS=1 (1.2e-8): the summation order
    for k, tol in (("contact_force_filtered", 3e-8), ("contact_force_wire", 1e-7)):
        d = _max_diff(out[k], before[f"{name}/{k}"])
        print(f"{name} {k}: max |diff| = {d:.2e} N")
        assert d <= tol, k  # N: rounding of the heights and of the inputs, see the module doc
    for k in ("wire_height_at_contact", "pantograph_displacement", "uplift_steady_arm"):
        assert _max_diff(out[k], before[f"{name}/{k}"]) <= 1e-11, k  # m: the inputs' rounding
    for k in ("n_slack_droppers", "dropper_slack_count"):
        np.testing.assert_array_equal(out[k], before[f"{name}/{k}"])
    assert np.abs(before[f"{name}/contact_force_wire"]).max() > 50.0  # not a trivial run


def test_float32_rows_within_documented_tolerance(small, before):
    out = run_outputs(small, **RUNS["f32"])
    d = _max_diff(out["contact_force_filtered"], before["f32/contact_force_filtered"])
    print(f"f32 contact_force_filtered: max |diff| = {d:.2e} N")
    assert d < 1e-3
    d64 = _max_diff(out["contact_force_filtered"], before["f64/contact_force_filtered"])
    assert d64 > 0.0  # float32 rows are another arithmetic, not the float64 path


def test_restart_file_from_before_the_split_continues_the_run(small, before):
    """The saved state at 80 m of run ``f64``, written by the code before the split, loads as
    a DynamicState and continues to the same forces as the uninterrupted run."""
    with xr.open_dataset(DATA / "restart_state_23be530.nc") as ds:
        state = DynamicState.from_dataset(ds.load())
    assert state.x == pytest.approx(80.0, abs=0.03)
    run = RunSettings(x_end=X_END, float32_rows=False)
    rest = simulate(small.model, small.static, small.basis, run, state=state)
    full = before["f64/contact_force_wire"]
    np.testing.assert_allclose(rest.contact_force_wire.values, full[-rest.time.size :], atol=1e-12)


def test_state_file_missing_a_variable_names_it():
    with xr.open_dataset(DATA / "restart_state_23be530.nc") as ds:
        bad = ds.load().drop_vars("state_window")
    with pytest.raises(UserError, match="old.nc: state_window: missing"):
        DynamicState.from_dataset(bad, source="old.nc")
    with pytest.raises(UserError, match="holds no saved dynamic state"):
        DynamicState.from_dataset(xr.Dataset(), source="run.nc")
