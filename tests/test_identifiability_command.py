"""``catenary identifiability`` on the finite-element model (ca220-small, span 3's droppers):
the Jacobians once at the true geometry of a synthetic record, the posterior of several
observation sets from them, and the data worth of survey points checked against a refit.

Refit (issue 15's verification, once through the commands): base data = the force at 192 km/h
(weights for 20 N raw noise, so that a survey point matters) + both contact wires' height at
every dropper (2 mm); candidates = both wires' height every 2 m. Measured: the top-ranked point
(x 129 m, contact2) is predicted to remove 1.236 mm^2 of the droppers' summed variance
(33.25 mm^2); Gauss-Newton refitted with and without it removes 1.304 mm^2 (5.5 % apart; the test
allows 10 %). The linearised base variance and the refit's agree to 1.6 %.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ

BASE = "force@192+survey:droppers"


@pytest.mark.slow
def test_sets_rank_as_expected_and_the_top_survey_point_is_worth_what_a_refit_says(
    tmp_path, basis_cache
):
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(basis_cache)]
    ref = tmp_path / "ref.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--survey"]
    argv += ["droppers", "--survey-std", "2e-3", "--survey-exact", "--out", str(ref), *common]
    assert main(argv) == 0
    ident = tmp_path / "ident.nc"
    argv = ["identifiability", "ca220-small", "--reference", str(ref), "--spans", "3:3"]
    argv += ["--parameters", "droppers", "--force-std", "20", "--survey-std", "2e-3"]
    for s in (BASE, "force@192", "force@192+force@160", "survey:masts"):
        argv += ["--observables", s]
    argv += ["--worth-candidates", "every:2", "--worth-picks", "3", "--worth-base", BASE]
    assert main([*argv, "--out", str(ident), *common]) == 0
    ds = xr.load_dataset(ident)
    assert ds.attrs["catenary_kind"] == "identifiability"
    assert ds.posterior_std.attrs["units"] == "m" and ds.worth_x.attrs["units"] == "m"
    std = {
        str(s): ds.posterior_std.sel(observation_set=s).values for s in ds.observation_set.values
    }
    assert np.all(std["force@192+force@160"] < std["force@192"])  # a second pass helps
    assert np.all(std[BASE] < std["force@192"])
    assert std["survey:masts"].mean() > 5e-3  # m: masts alone hardly see the droppers
    assert np.all(ds.identifiability.values <= 1.0) and ds.sizes["parameter"] == 16
    dw = ds.worth_variance_reduction.values
    assert np.all(np.diff(dw) <= 1e-12) and dw[0] > 0.01 * ds.worth_target_variance.values[0]

    # refit: Gauss-Newton on the base data, then with the top-ranked point added
    cfg = tmp_path / "gn.toml"
    cfg.write_text(
        "[gn]\ncolumn_margin = 60.0\nmax_iterations = 8\n"
        "cutoffs = []\nmultistart_starts = 0\npolish_directions = 0\n"  # FE stages off
        # the data worth is a J^T J (linearised) figure: refit with that posterior
        "curvature_directions = 0\nhessian_max_variables = 0\n"
        # converged refits: the FE default chi2_tol (0.5) stops them up to 0.7 sigma short
        "chi2_tol = 1e-3\n"
        # a fresh Jacobian after every step: the 8 steps converge (updated ones need more)
        "jacobian_updates = 0\n"
    )
    survey = tmp_path / "ref.survey.csv"
    plus = tmp_path / "plus1.csv"
    row = (f"{float(ds.worth_x[0])!r},{ds.worth_wire.values[0]},{ds.worth_quantity.values[0]},"
           f"{float(ds.worth_value[0])!r},0.002\n")  # fmt: skip
    plus.write_text(survey.read_text().rstrip("\n") + "\n" + row)
    variance = {}
    for label, sv in (("base", survey), ("plus", plus)):
        out = tmp_path / f"gn-{label}.nc"
        argv = ["identify", "ca220-small", "--reference", str(ref), "--survey", str(sv)]
        argv += ["--force-std", "20", "--algorithm", "GN", "--spans", "3:3", "--config", str(cfg)]
        assert main([*argv, "--out", str(out), *common]) == 0
        with xr.open_dataset(out) as g:
            variance[label] = float(np.sum(g.posterior_std.values[:16] ** 2))
    base0 = float(ds.worth_target_variance.values[0])
    assert abs(variance["base"] - base0) <= 0.05 * base0
    actual = variance["base"] - variance["plus"]
    assert abs(actual - dw[0]) <= 0.1 * dw[0], (actual, dw[0])
    png = tmp_path / "ident.png"
    assert main(["plot", str(ident), "--out", str(png)]) == 0
    assert png.stat().st_size > 20_000


@pytest.mark.parametrize(
    "observables, words",
    [
        ("force@192+gps", ["--observables", "'gps'", "unknown", "force@V", "survey:masts"]),
        ("force@900", ["--observables", "force@900", "(0, 500]"]),
        ("force@192+survey:towers", ["--observables", "towers", "masts, midspan, droppers"]),
    ],
)
def test_an_observation_set_the_case_cannot_produce_is_one_line(tmp_path, observables, words):
    r = subprocess.run(
        [sys.executable, "-m", "catenary", "identifiability", "ca220-small", "--observables",
         observables, "--out", str(tmp_path / "x.nc"), "--no-cache"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert not (tmp_path / "x.nc").exists()
