"""ErrorFc (equation 1) and reading/validating reference records."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from common.errors import UserError
from inverse.objective import Window, error_fc, span_window, windows_for
from inverse.reference import load_reference, read_record

V = 192 / 3.6  # m/s


def test_error_fc_closed_forms():
    x = np.linspace(0, 100, 10001)[:-1]
    ref = 140 + 10 * np.sin(x)
    w = Window("global", 0.0, 100.0)
    assert error_fc(ref + 3.0, ref, x, w) == pytest.approx(3.0)
    # RMS of a sinusoid over whole periods: a / sqrt(2)
    f = ref + 4.0 * np.sin(2 * np.pi * x / 10.0)
    assert error_fc(f, ref, x, w) == pytest.approx(4.0 / np.sqrt(2), rel=1e-9)
    # the window selects samples: error only in [50, 60) -> sqrt(10/100) of it globally
    g = ref + np.where((x >= 50) & (x < 60), 2.0, 0.0)
    assert error_fc(g, ref, x, Window("span", 50.0, 60.0)) == pytest.approx(2.0)
    assert error_fc(g, ref, x, w) == pytest.approx(2.0 * np.sqrt(0.1))
    assert error_fc(g, ref, x, Window("s", 0.0, 50.0)) == 0.0
    with pytest.raises(ValueError, match="holds no sample"):
        error_fc(g, ref, x, Window("s", 200.0, 300.0))


def test_windows():
    mast_x = np.array([0.0, 50.0, 110.0, 165.0])
    ws = windows_for(mast_x, (1, 2, 3), (50.0, 165.0))
    assert set(ws) == {"global", "span 2", "span 3"}
    assert (ws["span 2"].x0, ws["span 2"].x1) == (50.0, 110.0)
    assert span_window(mast_x, 1, (20.0, 165.0)).x0 == 20.0


FILTERED = {"lowpass_hz": 20.0, "lowpass_kind": "butterworth-zero-phase", "lowpass_order": 4}


def _nc(path, coord="x", units="N", speed_kmh=192.0, n=2001, length=200.0):
    """A record of a linear force, stated as filtered by the model's filter (compared as is)."""
    s = np.linspace(0, length if coord == "x" else length / V, n)
    x = s if coord == "x" else s * V
    ds = xr.Dataset(
        {"contact_force": (coord, 100 + 0.5 * x, {"units": units, **FILTERED})},
        coords={coord: (coord, s, {"units": "m" if coord == "x" else "s"})},
    )
    if speed_kmh is not None:
        ds.attrs["speed_kmh"] = speed_kmh
    ds.to_netcdf(path)
    return path


def test_netcdf_x_and_time(tmp_path):
    grid = np.arange(20.0, 180.0, 0.37)
    ref = load_reference(_nc(tmp_path / "a.nc"), grid, (20.0, 180.0), 192.0)
    np.testing.assert_allclose(ref.force, 100 + 0.5 * grid, rtol=1e-12)  # linear: exact
    assert ref.speed == pytest.approx(V)
    r2 = load_reference(_nc(tmp_path / "b.nc", coord="time"), grid, (20.0, 180.0), 192.0)
    np.testing.assert_allclose(r2.force, 100 + 0.5 * grid, rtol=1e-9)
    r3 = load_reference(_nc(tmp_path / "c.nc", units="newton"), grid, (20.0, 180.0), 192.0)
    assert r3.fingerprint == ref.fingerprint


def test_csv(tmp_path):
    p = tmp_path / "r.csv"
    t = np.linspace(0, 4.0, 401)
    rows = "\n".join(f"{a},{120 + 2 * a}" for a in t)
    stated = "".join(f"# {k} = {v}\n" for k, v in FILTERED.items())
    p.write_text(f"# speed_kmh = 192.2\n# units = N\n{stated}time,contact_force\n{rows}\n")
    grid = np.linspace(10.0, 200.0, 50)
    ref = load_reference(p, grid, (10.0, 200.0), 192.0, x_at_t0=0.0)
    np.testing.assert_allclose(ref.force, 120 + 2 * grid / (192.2 / 3.6), rtol=1e-9)
    q = tmp_path / "q.csv"  # no speed in the file: from the command line
    q.write_text(f"{stated}time,contact_force\n{rows}\n")
    assert load_reference(q, grid, (10.0, 200.0), 192.0, speed_kmh=192.0).speed == V
    with pytest.raises(UserError, match="needs a speed"):
        load_reference(q, grid, (10.0, 200.0), 192.0)


