"""Gauss-Newton through the CLI on the finite-element model (ca220-small, span 3's droppers):
the machinery on noise-free data (survey of both contact wires at every dropper, weights for
1 mm, plus the force), the result file and its plot; bad survey input is a one-line error."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ


@pytest.mark.slow
def test_gn_recovers_the_droppers_from_force_and_survey(tmp_path, basis_cache):
    cache = basis_cache
    ref = tmp_path / "ref.nc"
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--survey", "droppers"]
    argv += ["--survey-std", "1e-3", "--survey-exact", "--out", str(ref), *common]
    assert main(argv) == 0
    cfg = tmp_path / "gn.toml"
    cfg.write_text("[gn]\nmax_iterations = 8\ncutoffs = []\n")
    out = tmp_path / "gn.nc"
    argv = ["identify", "ca220-small", "--reference", str(ref), "--survey"]
    argv += [str(tmp_path / "ref.survey.csv"), "--algorithm", "GN", "--spans", "3:3"]
    argv += ["--config", str(cfg), "--out", str(out), *common]
    assert main(argv) == 0
    with xr.open_dataset(out) as ds:
        err = (ds.estimate - ds.true_value).values
        assert np.sqrt(np.mean(err**2)) < 0.5e-3  # m: the machinery criterion
        assert np.sqrt(np.mean(ds.true_value.values**2)) > 10e-3  # the design was far off
        assert np.all(ds.identifiability.values > 0.9)
        assert ds.posterior_std.attrs["units"] == "m"
        assert ds.attrs["catenary_kind"] == "identify-gn"
        assert np.all(ds.posterior_std.values < ds.prior_std.values)
        # the posterior from the Hessian of Phi measured in the span of the 4 weakest directions
        assert ds.curvature_ratio.size == 4
        assert np.all(np.isfinite(ds.curvature_ratio.values) & (ds.curvature_ratio.values > 0))
        assert ds.posterior_std_gauss_newton.attrs["units"] == "m"
        # away from twin wires at one height Phi is quadratic at the probe scale
        assert float(ds.curvature_min_eigenvalue) > 1.0
        assert int(ds.curvature_prior_directions) == 0
    png = tmp_path / "gn.png"
    assert main(["plot", str(out), "--out", str(png)]) == 0
    assert png.stat().st_size > 20_000


@pytest.mark.parametrize(
    "row, words",
    [
        ("99.5,contact3,height,5.3,0.001", ["line 2", "wire", "contact3"]),
        ("99.5,contact1,heigth,5.3,0.001", ["line 2", "quantity", "heigth"]),
        ("99.5,contact1,height,5.3,-0.001", ["line 2", "std"]),
        ("9999.0,contact1,height,5.3,0.001", ["line 2", "x", "9999"]),
    ],
)
def test_bad_survey_is_one_line_naming_line_and_column(tmp_path, row, words):
    sv = tmp_path / "bad.csv"
    sv.write_text(f"x,wire,quantity,value,std\n{row}\n")
    r = subprocess.run(
        [sys.executable, "-m", "catenary", "identify", "ca220-small", "--survey", str(sv),
         "--algorithm", "GN", "--out", str(tmp_path / "x.nc"), "--no-cache"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr
    for w in words:
        assert w in lines[0], lines[0]
