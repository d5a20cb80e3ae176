"""Survey files: CSV and netCDF reading, defaults, and errors naming line and column; survey
heights read as the forward reads them."""

from __future__ import annotations

import numpy as np
import pytest

from common.errors import UserError
from inverse.survey import Survey, read_survey, write_survey_csv

GOOD = """# survey trolley, 2026-12-14
x,wire,quantity,value,std
12.5,contact1,height,5.301,0.001
12.5,contact2,height,5.299,
30.0,messenger,height,6.5,0.002
30.0,contact1,lateral,0.2,0.001
"""


def _write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_csv_with_comments_and_default_std(tmp_path):
    s = read_survey(_write(tmp_path, GOOD), default_std=0.004, x_range=(0, 100))
    np.testing.assert_allclose(s.x, [12.5, 12.5, 30.0, 30.0])
    assert s.wire == ("contact1", "contact2", "messenger", "contact1")
    assert s.quantity == ("height", "height", "height", "lateral")
    np.testing.assert_allclose(s.value, [5.301, 5.299, 6.5, 0.2])
    np.testing.assert_allclose(s.std, [0.001, 0.004, 0.002, 0.001])


def test_std_column_is_optional(tmp_path):
    p = _write(tmp_path, "x,wire,quantity,value\n1,contact1,height,5.3\n")
    assert read_survey(p, default_std=0.002).std.tolist() == [0.002]
    with pytest.raises(UserError, match=r"line 2: column std: empty and no default"):
        read_survey(p)


def test_csv_and_netcdf_round_trip(tmp_path):
    import xarray as xr

    s = read_survey(_write(tmp_path, GOOD), default_std=0.004)
    write_survey_csv(tmp_path / "out.csv", s)
    back = read_survey(tmp_path / "out.csv")
    np.testing.assert_array_equal(back.value, s.value)
    np.testing.assert_array_equal(back.std, s.std)
    ds = xr.Dataset(
        {
            "x": ("point", s.x, {"units": "m"}),
            "wire": ("point", np.array(s.wire)),
            "quantity": ("point", np.array(s.quantity)),
            "value": ("point", s.value, {"units": "m"}),
        }
    )
    ds.to_netcdf(tmp_path / "s.nc")
    nc = read_survey(tmp_path / "s.nc", default_std=0.003)
    assert nc.wire == s.wire and nc.quantity == s.quantity
    np.testing.assert_array_equal(nc.value, s.value)
    assert nc.std.tolist() == [0.003] * 4


@pytest.mark.parametrize(
    "row, message",
    [
        (
            "150,contact1,height,5.3,0.001",
            r"line 3: column x: 150 m is outside the case \[0, 100\]",
        ),
        ("10,contact3,height,5.3,0.001", r"line 3: column wire: 'contact3' \(allowed: messenger"),
        ("10,contact1,stagger,5.3,0.001", r"line 3: column quantity: 'stagger' \(allowed: height"),
        ("10,contact1,height,5.3,-0.001", r"line 3: column std: must be > 0 m, got -0.001"),
        ("10,contact1,height,abc,0.001", r"line 3: column value: not a number: 'abc'"),
        ("10,contact1,height,5.3", r"line 3: has 4 columns, the header 5"),
        ("nan,contact1,height,5.3,0.001", r"line 3: column x: must be finite"),
    ],
)
def test_bad_rows_name_line_and_column(tmp_path, row, message):
    text = "x,wire,quantity,value,std\n1,contact1,height,5.3,0.001\n" + row + "\n"
    p = _write(tmp_path, text)
    with pytest.raises(UserError, match=rf"s\.csv: {message}"):
        read_survey(p, x_range=(0.0, 100.0))


def test_bad_header_and_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"line 1: header: .*missing quantity.*unknown qty"):
        read_survey(_write(tmp_path, "x,wire,qty,value\n1,contact1,height,5\n"))
    with pytest.raises(UserError, match="survey file not found"):
        read_survey(tmp_path / "none.csv")
    with pytest.raises(UserError, match="--survey-std: must be > 0"):
        read_survey(_write(tmp_path, GOOD), default_std=-1.0)