def test_bad_references(tmp_path):
    grid = np.arange(20.0, 180.0, 0.5)
    sec = (20.0, 180.0)
    with pytest.raises(UserError, match=r"k\.nc: contact_force: units are 'kN'.*multiply by 1000"):
        load_reference(_nc(tmp_path / "k.nc", units="kN"), grid, sec, 192.0)
    with pytest.raises(UserError, match=r"units must be 'N'"):
        load_reference(_nc(tmp_path / "u.nc", units="lbf"), grid, sec, 192.0)
    with pytest.raises(UserError, match=r"s\.nc: speed: 200.00 km/h differs .* 192.00 km/h"):
        load_reference(_nc(tmp_path / "s.nc", speed_kmh=200.0), grid, sec, 192.0)
    load_reference(_nc(tmp_path / "ok.nc", speed_kmh=192.4), grid, sec, 192.0)  # within 0.5
    with pytest.raises(UserError, match=r"sh\.nc: x: record covers x 0.00\.\.100.00 m, shorter"):
        load_reference(_nc(tmp_path / "sh.nc", length=100.0), grid, sec, 192.0)
    p = tmp_path / "kn.csv"
    p.write_text("x,contact_force_kN\n0,0.1\n1,0.1\n")
    with pytest.raises(UserError, match=r"kn\.csv: contact_force_kn: force in kN"):
        load_reference(p, grid, sec, 192.0)
    with pytest.raises(UserError, match="not found"):
        load_reference(tmp_path / "none.nc", grid, sec, 192.0)


@pytest.mark.parametrize(
    "row, message",
    [
        ("1.0,", r"bad\.csv: line 4, column contact_force: empty cell"),
        ("1.0,abc", r"bad\.csv: line 4, column contact_force: 'abc' is not a number"),
        ("x1,140", r"bad\.csv: line 4, column x: 'x1' is not a number"),
        ("1.0,140,3", r"bad\.csv: line 4: 3 cells, the header has 2"),
    ],
)
def test_csv_bad_cell_names_line_and_column(tmp_path, row, message):
    p = tmp_path / "bad.csv"
    p.write_text(f"# speed_kmh = 192\nx,contact_force\n0.0,140\n{row}\n2.0,141\n")
    with pytest.raises(UserError, match=message):
        read_record(p)


def test_a_record_states_its_filter_in_full_or_is_refused(tmp_path):
    grid = np.arange(20.0, 180.0, 0.5)
    sec = (20.0, 180.0)
    rows = "\n".join(f"{a},{140 + np.sin(a)}" for a in np.linspace(0, 200, 2001))
    cases = [
        ("# lowpass_hz = 20\n", r"p\.csv: contact_force: .*missing lowpass_kind, lowpass_order"),
        (
            "# lowpass_hz = 20\n# lowpass_kind = chebyshev\n# lowpass_order = 4\n",
            r"p\.csv: contact_force: lowpass_kind 'chebyshev' is a filter the tool cannot "
            r"reproduce .*give the raw force",
        ),
        (
            "# lowpass_hz = 20\n# lowpass_kind = butterworth-zero-phase\n# lowpass_order = 2.5\n",
            r"lowpass_order must be an integer in 1\.\.12",
        ),
    ]
    p = tmp_path / "p.csv"
    for stated, message in cases:
        p.write_text(f"# speed_kmh = 192\n{stated}x,contact_force\n{rows}\n")
        with pytest.raises(UserError, match=message):
            load_reference(p, grid, sec, 192.0)
    p.write_text(f"# speed_kmh = 192\nx,contact_force_filtered\n{rows}\n")
    with pytest.raises(UserError, match=r"contact_force_filtered: filtered by an unknown filter"):
        load_reference(p, grid, sec, 192.0)
    q = tmp_path / "q.nc"
    x = np.linspace(0, 200, 2001)
    xr.Dataset(
        {"contact_force_filtered": ("x", 140 + np.sin(x), {"units": "N"})}, coords={"x": x}
    ).to_netcdf(q)
    with pytest.raises(UserError, match=r"q\.nc: contact_force_filtered: .*unknown filter.*raw"):
        load_reference(q, grid, sec, 192.0)
    uneven = tmp_path / "uneven.csv"
    xs = np.linspace(0, 200, 2001)
    xs[1000] += 0.05
    body = "\n".join(f"{a!r},140" for a in xs)
    uneven.write_text(f"# speed_kmh = 192\nx,contact_force\n{body}\n")
    with pytest.raises(UserError, match=r"uneven\.csv: x: samples must be uniform"):
        load_reference(uneven, grid, sec, 192.0)


