"""``catenary report``: the tables of a BO and a GN result, with and without a truth, the
along-track figure, and a one-line error for a file that is not an identification result."""

from __future__ import annotations

import numpy as np
import xarray as xr

from catenary.cli import main
from fem.case import load_case
from problem.parameters import layout_for

RNG = np.random.default_rng(5)


def _layout():
    lay = layout_for(load_case("ca220-small"))
    idx = [i for i, p in enumerate(lay.parameters) if p.kind == "L_d" and p.span == 3]
    return lay, idx


def _gn_file(path, truth=True):
    lay, idx = _layout()
    names = [lay.names[i] for i in idx]
    n = len(names)
    est = RNG.normal(0, 0.01, n)
    std = np.full(n, 0.5e-3)
    data = {
        "estimate": ("parameter", est), "posterior_std": ("parameter", std),
        "lower_bound": ("parameter", np.full(n, -0.025)),
        "upper_bound": ("parameter", np.full(n, 0.025)),
        "posterior_covariance": (("parameter", "parameter_b"), np.diag(std**2)),
        "chi2": ("block", [95.0, 400.0]), "nu": ("block", [90.0, 10.0]),
        "chi2_per_nu": ("block", [95.0 / 90.0, 40.0]), "residual_rms": ("block", [0.3, 0.01]),
        "n_simulations": ((), 321),
    }  # fmt: skip
    if truth:
        data["true_value"] = ("parameter", est + np.linspace(-1e-3, 1e-3, n))
    ds = xr.Dataset(
        data,
        coords={"parameter": names, "parameter_b": names,
                "parameter_x": ("parameter", [lay.parameters[i].x for i in idx]),
                "block": ["force:r.nc", "survey:s.csv"], "block_units": ("block", ["N", "m"])},
        attrs={"catenary_kind": "identify-gn", "case": "ca220-small", "spec": "{}"},
    )  # fmt: skip
    ds.to_netcdf(path)
    return ds


def test_a_gn_result_gives_the_group_table_and_the_misfit_flag(tmp_path, capsys):
    ds = _gn_file(tmp_path / "gn.nc")
    assert main(["report", str(tmp_path / "gn.nc"), "--out", str(tmp_path / "gn.png")]) == 0
    out = capsys.readouterr().out
    err = ds.estimate.values - ds.true_value.values
    rms = 1e3 * np.sqrt(np.mean(err**2))
    inside = int(np.sum(np.abs(err) <= 1.96 * 0.5e-3))
    assert f"L_d      16{rms:14.3f}" in out and f"{inside}/16" in out
    assert "block survey:s.csv: chi2/nu 40" in out and out.count("MISFIT") == 1  # 40 > 3.2
    assert (tmp_path / "gn.png").stat().st_size > 10_000


def test_a_bo_result_with_and_without_a_truth(tmp_path, capsys):
    lay, idx = _layout()
    names = [lay.names[i] for i in idx]
    n = len(names)
    truth = RNG.normal(0, 0.01, n)
    x = np.linspace(60, 200, 500)
    bo = xr.Dataset(
        {"estimate": ("parameter", truth + 2e-3),
         "lower_bound": ("parameter", np.full(n, -0.025)),
         "upper_bound": ("parameter", np.full(n, 0.025)), "n_simulations": ((), 21),
         "parameter_x": ("parameter", [lay.parameters[i].x for i in idx]),
         "subproblem_n_simulations": ("subproblem", [10, 10]),
         "subproblem_global_error": ("subproblem", [20.0, 10.0]), "initial_error": ((), 40.0),
         "reference_force": ("sample", 140 + np.sin(x)), "best_force": ("sample", 140 + x * 0),
         "best_error": ((), 10.0)},
        coords={"parameter": names, "x": ("sample", x)},
        attrs={"catenary_kind": "identify", "algorithm": "A4", "case": "ca220-small",
               "n_evaluations": 21, "sector_x0": 95.0, "sector_x1": 155.0},
    )  # fmt: skip
    bo.to_netcdf(tmp_path / "bo.nc")
    assert main(["report", str(tmp_path / "bo.nc")]) == 0
    out = capsys.readouterr().out
    assert "(no truth" in out and "ErrorFc 40.000 -> 10.0000 N in 21 simulations" in out
    ref = xr.Dataset({"true_parameters": ("parameter", truth)}, coords={"parameter": names})
    ref.to_netcdf(tmp_path / "ref.nc")
    args = ["report", str(tmp_path / "bo.nc"), "--truth", str(tmp_path / "ref.nc")]
    assert main([*args, "--out", str(tmp_path / "bo.png"), "--samples", "0"]) == 0
    assert "L_d      16         2.000         2.000" in capsys.readouterr().out


def test_a_file_that_is_not_an_identification_result_is_a_one_line_error(tmp_path, capsys):
    xr.Dataset(attrs={"catenary_kind": "run"}).to_netcdf(tmp_path / "run.nc")
    assert main(["report", str(tmp_path / "run.nc")]) == 2
    err = capsys.readouterr().err.strip()
    assert "run.nc: attribute catenary_kind: 'run' is not an identification result" in err
    assert "\n" not in err
    assert main(["report", str(tmp_path / "none.nc")]) == 2
    assert main(["report", str(tmp_path / "run.nc"), "--samples", "-1"]) == 2
    assert "--samples: must be in 0..1000" in capsys.readouterr().err


def test_a_result_of_a_case_not_at_hand_gives_the_other_panels(tmp_path, capsys):
    _gn_file(tmp_path / "gn.nc")
    ds = xr.load_dataset(tmp_path / "gn.nc")
    ds.attrs["case"] = "no-such-case"
    ds.to_netcdf(tmp_path / "other.nc")
    assert main(["report", str(tmp_path / "other.nc"), "--out", str(tmp_path / "o.png")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("catenary: warning: report: no wire heights") and "no-such-case" in err
    assert (tmp_path / "o.png").exists()
