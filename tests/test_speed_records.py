"""Records at varying speed: a record's speed profile v(x) (from its time and position columns,
or a speed column) is read back as the profile that made it, bad speeds are one-line errors
naming file and row, and ``catenary synth --speed-profile`` refuses a profile short of the run."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from common.errors import UserError
from fem.case import load_case
from fem.speed_profile import SpeedProfile
from fem.time_grid import time_grid
from inverse.reference import load_reference, read_record
from problem.forward import record_profile

pytestmark = pytest.mark.filterwarnings("ignore:.*it looks low-passed already")
V = 192.0 / 3.6  # m/s
RAMP = SpeedProfile((0.0, 40.0, 120.0, 250.0), (0.92 * V, 0.92 * V, 1.08 * V, 1.08 * V))
SECTOR = (95.0, 210.0)  # m, ca220-small's analysis sector


@pytest.fixture(scope="module")
def grid():
    return time_grid(load_case("ca220-small"))


def _samples(grid):
    """(t s, x m, v m/s, raw force N) of a record along RAMP from the contact start."""
    n = int(np.floor(RAMP.time_to(grid.x_start, grid.x_end) / grid.time_step))
    x = RAMP.positions(grid.x_start, grid.time_step, n)
    t = grid.time_step * np.arange(n + 1)
    force = 140.0 + 10.0 * np.sin(2 * np.pi * 2.0 * t)  # 2 Hz: through the 20 Hz filter
    return t, x, RAMP.speed_at(x), force


def _same_motion(grid, profile: list, tol_m: float) -> None:
    back = SpeedProfile.from_arrays(*profile)
    n = 6000
    a = back.positions(grid.x_start, grid.time_step, n)
    b = RAMP.positions(grid.x_start, grid.time_step, n)
    assert np.max(np.abs(a - b)) < tol_m


def test_netcdf_record_with_speed_variable_gives_its_profile(tmp_path, grid):
    t, x, v, force = _samples(grid)
    p = tmp_path / "ramp.nc"
    xr.Dataset(
        {
            "contact_force": ("time", force, {"units": "N"}),
            "speed": ("time", v, {"units": "m/s"}),
        },
        coords={"time": ("time", t, {"units": "s"}), "x": ("time", x, {"units": "m"})},
        attrs={"speed_kmh": 192.0},
    ).to_netcdf(p)
    ref = load_reference(p, grid.x, SECTOR, 192.0, x_at_t0=grid.x_start)
    assert ref.speed == pytest.approx(V) and ref.record_dt == pytest.approx(grid.time_step)
    profile = record_profile(ref, load_case("ca220-small"))
    kept = np.array(profile[0])
    assert len(kept) <= 8  # the samples' knots reduce to the kinks and the end holds
    _same_motion(grid, profile, 1e-6)
    inside = (grid.x >= SECTOR[0]) & (grid.x <= SECTOR[1])
    tx = np.interp(grid.x[inside], x, t)  # the record's force at those positions
    expect = 140.0 + 10.0 * np.sin(2 * np.pi * 2.0 * tx)
    assert np.max(np.abs(ref.force[inside] - expect)) < 0.05  # N (the filter's 2 Hz gain)


def test_csv_with_time_and_x_gives_its_profile(tmp_path, grid):
    t, x, _v, force = _samples(grid)
    p = tmp_path / "tx.csv"
    rows = "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in zip(t, x, force, strict=True))
    p.write_text("# speed_kmh = 192\ntime,x,contact_force\n" + rows)
    ref = load_reference(p, grid.x, SECTOR, 192.0, x_at_t0=grid.x_start)
    assert ref.profile is not None
    _same_motion(grid, record_profile(ref, load_case("ca220-small")), 1e-5)


def test_time_record_with_speed_column_gives_its_profile(tmp_path, grid):
    t, _x, v, force = _samples(grid)
    p = tmp_path / "tv.csv"
    rows = "".join(f"{a!r},{c!r},{3.6 * b!r}\n" for a, b, c in zip(t, v, force, strict=True))
    p.write_text("time,contact_force,speed_kmh\n" + rows)
    ref = load_reference(p, grid.x, SECTOR, 192.0, x_at_t0=grid.x_start)
    _same_motion(grid, record_profile(ref, load_case("ca220-small")), 1e-5)


def test_constant_speed_record_has_no_profile(tmp_path, grid):
    t = grid.time
    p = tmp_path / "c.csv"
    rows = "".join(f"{a!r},{V * a + grid.x_start!r},140\n" for a in t)
    p.write_text("# speed_kmh = 192\ntime,x,contact_force\n" + rows)
    assert load_reference(p, grid.x, SECTOR, 192.0).profile is None


@pytest.mark.parametrize(
    ("cell", "words"),
    [("-3", ["line 4", "speed_kmh", "-3, must be > 0"]), ("0", ["line 4", "0, must be > 0"]),
     ("", ["line 4", "speed_kmh", "missing"])],
)  # fmt: skip
def test_bad_speed_in_a_record_is_one_line_naming_file_and_row(tmp_path, cell, words):
    p = tmp_path / "bad.csv"
    p.write_text(f"time,contact_force,speed_kmh\n0,140,192\n0.001,140,192\n0.002,140,{cell}\n")
    with pytest.raises(UserError) as err:
        read_record(p)
    msg = str(err.value)
    assert msg.startswith(str(p)) and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_zero_speed_variable_names_the_sample(tmp_path):
    p = tmp_path / "bad.nc"
    v = np.full(10, V)
    v[6] = 0.0
    xr.Dataset(
        {"contact_force": ("time", np.full(10, 140.0), {"units": "N"}),
         "speed": ("time", v, {"units": "m/s"})},
        coords={"time": ("time", 1e-3 * np.arange(10), {"units": "s"})},
    ).to_netcdf(p)  # fmt: skip
    with pytest.raises(UserError, match=r"bad\.nc: sample 6: speed: speed 0, must be > 0"):
        read_record(p)


@pytest.mark.parametrize(
    ("rows", "words"),
    [("50,192\n250,192\n", ["line 2", "starts at x 50 m", "run's start 40 m"]),
     ("0,192\n200,192\n", ["line 3", "ends at x 200 m", "run's end 215 m"]),
     ("0,192\n100,-1\n250,192\n", ["line 3", "speed -1 km/h must be > 0"])],
)  # fmt: skip
def test_synth_refuses_a_bad_profile_in_one_line(tmp_path, capsys, rows, words):
    prof = tmp_path / "profile.csv"
    prof.write_text("x,speed_kmh\n" + rows)
    argv = ["synth", "ca220-small", "--speed-profile", str(prof), "--out", str(tmp_path / "r.nc")]
    assert main([*argv, "--no-cache"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and str(prof) in err[0]
    for w in words:
        assert w in err[0], err[0]


@pytest.mark.slow
def test_a_record_at_varying_speed_identifies(tmp_path, basis_cache):
    """A +-8 % ramp record through the GN path: the forward at the record's truth follows its
    profile (its force is the record's; at constant speed it is not), and a short GN run on
    force and survey ends without error."""
    from inverse.evaluator import EvalRequest
    from problem.gn import build_gn
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    prof = tmp_path / "ramp.csv"
    prof.write_text("x,speed_kmh\n0,176.64\n40,176.64\n215,207.36\n250,207.36\n")
    common = ["--n-modes", "60", "--cache-dir", str(basis_cache)]
    ref = tmp_path / "ramp.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--speed-profile"]
    argv += [str(prof), "--survey", "masts+midspan", "--out", str(ref), *common]
    assert main(argv) == 0
    fspec = ForwardSpec("ca220-small", n_modes=60, cache_dir=str(basis_cache))
    spec = IdentificationSpec(fspec, (Observation("force", str(ref)),), "GN", spans=(3, 3))
    gn = build_gn(spec)
    forward = gn.forward_factory.build()
    grid = time_grid(load_case("ca220-small"))
    record = load_reference(ref, grid.x, SECTOR, 192.0, x_at_t0=grid.x_start)
    inside = (grid.x >= SECTOR[0]) & (grid.x <= SECTOR[1])
    err = forward(EvalRequest(gn.truth)).force[inside] - record.force[inside]
    assert np.sqrt(np.mean(err**2)) < 0.05  # N: the spline onto the grid
    forward.speed_profile = None  # the same forward at the constant nominal speed
    err = forward(EvalRequest(gn.truth)).force[inside] - record.force[inside]
    assert np.sqrt(np.mean(err**2)) > 5.0  # N
    cfg = tmp_path / "gn.toml"
    keys = ["max_iterations = 1", "cutoffs = []", "multistart_starts = 0"]
    keys += ["curvature_directions = 0", "polish_directions = 0", "max_swap_rounds = 0"]
    cfg.write_text("[gn]\n" + "\n".join(keys) + "\n")
    out = tmp_path / "gn.nc"
    argv = ["identify", "ca220-small", "--reference", str(ref), "--survey"]
    argv += [str(tmp_path / "ramp.survey.csv"), "--algorithm", "GN", "--spans", "3:3"]
    argv += ["--config", str(cfg), "--out", str(out), *common]
    assert main(argv) == 0
    with xr.open_dataset(out) as ds:
        assert np.all(np.isfinite(ds.estimate.values)) and ds.estimate.size == 16
        assert np.all(np.isfinite(ds.nuisance_estimate.values))


def test_constant_speed_column_is_the_record_speed(tmp_path, grid):
    x = grid.x_start + (150.0 / 3.6) * grid.time
    p = tmp_path / "slow.csv"
    rows = "".join(f"{a!r},140,150\n" for a in x)
    p.write_text("x,contact_force,speed_kmh\n" + rows)
    assert read_record(p).speed == pytest.approx(150.0 / 3.6)
    with pytest.raises(UserError, match=r"150\.00 km/h differs from the case speed 192\.00"):
        load_reference(p, grid.x, SECTOR, 192.0)


def test_profile_record_fills_the_model_grid_to_its_end(tmp_path, grid):
    """A record that ends where its run ends, at another speed than the nominal one, leaves no
    NaN on the model grid (a further low-pass of the continuation filters the whole grid)."""
    t, x, v, force = _samples(grid)
    keep = x < grid.x[-1] - 0.01  # m: the record ends within a sample before the grid
    t, x, v, force = t[keep], x[keep], v[keep], force[keep]
    p = tmp_path / "end.nc"
    xr.Dataset(
        {"contact_force": ("time", force, {"units": "N"}), "speed": ("time", v, {"units": "m/s"})},
        coords={"time": ("time", t, {"units": "s"}), "x": ("time", x, {"units": "m"})},
        attrs={"speed_kmh": 192.0},
    ).to_netcdf(p)
    ref = load_reference(p, grid.x, SECTOR, 192.0, x_at_t0=grid.x_start)
    assert grid.x[-1] > x[-1] and np.all(np.isfinite(ref.force))
