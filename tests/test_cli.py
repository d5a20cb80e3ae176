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


def _refused(capsys, *args: str) -> str:
    """Run ``catenary args`` in this process; assert exit status 2 and one line on stderr, no
    traceback; return the line."""
    try:
        rc = main(list(args))
    except SystemExit as e:  # argparse's errors
        rc = e.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, err)
    return lines[0]


@pytest.mark.parametrize(
    "args, words",
    [
        (["static", "ca220-small", "--element-size", "0"], ["--element-size", "(0, 10] m", "'0'"]),
        (["static", "ca220-small", "--element-size", "-1"], ["--element-size", "(0, 10] m"]),
        (["static", "ca220-small", "--element-size", "inf"], ["--element-size", "(0, 10] m"]),
        (["static", "ca220-small", "--element-size", "x"], ["--element-size", "a number"]),
        # 37.5 million DOFs: refused with the estimate before anything is allocated
        (["static", "ca220-small", "--element-size", "1e-4"],
         ["--element-size 0.0001 m", "37500015 DOFs", "94.1 GB", "this machine's"]),
        (["simulate", "ca220-small", "--n-modes", "0"], ["--n-modes", "an integer >= 1"]),
        (["simulate", "ca220-small", "--n-modes", "2.5"], ["--n-modes", "an integer >= 1"]),
        (["simulate", "ca220-small", "--n-modes", "100000"], ["--n-modes", "<= the model's 7740"]),
        (["simulate", "ca220-small", "--f-max", "-5"], ["--f-max", "> 0 Hz"]),
        (["simulate", "ca220-small", "--speed", "0"], ["--speed", "(0, 500] km/h"]),
        (["synth", "ca220-small", "--seed", "-1"], ["--seed", ">= 0"]),
        (["synth", "ca220-small", "--noise-std", "-2"], ["--noise-std", ">= 0 N"]),
        (["synth", "ca220-small", "--survey", "every:-3"], ["--survey", "every:DX", "> 0 m"]),
        (["synth", "ca220-small", "--survey", "sometimes"], ["--survey", "allowed"]),
        (["synth", "ca220-small", "--dropper-spans", "3:30"], ["--dropper-spans", "1..5"]),
        (["synth", "ca220-small", "--bracket-masts", "0:2"], ["--bracket-masts", "1..6"]),
        (["identify", "ca220-small", "--algorithm", "A4", "--n-calls", "0"], ["--n-calls", ">= 1"]),
        (["identify", "ca220-small", "--algorithm", "A9", "--reference", "r.nc"],
         ["--algorithm", "'A9'", "A1, A2, A3, A4, A5, GN"]),
        (["identify", "ca220-small", "--algorithm", "A4", "--reference", "missing.nc"],
         ["--reference", "missing.nc", "not found"]),
        (["identify", "ca220-small", "--algorithm", "GN", "--survey", "s.csv", "--spans", "3:30"],
         ["--spans", "1..5", "'3:30'"]),
        (["identifiability", "ca220-small", "--spans", "0:2"], ["--spans", "1..5"]),
        (["identifiability", "ca220-small", "--geometry", "g.toml"], ["--geometry", "not found"]),
        (["line", "m.toml", "--max-concurrent", "0"], ["--max-concurrent", ">= 1"]),
        (["demo", "--force-std", "0"], ["--force-std", "> 0 N"]),
    ],
)  # fmt: skip
def test_bad_value_refused_up_front_naming_option_and_range(args, words, capsys, tmp_path):
    """Refused before any work: no output written, no basis computed into the cache."""
    out, cache = tmp_path / "out.nc", tmp_path / "cache"
    extra = [] if args[0] in ("line", "demo") else ["--out", str(out)]
    if args[0] in ("simulate", "synth", "identify", "identifiability"):
        extra += ["--cache-dir", str(cache)]
    line = _refused(capsys, *args, *extra)
    for w in words:
        assert w in line, line
    assert not out.exists() and not cache.exists()


def test_case_file_element_size_refused_with_its_memory_estimate(capsys, tmp_path):
    from pathlib import Path

    import fem.cases

    text = (Path(fem.cases.__file__).parent / "ca220-small.toml").read_text()
    assert "element_size = 0.5" in text
    case = tmp_path / "fine.toml"
    case.write_text(text.replace("element_size = 0.5", "element_size = 1e-4"))
    line = _refused(capsys, "static", str(case), "--out", str(tmp_path / "s.nc"))
    assert "simulation.element_size 0.0001 m" in line and "GB" in line, line
    case.write_text(text.replace("element_size = 0.5", "element_size = 0"))
    line = _refused(capsys, "static", str(case), "--out", str(tmp_path / "s.nc"))
    assert "element_size" in line and "(0, 10]" in line, line


def test_model_size_estimate_matches_the_mesh():
    """The estimate counts the DOFs the mesher makes (to the steady-arm hinges) and the
    memory measured for `catenary static` (306 MB at 7746 DOFs, 740 MB at 187 686)."""
    from catenary.commands.arguments import model_size_estimate
    from fem.case import load_case
    from fem.model import discretize

    case = load_case("ca220-small")
    for h in (None, 0.25):
        n_est, need = model_size_estimate(case, h)
        n = discretize(case, h).n_dof
        assert n - 10 <= n_est <= n, (h, n_est, n)
    assert model_size_estimate(case, None)[1] == pytest.approx(306e6, rel=0.1)
    assert model_size_estimate(case, 0.02)[1] == pytest.approx(740e6, rel=0.1)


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