def test_netcdf_bad_units_and_values(tmp_path):
    import xarray as xr

    ds = xr.Dataset(
        {
            "x": ("point", [1.0, 2.0], {"units": "mm"}),
            "wire": ("point", np.array(["contact1", "contact1"])),
            "quantity": ("point", np.array(["height", "height"])),
            "value": ("point", [5.3, 5.3], {"units": "m"}),
            "std": ("point", [0.001, 0.001], {"units": "m"}),
        }
    )
    ds.to_netcdf(tmp_path / "a.nc")
    with pytest.raises(UserError, match=r"a\.nc: x: units must be 'm', got 'mm'"):
        read_survey(tmp_path / "a.nc")
    ds["x"].attrs["units"] = "m"
    ds["wire"] = ("point", np.array(["contact1", "feeder"]))
    ds.to_netcdf(tmp_path / "b.nc")
    with pytest.raises(UserError, match=r"b\.nc: row 1: column wire: 'feeder'"):
        read_survey(tmp_path / "b.nc")


def test_survey_points():
    s = Survey("s", np.array([1.0]), ("contact2",), ("lateral",), np.array([0.1]), np.array([1e-3]))
    assert s.points() == [(1.0, "contact2", "lateral")]
    assert len(s) == 1


def test_survey_plans():
    from inverse.survey import noisy_survey, survey_plan

    masts = [0.0, 50.0, 100.0]
    droppers = [10.0, 20.0, 30.0, 10.0]
    assert survey_plan("droppers", masts, droppers) == [
        (x, w, "height") for x in (10.0, 20.0, 30.0) for w in ("contact1", "contact2")
    ]
    m = survey_plan("masts", masts, droppers)
    assert len(m) == 3 * 5
    assert (50.0, "messenger", "height") in m and (50.0, "contact2", "lateral") in m
    mm = survey_plan("masts+midspan", masts, droppers)
    assert len(mm) == 15 + 4 and (75.0, "contact1", "height") in mm
    assert len(survey_plan("every:25", masts, droppers)) == 2 * 5
    assert survey_plan("none", masts, droppers) == []
    assert survey_plan("masts", masts, droppers, x_range=(40.0, 100.0))[0][0] == 50.0
    with pytest.raises(UserError, match="--survey: 'trolley' \\(allowed: droppers"):
        survey_plan("trolley", masts, droppers)
    with pytest.raises(UserError, match="every:DX needs DX > 0 m"):
        survey_plan("every:-1", masts, droppers)
    pts = survey_plan("every:25", masts, droppers)
    a = noisy_survey("s", pts, np.full(len(pts), 5.3), 2e-3, seed=4)
    b = noisy_survey("s", pts, np.full(len(pts), 5.3), 2e-3, seed=4)
    np.testing.assert_array_equal(a.value, b.value)
    assert 0 < np.abs(a.value - 5.3).max() < 0.01 and a.std.tolist() == [2e-3] * len(pts)


def test_survey_height_is_the_forwards_static_height(small):
    """The surveys read the contact-wire height the forward reads (3-D chord Hermite), to the
    bit, at nodes and between them."""
    from mpi4py import MPI

    from fem.path_geometry import path_geometry
    from fem.static import solve_static
    from problem.surveys import survey_values

    model, design = small
    state = solve_static(model, design, None, MPI.COMM_SELF)
    geo = path_geometry(model, state)
    x = np.linspace(model.case.mast_x[0], model.case.mast_x[-1], 37)
    for w, wire in ((0, "contact1"), (1, "contact2")):
        got = survey_values(model, state, [(xk, wire, "height") for xk in x])
        np.testing.assert_array_equal(got, [geo.static_height(w, xk) for xk in x])
