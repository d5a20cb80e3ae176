"""Several force records fitted together (issue 15) on the finite-element model: ca220-small,
span 3's 16 droppers, one as-built geometry (seed 3) recorded at 192 and at 160 km/h (2 N raw
noise each), plus the noise-free survey at every dropper (weights 1 mm) that brings Gauss-Newton
into the basin. Each record has its own speed (its own simulations), its own nuisances and its
own chi2/nu in identify.nc.

Measured (f_max 20 Hz, 4 iterations): mean dropper posterior std 0.220 mm (192 alone), 0.262 mm
(160 alone), 0.162 mm (both); the joint estimate is within 1.7 sigma of either single one.
Bad input: records of different geometries (their ``geometry_fingerprint``), and identified
spans that the record's sector does not cover, are one-line errors.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ


@pytest.fixture(scope="module")
def records(tmp_path_factory, basis_cache):
    """(folder, common options, {speed: record}, survey) of seed 3 at 192 and 160 km/h."""
    d = tmp_path_factory.mktemp("gn-records")
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(basis_cache)]
    refs = {}
    for v in (192, 160):
        refs[v] = d / f"run{v}.nc"
        argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--speed"]
        argv += [str(v), "--noise-std", "2", "--out", str(refs[v]), *common]
        if v == 192:
            argv += ["--survey", "droppers", "--survey-std", "1e-3", "--survey-exact"]
        assert main(argv) == 0
    return d, common, refs, d / "run192.survey.csv"


def _identify(d, common, refs, survey, label) -> xr.Dataset:
    cfg = d / "gn.toml"
    cfg.write_text(
        "[gn]\ncolumn_margin = 60.0\nmax_iterations = 4\n"
        "cutoffs = []\nmultistart_starts = 0\npolish_directions = 0\n"  # FE stages off
        # the information of record sets: J^T J's posterior (the measured Hessian, 2 Jacobians
        # per variable at two speeds, is tested in tests/test_identify_gn_fe.py)
        "curvature_directions = 0\nhessian_max_variables = 0\n"
        # a fresh Jacobian after every step: 4 steps converge (updated ones need more)
        "jacobian_updates = 0\n"
    )
    out = d / f"gn-{label}.nc"
    argv = ["identify", "ca220-small", "--algorithm", "GN", "--spans", "3:3"]
    for r in refs:
        argv += ["--reference", str(r)]
    argv += ["--survey", str(survey), "--config", str(cfg), "--out", str(out), *common]
    assert main(argv) == 0
    return xr.load_dataset(out)


@pytest.mark.slow
def test_two_speeds_know_more_than_either_alone_and_agree(records):
    d, common, refs, survey = records
    with xr.open_dataset(refs[160]) as a, xr.open_dataset(refs[192]) as b:
        assert a.attrs["speed_kmh"] == 160.0 and b.attrs["speed_kmh"] == 192.0
        assert a.attrs["geometry_fingerprint"] == b.attrs["geometry_fingerprint"]
        assert not np.allclose(a.x.values[:100], b.x.values[:100])  # really another speed
    one = {v: _identify(d, common, [refs[v]], survey, str(v)) for v in refs}
    both = _identify(d, common, [refs[192], refs[160]], survey, "both")
    n = 16
    s_both = both.posterior_std.values[:n]
    for v, ds in one.items():
        s_one = ds.posterior_std.values[:n]
        assert np.all(s_both < s_one), (v, s_both, s_one)
        z = (both.estimate.values[:n] - ds.estimate.values[:n]) / s_one
        assert np.all(np.abs(z) < 2.0), (v, z)
    assert s_both.mean() < 0.8 * min(ds.posterior_std.values[:n].mean() for ds in one.values())
    # each record: its own nuisances and its own chi2/nu (noise 2 N: near 1)
    names = [str(b) for b in both.chi2_per_nu[both.chi2_per_nu.dims[0]].values]
    for r in ("run192.nc", "run160.nc"):
        (k,) = [i for i, b in enumerate(names) if b == f"force:{r}"]
        assert 0.7 < float(both.chi2_per_nu.values[k]) < 1.6
        assert f"nuisance_shift_{r.replace('.', '_')}" in both
    assert np.sqrt(np.mean(both.error.values[:n] ** 2)) < 0.5e-3  # m


def _one_line_error(argv) -> str:
    r = subprocess.run([sys.executable, "-m", "catenary", *argv], capture_output=True,
                       text=True, timeout=600)  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    return lines[0]


def test_records_of_two_geometries_at_one_speed_are_refused(
    fe_reference, second_reference, tmp_path
):
    """Seed 3 and seed 4 at the case speed (192 km/h): refused before any simulation."""
    _, cache, ref = fe_reference
    run192, other = tmp_path / "run192.nc", tmp_path / "seed4.nc"
    shutil.copy(ref, run192)
    shutil.copy(second_reference, other)
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    line = _one_line_error(
        ["identify", "ca220-small", "--algorithm", "GN", "--spans", "3:3", "--reference",
         str(run192), "--reference", str(other), "--out", str(tmp_path / "x.nc"), *common]
    )  # fmt: skip
    for w in ("--reference", "seed4.nc", "run192.nc", "same speed", "geometr"):
        assert w in line, line


def test_spans_outside_the_records_sector_are_refused(fe_reference, tmp_path):
    _, cache, ref = fe_reference
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    line = _one_line_error(
        ["identify", "ca220-small", "--algorithm", "GN", "--spans", "2:3", "--reference",
         str(ref), "--out", str(tmp_path / "x.nc"), *common]
    )  # fmt: skip
    for w in (ref.name, "spans 2..3", "sector"):
        assert w in line, line
