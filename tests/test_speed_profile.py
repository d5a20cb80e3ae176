"""Runs on a speed profile v(x) (``fem.speed_profile``): a constant profile is the constant-speed
run bit for bit, a ramp moves the pantograph as the closed-form integral of dx/dt = v(x) says,
and restarts and the batched loop continue on the same positions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.errors import UserError
from fem.dynamic_state import DynamicState
from fem.dynamics import simulate, simulate_batch
from fem.run_settings import RunSettings
from fem.speed_profile import SpeedProfile, read_speed_profile
from tests.support.dense_small import OUTPUTS as DENSE_OUTPUTS

X_END = 112.0  # m: from mast 2 (40 m) into span 3
RESTART = 80.0  # m
V = 192.0 / 3.6  # m/s, the case speed
BASE = RunSettings(float32_rows=False, x_end=X_END, n_modes=300)
# +-8 % about the case speed: up from 40 m to 70 m, down to 100 m, constant after
RAMP = SpeedProfile((30.0, 40.0, 70.0, 100.0, 130.0), (V, V, 1.08 * V, 0.92 * V, 0.92 * V))
OUTPUTS = ("contact_force", *DENSE_OUTPUTS)  # the raw force, then what dense runs compare


@pytest.fixture(scope="module")
def small(dense):
    return dense


def _equal(a, b) -> None:
    np.testing.assert_array_equal(a.x.values, b.x.values)
    for k in OUTPUTS:
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)


def _closed_form(profile: SpeedProfile, x0: float, t: np.ndarray) -> np.ndarray:
    """x(t) from x0 by the analytic integral of the piecewise-linear v(x), segment by segment."""
    xk, vk = np.array(profile.x), np.array(profile.v)
    out = np.empty_like(t)
    for j, tj in enumerate(t):
        x, left = x0, tj
        i = int(np.searchsorted(xk, x0, side="right") - 1)
        while True:
            b = (vk[i + 1] - vk[i]) / (xk[i + 1] - xk[i])
            v = vk[i] + b * (x - xk[i])
            cross = (xk[i + 1] - x) / v if b == 0 else np.log(vk[i + 1] / v) / b
            if left <= cross or i + 2 == len(xk):
                out[j] = x + (v * left if b == 0 else v * (np.exp(b * left) - 1) / b)
                break
            x, left, i = xk[i + 1], left - cross, i + 1
    return out


def test_constant_profile_is_the_constant_speed_run_bit_for_bit(small):
    const = dataclasses.replace(BASE, speed_profile=SpeedProfile((0.0, 300.0), (V, V)))
    ref = simulate(small.model, small.static, small.basis, BASE, save_state_at=RESTART)
    run = simulate(small.model, small.static, small.basis, const, save_state_at=RESTART)
    _equal(ref, run)
    for name in ("q", "qd", "z", "zd"):
        np.testing.assert_array_equal(ref[f"state_{name}"].values, run[f"state_{name}"].values)
    kw = dict(history=run, basis_static=small.static)
    again = simulate(small.model, small.static, small.basis, const, state=run, **kw)
    _equal(ref, again)
    batch = simulate_batch(small.model, [small.static], small.basis, const, state=run, **kw)[0]
    ref_batch = simulate_batch(small.model, [small.static], small.basis, BASE, state=ref,
                               history=ref, basis_static=small.static)[0]  # fmt: skip
    _equal(ref_batch, batch)


@pytest.fixture(scope="module")
def ramp_runs(small):
    settings = dataclasses.replace(BASE, speed_profile=RAMP)
    full = simulate(small.model, small.static, small.basis, settings, save_state_at=RESTART)
    return settings, full


def test_ramp_moves_the_pantograph_as_the_closed_form_says(small, ramp_runs):
    _settings, full = ramp_runs
    t = full.time.values
    x = _closed_form(RAMP, 40.0, t)
    assert np.max(np.abs(full.x.values - x)) < 1e-9  # m
    v = np.gradient(full.x.values, t)
    assert v.max() == pytest.approx(1.08 * V, rel=1e-3)
    assert v[-1] == pytest.approx(0.92 * V, rel=1e-6)
    assert full.x.values[-1] <= X_END < full.x.values[-1] + 0.92 * V * full.attrs["time_step_s"]
    np.testing.assert_allclose(full.speed.values, RAMP.speed_at(full.x.values))
    const = simulate(small.model, small.static, small.basis, BASE)
    assert const.time.size != full.time.size  # the kernel followed the profile's positions


def test_restart_and_batch_continue_on_the_profile(small, ramp_runs):
    settings, full = ramp_runs
    kw = dict(history=full, basis_static=small.static)
    state = DynamicState.from_dataset(full)
    assert state.speed_profile == RAMP and state.x >= RESTART
    again = simulate(small.model, small.static, small.basis, settings, state=full, **kw)
    _equal(full, again)
    batch = simulate_batch(small.model, [small.static], small.basis, settings, state=full, **kw)
    np.testing.assert_array_equal(batch[0].x.values, full.x.values)
    df = np.abs(batch[0].contact_force_filtered.values - full.contact_force_filtered.values)
    assert df.max() < 1e-9  # N
    with pytest.raises(UserError, match="speed_profile must equal"):
        simulate(small.model, small.static, small.basis, BASE, state=full, **kw)


def test_a_profile_short_of_the_run_is_refused(small):
    short = dataclasses.replace(BASE, speed_profile=SpeedProfile((45.0, 300.0), (V, V)))
    with pytest.raises(UserError, match=r"covers x 45\.\.300 m, the run needs 40\.\.112 m"):
        simulate(small.model, small.static, small.basis, short)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("0,192\n100,-5\n", "line 3: speed -5 km/h must be > 0"),
        ("0,192\n100,0\n", "line 3: speed 0 km/h must be > 0"),
        ("0,192\n100,\n", "line 3: speed is missing"),
        ("0,192\n100,abc\n", "line 3: speed_kmh 'abc' is not a number"),
        ("0,192\n100,190\n90,180\n", "line 4: x 90 m does not increase"),
        ("0,192\n", "needs >= 2 rows"),
    ],
)
def test_bad_profile_file_is_a_one_line_error_naming_file_and_row(tmp_path, body, message):
    path = tmp_path / "profile.csv"
    path.write_text("x,speed_kmh\n" + body)
    with pytest.raises(UserError, match=message) as err:
        read_speed_profile(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_profile_file_reads_back(tmp_path):
    path = tmp_path / "profile.csv"
    path.write_text("# ramp\nx,speed_kmh\n" + "".join(f"{a},{b}\n" for a, b in RAMP.to_kmh_rows()))
    back = read_speed_profile(path)
    np.testing.assert_allclose(back.x, RAMP.x, rtol=0, atol=0)
    np.testing.assert_allclose(back.v, RAMP.v, rtol=1e-15)


def test_simplified_keeps_the_kinks():
    x = np.linspace(30.0, 130.0, 2001)
    dense = SpeedProfile.from_arrays(x, RAMP.speed_at(x))
    kept = dense.simplified()
    assert set(RAMP.x) <= set(kept.x) and len(kept.x) == len(RAMP.x)
