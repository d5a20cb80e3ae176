"""End to end on the finite-element model: synthesise an as-built reference of ca220-small and
identify its dropper lengths with A4 (reduced budget so the test fits CI).

Measured with a larger budget and modes below 60 Hz (20 calls per pair, 8 passes, 1282
simulations): ErrorFc 47.3 N -> 2.6 N (18x); docs/bayesian-optimisation.md has the curve and
the recovered lengths.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from catenary.cli import main
from tests.conftest import FE_F_MAX_HZ

pytestmark = pytest.mark.slow


def test_synthetic_reference_holds_truth_and_statistics(fe_reference):
    _, _, ref = fe_reference
    with xr.open_dataset(ref) as ds:
        truth = ds.true_parameters
        droppers = [str(n).startswith("L_d.s03") for n in ds.parameter.values]
        assert np.count_nonzero(truth.values[droppers]) == 16
        assert np.all(np.abs(truth.values) <= 0.025 + 1e-12)
        others = [not d for d in droppers]
        assert np.all(truth.values[others] == 0.0)  # no Table 3 masts in the small case
        assert ds.contact_force.attrs["units"] == "N"
        assert 130.0 < float(ds.mean_contact_force) < 155.0  # static uplift 142 N


def test_a4_on_span_3_reduces_error(fe_reference, tmp_path):
    """Two passes of A4 over span 3 (16 calls per pair), modes below 20 Hz: measured ErrorFc
    54.0 N -> 17.5 N (3.1x). Lowering ErrorFc does not bring the geometry to the truth: some
    pairs land in wrong basins (docs/bayesian-optimisation.md)."""
    _, cache, ref = fe_reference
    d = tmp_path
    cfg = d / "bo.toml"
    cfg.write_text(
        "seed = 0\n[bo]\nn_calls = 16\nbatch_size = 4\nacq_func = 'EI'\n"
        "acq_optimizer = 'sampling'\nn_points = 2000\nn_initial_points = 3\n"
        "gp_noise = 1e-8\nxi = 1e-4\ntransform = 'mse'\n"
        "[schedule]\nmax_inner = 2\nmin_rel_decrease = 0.0\n"
    )
    out = d / "identify.nc"
    argv = ["identify", "ca220-small", "--reference", str(ref), "--algorithm", "A4"]
    argv += ["--spans", "3:3", "--config", str(cfg), "--f-max", str(FE_F_MAX_HZ)]
    assert main([*argv, "--cache-dir", str(cache), "--out", str(out)]) == 0
    with xr.open_dataset(out) as ds:
        initial = float(ds.initial_error)
        best = float(ds.best_error)
        n_eval = int(ds.attrs["n_evaluations"])
        n_subs = ds.subproblem_n_simulations.values
        x = ds.x.values
        sector = (x >= ds.attrs["sector_x0"]) & (x < ds.attrs["sector_x1"])  # [x0, x1)
        misfit = (ds.best_force.values - ds.reference_force.values)[sector]
        moved = np.count_nonzero(ds.estimate.values)
    assert initial > 20.0
    assert best < initial / 2.5
    # the stored best error is the RMS misfit of the stored best force over the sector (eq. 1)
    assert best == pytest.approx(float(np.sqrt(np.mean(misfit**2))), rel=1e-9)
    # every evaluation belongs to a subproblem, plus the initial and the final run
    assert n_eval == int(n_subs.sum()) + 2 and n_eval >= 16 * 16
    assert moved >= 8  # the search moved most of the 16 droppers away from the design


def test_budget_exits_0_with_a_result_and_continues_to_the_fresh_run(fe_reference, tmp_path):
    """`catenary identify --max-evaluations 9` exits 0 with a valid identify.nc (stop_reason
    budget); rerun with 13, the first 9 are replayed; equal to a fresh run with 13."""
    from tests.conftest import FE_TINY_CONFIG

    _, cache, ref = fe_reference
    cfg = tmp_path / "bo.toml"
    bo = FE_TINY_CONFIG["bo"]
    cfg.write_text(
        "seed = 0\n[bo]\n"
        + "".join(f"{k} = {v!r}\n" for k, v in bo.items()).replace("'", '"')
        + "[schedule]\nmax_inner = 1\n"
    )

    def run(out, budget):
        argv = ["identify", "ca220-small", "--reference", str(ref), "--algorithm", "A4"]
        argv += ["--spans", "3:3", "--config", str(cfg), "--f-max", str(FE_F_MAX_HZ)]
        argv += ["--cache-dir", str(cache), "--out", str(out), "--max-evaluations", str(budget)]
        assert main(argv) == 0

    out = tmp_path / "id.nc"
    run(out, 9)
    with xr.open_dataset(out) as ds:
        assert ds.attrs["stop_reason"] == "budget" and ds.sizes["evaluation"] == 9
    run(out, 13)
    fresh = tmp_path / "fresh.nc"
    run(fresh, 13)
    with xr.open_dataset(out) as a, xr.open_dataset(fresh) as b:
        assert int(a.attrs["n_replayed"]) == 9 and int(a.attrs["n_simulated_this_run"]) == 4
        assert int(b.attrs["n_replayed"]) == 0
        np.testing.assert_array_equal(a.estimate.values, b.estimate.values)
        np.testing.assert_array_equal(a.evaluation_error.values, b.evaluation_error.values)
