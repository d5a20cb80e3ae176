"""A record is compared through the model's own filter whatever form it comes in.

One synthetic ca220-small record (seed 3, span 3's droppers, 2 N raw noise, modes below 20 Hz)
handed over five ways — netCDF with ``contact_force_filtered``, netCDF with only the raw
``contact_force``, a CSV of the raw force at the model's step, a CSV of the raw force at 1 kHz
(anti-aliased), and that 1 kHz force after a stated causal 20 Hz filter — gives, for each,
force chi2 per data point near 1 at the true geometry (the whitening
follows the record's own sampling), and the same linearised estimate from the truth (one
Gauss-Newton step with the prior, from a Jacobian at the truth) within a fraction of its
posterior std. A raw record taken as filtered (the former behaviour) is 40 N RMS off.
Forms that contradict the spectrum warn; an unknown filter is a one-line error.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scipy.signal import decimate

from catenary.cli import main
from inverse.record_filter import RecordFilter
from inverse.reference import load_reference
from tests.conftest import FE_F_MAX_HZ

pytestmark = pytest.mark.slow

FORMS = ("nc_filtered", "nc_raw", "csv_raw", "csv_raw_1khz", "csv_causal_1khz")
CAUSAL = "# lowpass_hz = 20\n# lowpass_kind = butterworth-causal\n# lowpass_order = 4\n"


def _csv(path, x, force, every: int = 1, extra: str = "") -> None:
    rows = "\n".join(f"{a!r},{f!r}" for a, f in zip(x[::every], force[::every], strict=True))
    path.write_text(f"# speed_kmh = 192\n# units = N\n{extra}x,contact_force\n{rows}\n")


@pytest.fixture(scope="module")
def forms(tmp_path_factory, basis_cache):
    """(folder, basis cache, {form: record file}) of one synthetic record in four forms."""
    d = tmp_path_factory.mktemp("reference-forms")
    cache = basis_cache
    ref = d / "nc_filtered.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--noise-std", "2"]
    argv += ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache), "--out", str(ref)]
    assert main(argv) == 0
    ds = xr.load_dataset(ref)
    ds.drop_vars("contact_force_filtered").to_netcdf(d / "nc_raw.nc")
    x, raw = ds.x.values, ds.contact_force.values
    _csv(d / "csv_raw.csv", x, raw)
    # a measuring system sampling at 1 kHz, behind its anti-aliasing filter (an FIR low-pass
    # at 400 Hz): the noise density in the pass band is that of 2 N white at 2 kHz, i.e. of
    # sqrt(2) N white at 1 kHz, which is the std such a record states
    at_1khz = decimate(raw, 2, ftype="fir", zero_phase=True)
    _csv(d / "csv_raw_1khz.csv", x[::2], at_1khz)
    # ... whose own real-time filter is a causal 20 Hz Butterworth (stated): the simulated
    # force then goes through it too
    causal = RecordFilter("butterworth-causal", 20.0, 4).apply(at_1khz, 1e-3)
    _csv(d / "csv_causal_1khz.csv", x[::2], causal, extra=CAUSAL)
    files = {f: d / (f + (".nc" if f.startswith("nc") else ".csv")) for f in FORMS}
    return d, cache, files


def _problem(cache, path, force_std: float = 2.0):
    from problem.gn import build_gn
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    fwd = ForwardSpec("ca220-small", f_max=FE_F_MAX_HZ, cache_dir=str(cache))
    spec = IdentificationSpec(fwd, (Observation("force", str(path)),), "GN", (3, 3))
    return build_gn(spec.to_dict(), force_std=force_std)


def test_every_form_fits_at_the_truth_and_gives_the_same_estimate(forms):
    from inverse.evaluator import SerialEvaluator
    from inverse.gn.window import jacobian_at
    from problem.gn import gn_run_config

    _, cache, files = forms
    truth = _problem(cache, files["nc_filtered"]).truth
    est, std, chi2n, observed = {}, {}, {}, {}
    for form, path in files.items():
        gn = _problem(cache, path, np.sqrt(2.0) if "1khz" in form else 2.0)
        ev = SerialEvaluator(gn.forward_factory.build())
        J, r = jacobian_at(gn.problem, ev, truth, config=gn_run_config(None))
        par, obs = gn.problem.parameters, gn.problem.observations
        q_std = np.array([q.prior_std for q in obs.nuisances])
        precision = np.concatenate([par.prior_std**-2.0, q_std**-2.0])
        offset = np.concatenate([truth - par.prior_mean, np.zeros(q_std.size)])
        cov = np.linalg.inv(J.T @ J + np.diag(precision))
        n = truth.size
        est[form] = truth - (cov @ (J.T @ r + precision * offset))[:n]  # one GN step
        std[form] = np.sqrt(np.diag(cov))[:n]
        chi2n[form] = float(r @ r) / r.size
        observed[form] = obs.blocks[0].observed
    print({f: round(c, 3) for f, c in chi2n.items()})
    assert 0.8 <= chi2n["nc_filtered"] <= 1.25, chi2n
    for form in FORMS:
        assert abs(chi2n[form] / chi2n["nc_filtered"] - 1.0) < 0.1, (form, chi2n)
        shift = np.abs(est[form] - est["nc_filtered"]) / std[form]
        print(form, "max shift / sigma", shift.max(), "mean sigma (mm)", 1e3 * std[form].mean())
        if form != "csv_causal_1khz":  # one operator, one noise realisation: one estimate
            assert shift.max() < 0.5, (form, shift.max())  # measured 0.39 at 1 kHz
    # the causal record is seen through another operator (its filter after the model's):
    # another estimator from the same data; measured 1.00 of its std at the worst dropper
    shift = np.abs(est["csv_causal_1khz"] - est["nc_filtered"]) / std["csv_causal_1khz"]
    assert shift.max() < 1.5, shift
    # the netCDF and CSV forms of the raw force at the model's step are one record
    np.testing.assert_allclose(observed["nc_raw"], observed["nc_filtered"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(observed["csv_raw"], observed["nc_filtered"], rtol=0, atol=1e-9)
    # at 1 kHz (anti-aliased, filtered at its own rate, then on the grid by a cubic spline):
    # measured 0.032 N RMS from the 2 kHz record, an eighth of the filtered noise (0.27 N)
    d = observed["csv_raw_1khz"] - observed["nc_filtered"]
    assert np.sqrt(np.mean(d**2)) < 0.05, np.sqrt(np.mean(d**2))


def test_a_raw_force_read_as_filtered_is_far_off(forms):
    d, _, files = forms
    ds = xr.load_dataset(files["nc_filtered"])
    raw = ds.contact_force.values
    stated = "# lowpass_hz = 20\n# lowpass_kind = butterworth-zero-phase\n# lowpass_order = 4\n"
    _csv(d / "mislabelled.csv", ds.x.values, raw, extra=stated)
    grid = ds.x.values
    sector = tuple(ds.attrs["analysis_sector_m"])
    with pytest.warns(UserWarning, match="stated as low-passed .* it looks raw"):
        wrong = load_reference(d / "mislabelled.csv", grid, sector, 192.0)
    right = load_reference(files["csv_raw"], grid, sector, 192.0)
    sel = (grid >= sector[0]) & (grid <= sector[1])
    off = np.sqrt(np.mean((wrong.force - right.force)[sel] ** 2))
    assert off > 20.0, off  # the issue measured 40.4 N RMS on span 3's record at 40 Hz


def test_a_filtered_force_in_the_raw_column_warns(forms):
    d, _, files = forms
    ds = xr.load_dataset(files["nc_filtered"])
    _csv(d / "filtered-as-raw.csv", ds.x.values, ds.contact_force_filtered.values)
    with pytest.warns(UserWarning, match="read as the raw force, .* looks low-passed already"):
        load_reference(d / "filtered-as-raw.csv", ds.x.values, tuple(ds.attrs["analysis_sector_m"]),
                       192.0)  # fmt: skip


def test_the_bo_algorithms_compare_a_raw_record_through_the_model_filter(forms):
    from problem.identification import build_problem
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    _, cache, files = forms
    fwd = ForwardSpec("ca220-small", f_max=FE_F_MAX_HZ, cache_dir=str(cache))
    refs = {}
    for form in ("nc_filtered", "csv_raw", "csv_causal_1khz"):
        spec = IdentificationSpec(fwd, (Observation("force", str(files[form])),), "A4", (3, 3))
        refs[form] = build_problem(spec.to_dict()).reference
    a, b = refs["nc_filtered"], refs["csv_raw"]
    inside = np.isfinite(a.force)
    np.testing.assert_allclose(b.force[inside], a.force[inside], rtol=0, atol=1e-9)
    assert a.simulated_filter is None and b.simulated_filter is None and b.form == "raw"
    # a record after another filter: the simulated force goes through that filter as well
    c = refs["csv_causal_1khz"]
    assert c.form == "filtered" and c.simulated_filter.kind == "butterworth-causal"
    # a constant passes a low-pass unchanged (the causal filter starts in its steady state)
    np.testing.assert_allclose(c.simulated(np.full(a.force.size, 140.0)), 140.0, rtol=1e-12)