def test_a_raw_record_is_filtered_at_its_own_rate_then_put_on_the_grid():
    """A 5 Hz tone plus a 200 Hz tone sampled at 1 kHz: the 20 Hz filter removes the 200 Hz
    tone before the record is put on a 2 kHz grid (no interpolation of the raw signal)."""
    import tempfile
    from pathlib import Path

    t = np.arange(0, 4.0, 1e-3)
    f = 140 + 10 * np.sin(2 * np.pi * 5 * t) + 30 * np.sin(2 * np.pi * 200 * t)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "r.csv"
        rows = "\n".join(f"{a!r},{b!r}" for a, b in zip(t, f, strict=True))
        p.write_text(f"# speed_kmh = 192\ntime,contact_force\n{rows}\n")
        grid = np.arange(0.5, 3.5, 5e-4) * V
        ref = load_reference(p, grid, (grid[0], grid[-1]), 192.0)
    expect = 140 + 10 * np.sin(2 * np.pi * 5 * grid / V)  # the 20 Hz filter passes 5 Hz
    assert ref.form == "raw" and ref.record_dt == pytest.approx(1e-3)
    assert np.max(np.abs(ref.force - expect)) < 0.02  # 200 Hz gone (30 N -> < 0.02 N)


def test_a_record_at_varying_speed_sampled_uniformly_in_x_is_refused(tmp_path):
    """A record at varying speed is filtered on time (tests/test_speed_records.py): samples
    uniform in x are then not uniform in time, an error naming the sample."""
    grid = np.arange(20.0, 180.0, 0.5)
    sec = (20.0, 180.0)
    x = np.linspace(0, 200, 2001)
    p = tmp_path / "v.nc"
    speed = np.linspace(185.0, 199.0, x.size)  # km/h, a ramp of +-3.6 %
    xr.Dataset(
        {
            "contact_force": ("x", 140 + np.sin(x), {"units": "N"}),
            "speed": ("x", speed, {"units": "km/h"}),
        },
        coords={"x": x},
    ).to_netcdf(p)
    with pytest.raises(UserError, match=r"v\.nc: time: samples must be uniform to be filtered"):
        load_reference(p, grid, sec, 192.0)
    # time beside x: the speed they imply, 192 km/h -> 180 km/h along the record
    v = np.linspace(192.0, 180.0, x.size) / 3.6
    t = np.concatenate([[0.0], np.cumsum(np.diff(x) / (0.5 * (v[1:] + v[:-1])))])
    q = tmp_path / "tx.csv"
    rows = "\n".join(f"{a!r},{b!r},140" for a, b in zip(t, x, strict=True))
    q.write_text(f"# speed_kmh = 192\ntime,x,contact_force\n{rows}\n")
    with pytest.raises(UserError, match=r"tx\.csv: time: samples must be uniform to be filtered"):
        load_reference(q, grid, sec, 192.0)
