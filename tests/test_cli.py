"""The command line: files written, plots drawn, bad input reported on one line (exit 2)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "catenary", *args], capture_output=True, text=True, timeout=300
    )


def test_static_writes_netcdf_with_units_and_plots(tmp_path):
    out = tmp_path / "static.nc"
    assert main(["static", "ca220-small", "--out", str(out)]) == 0
    with xr.open_dataset(out) as ds:
        for name in ("wire_z", "dropper_length", "dropper_tension", "steady_arm_height"):
            assert "units" in ds[name].attrs
        h = ds["steady_arm_height"].values[1:-1]
        assert np.allclose(h, 5.3, atol=1e-3)
        assert ds.sizes["dropper"] == 48
        assert set(ds["dropper_wire"].values) == {1, 2}
    png = tmp_path / "static.png"
    assert main(["plot", str(out), "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, words",
    [
        (["static", "no-such-case", "--out", "x.nc"], ["no-such-case", "built-in cases"]),
        (["plot", "missing.nc"], ["missing.nc", "not found"]),
    ],
)
def test_bad_input_is_one_line_without_traceback(args, words, tmp_path):
    r = _run(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1
    for w in words:
        assert w in lines[0]


def test_geometry_out_of_bounds_names_file_parameter_and_bounds(tmp_path):
    geo = tmp_path / "geo.toml"
    geo.write_text('[parameters]\n"L_d.s03.p1.w1" = 0.2\n')
    r = _run("static", "ca220-small", "--geometry", str(geo), "--out", str(tmp_path / "s.nc"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "geo.toml" in r.stderr and "L_d.s03.p1.w1" in r.stderr and "0.025" in r.stderr
    assert not (tmp_path / "s.nc").exists()


def test_gn_report_says_where_the_posterior_is_the_prior():
    from dataclasses import replace
    from types import SimpleNamespace as NS

    from catenary.commands.identify import _gn_report
    from inverse.posterior import MeasuredCurvature

    class Layout(list):
        parameters = property(lambda self: list(self))

    z = np.zeros(2)
    gn = NS(layout=Layout([NS(kind="L_d")] * 2), truth=None)
    cv = MeasuredCurvature(np.eye(2), np.ones(2), np.ones(2), np.ones(2), np.eye(2), "hessian")
    res = NS(std=z + 1e-3, identifiability=z + 0.9, theta=z, block_names=["force"],
             fit=NS(rms=[0.3], chi2_per_nu=[1.0]), accepted_fraction=1.0,
             counts=NS(to_dict=lambda: {}), curvature=cv)  # fmt: skip
    assert "posterior is the prior" not in _gn_report(gn, res, "out.nc")
    res.curvature = replace(cv, min_eigenvalue=-40.0, prior_directions=2)
    text = _gn_report(gn, res, "out.nc")
    assert "lowest eigenvalue -40" in text
    assert "in 2 direction(s) the posterior is the prior" in text


def test_a_record_of_another_modal_basis_is_named(tmp_path):
    from types import SimpleNamespace as NS

    from problem.record_header import read_record_header
    from problem.setup import ForwardSetup

    rec = tmp_path / "ref.nc"
    xr.Dataset(attrs={"n_modes": 739, "basis_fingerprint": "3933875b61bd84dd"}).to_netcdf(rec)
    same = NS(spec=NS(n_modes=None), basis=NS(n_modes=739, fingerprint="3933875b61bd84dd"))
    assert ForwardSetup.basis_mismatch(same, read_record_header(str(rec))) is None
    other = NS(spec=NS(n_modes=None), basis=NS(n_modes=1500, fingerprint="a0a0a0a0a0a0a0a0"))
    why = ForwardSetup.basis_mismatch(other, read_record_header(str(rec)))
    assert "739 modes" in why and "uses 1500" in why and "--f-max" in why
    measured = tmp_path / "measured.nc"
    xr.Dataset(attrs={"speed_kmh": 192.0}).to_netcdf(measured)  # no basis attributes
    assert ForwardSetup.basis_mismatch(other, read_record_header(str(measured))) is None


def test_the_cli_prints_a_user_warning_on_one_line(capsys):
    import warnings

    from catenary.cli import _show_warning

    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        warnings.warn("ref.nc: simulated with 739 modes", UserWarning, stacklevel=1)
    err = capsys.readouterr().err
    assert err == "catenary: warning: ref.nc: simulated with 739 modes\n"
