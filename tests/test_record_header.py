"""The header of a force record, read once: noise std, true parameters, geometry fingerprint,
contact-height trace; empty for a CSV record or an unreadable file."""

from types import SimpleNamespace

import numpy as np
import pytest
import xarray as xr

from common.errors import UserError
from problem.record_header import geometry_fingerprint, read_record_header


def _layout(names):
    return SimpleNamespace(names=tuple(names))  # true_theta reads only the names


def test_a_synthetic_record_states_its_noise_truth_and_geometry(tmp_path):
    path = tmp_path / "ref.nc"
    x = np.linspace(0.0, 10.0, 11)
    ds = xr.Dataset(
        {
            "true_parameters": ("parameter", [0.001, -0.002]),
            "contact_height": ("x", 5.3 + 0.01 * x, {"std": 0.002}),
        },
        coords={"parameter": ["d1", "d2"], "x": x},
        attrs={"noise_std_N": 2.0, "case": "toy"},
    )
    ds.to_netcdf(path)
    h = read_record_header(str(path))
    assert h.noise_std == 2.0
    theta = h.true_theta(_layout(["d2", "d3", "d1"]))
    assert np.array_equal(theta, [-0.002, 0.0, 0.001])  # a name the file lacks: 0
    assert h.geometry() == geometry_fingerprint("toy", ["d1", "d2"], [0.001, -0.002])
    values, std = h.contact_height_on(np.array([2.5, 7.5]))
    assert std == 0.002 and np.allclose(values, [5.325, 5.375])


def test_a_stated_geometry_fingerprint_wins_and_a_trace_needs_its_std(tmp_path):
    path = tmp_path / "ref.nc"
    x = np.linspace(0.0, 10.0, 11)
    xr.Dataset(
        {"contact_height": ("x", 5.3 + 0 * x)},
        coords={"x": x},
        attrs={"geometry_fingerprint": "abc", "noise_std_N": 0.0},
    ).to_netcdf(path)
    h = read_record_header(str(path))
    assert h.geometry() == "abc" and h.noise_std is None and h.true_theta(_layout(["d1"])) is None
    with pytest.raises(UserError, match=r"ref.nc: contact_height: needs a 'std' attribute"):
        h.contact_height_on(x)


def test_csv_and_unreadable_records_have_an_empty_header(tmp_path):
    csv = tmp_path / "ref.csv"
    csv.write_text("x,contact_force\n0,100\n1,101\n")
    bad = tmp_path / "bad.nc"
    bad.write_text("not netCDF")
    for p in (csv, bad, tmp_path / "missing.nc"):
        h = read_record_header(str(p))
        assert h.attrs == {} and h.geometry() is None and h.noise_std is None
        assert h.contact_height_on(np.zeros(2)) == (None, None)
