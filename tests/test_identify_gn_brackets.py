"""``catenary identify --algorithm GN --parameters all``: the mast (bracket) parameters of the
identified spans are variables beside the droppers; a survey at the masts pins the messenger
height and the stagger there, not the steady-arm height (its std stays near the prior's)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ


@pytest.mark.slow
def test_gn_frees_the_mast_parameters_of_the_spans(tmp_path, basis_cache):
    cache = basis_cache
    ref = tmp_path / "ref.nc"
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3"]
    argv += ["--survey", "masts+midspan", "--survey-std", "1e-3", "--out", str(ref), *common]
    assert main(argv) == 0
    out = tmp_path / "gn.nc"
    argv = ["identify", "ca220-small", "--survey", str(tmp_path / "ref.survey.csv")]
    argv += ["--algorithm", "GN", "--spans", "3:3", "--parameters", "all", "--out", str(out)]
    assert main([*argv, *common]) == 0
    with xr.open_dataset(ref) as r:
        truth = dict(
            zip([str(n) for n in r.parameter.values], r.true_parameters.values, strict=True)
        )
    with xr.open_dataset(out) as ds:
        names = [str(n) for n in ds.parameter.values]
        assert len(names) == 16 + 3
        assert [n for n in names if not n.startswith("L_d")] == ["H_mw.m03", "H_sa.m03", "Y_sa.m03"]
        est = dict(zip(names, ds.estimate.values, strict=True))
        std = dict(zip(names, ds.posterior_std.values, strict=True))
        prior = dict(zip(names, ds.prior_std.values, strict=True))
        for n in names[16:]:
            assert abs(est[n] - truth[n]) < 4.0 * std[n], n
        for n in ("H_mw.m03", "Y_sa.m03"):
            assert std[n] < 0.25 * prior[n], n  # the survey at the mast pins them
        assert std["H_sa.m03"] > 0.5 * prior["H_sa.m03"]  # the survey does not: reported


def test_parameters_option_is_for_gn_only(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "catenary", "identify", "ca220-small", "--reference", "x.nc",
         "--algorithm", "A4", "--parameters", "all", "--out", str(tmp_path / "x.nc"),
         "--no-cache"],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert "--parameters" in r.stderr and "GN" in r.stderr
