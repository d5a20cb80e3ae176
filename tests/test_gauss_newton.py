"""Gauss-Newton identification on toy forwards: closed form, convergence, calibration, swaps,
truncated Jacobian columns, resume, windows, bounds and counts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.errors import UserError
from inverse.evaluator import ForwardResult, SerialEvaluator
from inverse.force_residual import filter_noise
from inverse.gn.config import GNConfig
from inverse.gn.descent import parabola_shrink
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.gn.window import jacobian_at
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from inverse.survey import Survey, SurveyObservation
from tests.support.gn_toys import (
    DT,
    SPEED,
    CausalToy,
    LinearToy,
    SwapToy,
    butter_lowpass,
    central_difference_jacobian,
    dropper_parameters,
    model_grid,
    pair_parameters,
    toy_config,
)

TIGHT = toy_config(xtol=1e-12, ftol=1e-15, chi2_tol=0.0, max_iterations=10)


def _record(toy, x, truth, rng, raw_std=2.0, filt=butter_lowpass, estimate=(), sector=(10, 150)):
    raw = toy.raw_force(truth) + rng.normal(0.0, raw_std, x.size)
    rec = filt(raw, DT) if filt is not None else raw
    return RecordObservation("ref", x, x, rec, sector, SPEED, DT, raw_std, filt, estimate=estimate)


@pytest.mark.parametrize("filtered", [False, True])
def test_linear_gaussian_posterior_equals_closed_form(filtered):
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = LinearToy(par, x, n_survey=6, seed=2)
    rng = np.random.default_rng(5)
    truth = rng.normal(0.0, 0.008, len(par))
    raw_std, survey_std = 1.5, 2e-3
    filt = butter_lowpass if filtered else None
    obs_f = RecordObservation(
        "ref",
        x,
        x,
        toy.base + toy.G @ truth + rng.normal(0, raw_std, x.size),
        (10.0, 150.0),
        SPEED,
        DT,
        raw_std,
        filt,
        estimate=(),
    )
    sv = Survey(
        "s.csv",
        np.linspace(20, 140, 6),
        ("contact1",) * 6,
        ("height",) * 6,
        toy.s0 + toy.S @ truth + rng.normal(0, survey_std, 6),
        np.full(6, survey_std),
    )
    prob = GNProblem(par, ObservationSet([obs_f, SurveyObservation(sv)]))
    res = identify_gn(prob, SerialEvaluator(toy), config=TIGHT)

    # closed form: y = a + G theta + e, e ~ N(0, Sigma), theta ~ N(0, diag(s^2))
    fb = obs_f.blocks[0]
    idx = np.searchsorted(x, fb.x)
    if filtered:
        cov_f = filter_noise(butter_lowpass, DT).covariance(fb.size, obs_f.step, raw_std)
    else:
        cov_f = np.diag(np.full(fb.size, raw_std**2))
    G = np.vstack([toy.G[idx], toy.S])
    y = np.concatenate([fb.observed - toy.base[idx], sv.value - toy.s0])
    w = np.zeros((G.shape[0],) * 2)
    w[: fb.size, : fb.size] = np.linalg.inv(cov_f)
    w[fb.size :, fb.size :] = np.diag(1.0 / sv.std**2)
    cov = np.linalg.inv(G.T @ w @ G + np.diag(1.0 / par.prior_std**2))
    mean = cov @ G.T @ w @ y
    np.testing.assert_allclose(res.theta, mean, rtol=0, atol=1e-6 * par.prior_std[0])
    np.testing.assert_allclose(res.covariance, cov, rtol=1e-6, atol=1e-6 * np.abs(cov).max())
    assert res.accepted_fraction >= 0.8


def _noise_free_causal(nonlinear: float, seed: int, half_width: float):
    """(parameters, toy, truth, record) of a noise-free CausalToy problem, 160 m."""
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x, nonlinear=nonlinear)
    truth = np.random.default_rng(seed).uniform(-half_width, half_width, len(par))
    obs = RecordObservation(
        "ref", x, x, toy.force(truth), (10, 150), SPEED, DT, 2.0, butter_lowpass, estimate=()
    )
    return par, toy, truth, obs


def test_mildly_nonlinear_toy_converges_in_few_iterations():
    par, toy, truth, obs = _noise_free_causal(0.3, 11, 0.02)
    res = identify_gn(
        GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
    )
    w = res.windows[0]
    assert w.iterations <= 6
    assert res.accepted_fraction >= 0.8
    one = identify_gn(GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy),
                      config=toy_config(max_iterations=1))  # fmt: skip
    w1 = one.windows[0]
    assert (w1.accepted_steps, w1.iterations, w1.stop_reason) == (1, 2, "max_iterations")
    assert w1.objective > w.objective
    # noise-free data: only the prior's pull remains, far below the posterior std
    assert np.all(np.abs(res.theta - truth) < 0.5 * res.std[: len(par)])
    assert res.fit.chi2[0] < 1.0


def test_calibration_over_seeds():
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x)
    errors, stds, accepted = [], [], []
    for seed in range(10):
        rng = np.random.default_rng(300 + seed)
        truth = rng.uniform(-0.02, 0.02, len(par))
        obs = _record(toy, x, truth, rng, estimate=("offset", "shift", "stretch"))
        res = identify_gn(
            GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
        )
        n = len(par)
        keep = (res.identifiability[:n] >= 0.5) & ~res.at_bound[:n]
        errors.append((res.theta - truth)[keep])
        stds.append(res.std[:n][keep])
        accepted.append(res.accepted_fraction)
    e, s = np.concatenate(errors), np.concatenate(stds)
    assert e.size >= 100
    coverage = np.mean(np.abs(e) <= 1.96 * s)
    ratio = np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(s**2))
    assert coverage >= 0.85
    assert 0.67 <= ratio <= 1.5
    assert np.mean(accepted) >= 0.8


def _exchanged_pair():
    """(x, problem, truth) of the SwapToy pair, whose exchanged labelling is a local minimum."""
    x = model_grid(80.0)
    truth = np.array([0.015, -0.010])
    obs = RecordObservation(
        "ref", x, x, SwapToy(x).force(truth), (5.0, 75.0), SPEED, DT, 0.5, None, estimate=()
    )
    return x, GNProblem(pair_parameters(), ObservationSet([obs])), truth


@pytest.mark.parametrize("swap", [False, True])
def test_swap_trial_leaves_the_exchanged_minimum(swap):
    x, prob, truth = _exchanged_pair()
    res = identify_gn(
        prob,
        SerialEvaluator(SwapToy(x)),
        theta0=truth[::-1].copy(),
        config=toy_config(max_swap_rounds=3 if swap else 0),
    )
    err = np.abs(res.theta - truth).max()
    if swap:
        assert res.windows[0].swaps_accepted == 1
        assert err < 1e-4 and res.fit.chi2[0] < 0.1
        # the descent after the swap starts at the damping of the last accepted step, not at
        # lambda0 again (on the FE model each restart from lambda0 cost 2-3 rejected trials)
        lams = [h["lambda"] for h in res.windows[0].history]
        assert lams.count(toy_config().lambda0) == 1
    else:  # the descent alone stays in the exchanged basin
        assert err > 0.02 and res.fit.chi2[0] > 5.0


def test_restarted_truncated_columns_match_full_central_differences():
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x, decay=6.0)
    theta = np.random.default_rng(2).uniform(-0.015, 0.015, len(par))
    obs = _record(toy, x, theta, np.random.default_rng(3), estimate=())
    prob = GNProblem(par, ObservationSet([obs]))
    ev = SerialEvaluator(toy)
    cheap, _ = jacobian_at(
        prob, ev, theta, config=toy_config(column_margin=5.0, column_length=40.0)
    )
    assert all(r.stop_x is not None and r.restart_x is not None for r in toy.requests[1:])
    short, _ = jacobian_at(prob, ev, theta, config=toy_config(column_margin=5.0, column_length=3.0))
    ref = central_difference_jacobian(toy, obs, theta)
    rel = np.linalg.norm(cheap - ref, axis=0) / np.linalg.norm(ref, axis=0)
    assert rel.max() < 0.05
    rel_short = np.linalg.norm(short - ref, axis=0) / np.linalg.norm(ref, axis=0)
    assert rel_short.min() > 0.05  # truncating before the column decayed is visible


def test_interrupted_run_replays_its_journal(tmp_path):
    par = dropper_parameters()
    x = model_grid(160.0)
    truth = np.random.default_rng(8).uniform(-0.02, 0.02, len(par))
    obs = _record(CausalToy(par, x), x, truth, np.random.default_rng(9), estimate=("offset",))
    prob = GNProblem(par, ObservationSet([obs]))
    # one pair per swap trial and a fresh Jacobian after every step: the crash after 36
    # evaluations falls between batches
    cfg = toy_config(window_size=1, swap_block_length=1, jacobian_updates=0)
    fresh = identify_gn(prob, SerialEvaluator(CausalToy(par, x)), config=cfg)
    crashing = CausalToy(par, x, fail_after=36)
    with pytest.raises(RuntimeError, match="simulated crash"):
        identify_gn(prob, SerialEvaluator(crashing), config=cfg, journal_dir=tmp_path, key="k1")
    again = CausalToy(par, x)
    res = identify_gn(prob, SerialEvaluator(again), config=cfg, journal_dir=tmp_path, key="k1")
    np.testing.assert_array_equal(res.theta, fresh.theta)
    np.testing.assert_array_equal(res.covariance, fresh.covariance)
    assert res.counts.replayed == 36
    total = res.counts.simulations + res.counts.static_solves
    assert again.calls == total - 36
    assert total == fresh.counts.simulations


def test_windows_agree_with_the_whole_sector():
    par = dropper_parameters(n_spans=3)
    x = model_grid(210.0)
    toy = CausalToy(par, x)
    rng = np.random.default_rng(21)
    truth = rng.uniform(-0.02, 0.02, len(par))
    obs = _record(toy, x, truth, rng, sector=(10, 200))
    prob = GNProblem(par, ObservationSet([obs]))
    whole = identify_gn(prob, SerialEvaluator(toy), config=toy_config())
    win = identify_gn(
        prob, SerialEvaluator(toy), config=toy_config(window_size=2, window_overlap=1)
    )
    assert [w.spans for w in win.windows] == [(1, 2), (2, 3)]
    n = len(par)
    assert np.all(np.abs(win.theta - whole.theta) < 0.3 * whole.std[:n])
    np.testing.assert_allclose(win.std, whole.std, rtol=0.05)


def test_parameter_beyond_its_bound_ends_at_the_bound_and_is_flagged():
    par = dropper_parameters(n_spans=1)
    x = model_grid(110.0)
    toy = CausalToy(par, x)
    truth = np.random.default_rng(4).uniform(-0.01, 0.01, len(par))
    truth[3] = 0.04  # outside +-25 mm
    obs = RecordObservation(
        "ref", x, x, toy.force(truth), (10, 100), SPEED, DT, 2.0, butter_lowpass, estimate=()
    )
    cfg = toy_config(curvature_directions=3)
    res = identify_gn(GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=cfg)
    assert res.theta[3] == pytest.approx(par.upper[3])
    assert res.at_bound[: len(par)].tolist() == [i == 3 for i in range(len(par))]
    # the posterior's probes move the parameters inside their bounds only, at the full step
    assert np.all(res.curvature.directions[3] == 0.0)
    np.testing.assert_allclose(res.curvature.step, 1.0, rtol=1e-9)


def test_survey_only_uses_static_solves():
    par = dropper_parameters(n_spans=1)
    pts = [
        (float(xp), w, "height") for xp in np.arange(22, 70, 2.0) for w in ("contact1", "contact2")
    ]
    toy = CausalToy(par, model_grid(100.0), survey_points=pts)
    truth = np.random.default_rng(6).uniform(-0.02, 0.02, len(par))
    sv = Survey(
        "s.csv",
        np.array([p[0] for p in pts]),
        tuple(p[1] for p in pts),
        tuple(p[2] for p in pts),
        toy.survey(truth),
        np.full(len(pts), 1e-3),
    )
    res = identify_gn(
        GNProblem(par, ObservationSet([SurveyObservation(sv)])),
        SerialEvaluator(toy),
        config=toy_config(),
    )
    assert res.counts.simulations == 0 and res.counts.static_solves == toy.calls
    assert all(r.static_only for r in toy.requests)
    assert np.sqrt(np.mean((res.theta - truth) ** 2)) < 0.5e-3


def test_bad_config_is_a_user_error():
    with pytest.raises(UserError, match="gn.chi2_tol"):
        GNConfig.from_dict({"chi2_tol": -1.0})
    with pytest.raises(UserError, match="gn.bogus: unknown key"):
        GNConfig.from_dict({"bogus": 1})
    with pytest.raises(UserError, match="gn.fd_step: unknown key"):  # set in code only
        GNConfig.from_dict({"fd_step": 1e-4})
    with pytest.raises(UserError, match="gn.fd_step"):
        toy_config(fd_step=0.5)
    assert GNConfig.from_dict({"window_size": "all"}).window_size is None


def test_the_user_options_are_documented_in_the_help_and_the_reference_page():
    from inverse.gn.config import USER_OPTIONS, options_help

    page = (Path(__file__).resolve().parent.parent / "docs" / "gauss-newton.md").read_text()
    text = options_help()
    for key in USER_OPTIONS:
        assert f"| `{key}` |" in page and f"  {key}: " in text
    assert set(USER_OPTIONS) < set(GNConfig.__dataclass_fields__)


def test_result_dataset_has_units_and_round_trips(tmp_path):
    import xarray as xr

    from inverse.gn.dataset import gn_dataset

    par = dropper_parameters(n_spans=1)
    x = model_grid(110.0)
    toy = CausalToy(par, x)
    rng = np.random.default_rng(12)
    truth = rng.uniform(-0.02, 0.02, len(par))
    obs = _record(toy, x, truth, rng, estimate=("offset", "shift"), sector=(10, 100))
    prob = GNProblem(par, ObservationSet([obs]))
    res = identify_gn(prob, SerialEvaluator(toy), config=toy_config())
    gn_dataset(res, prob, truth=truth).to_netcdf(tmp_path / "id.nc")
    with xr.open_dataset(tmp_path / "id.nc") as ds:
        for name, v in ds.data_vars.items():
            assert "units" in v.attrs, name
        np.testing.assert_allclose(ds["posterior_std"].values, res.std[: len(par)])
        np.testing.assert_allclose(ds["error"].values, res.theta - truth)
        assert ds["nuisance_shift_ref"].attrs["units"] == "m"
        assert ds["nuisance_offset_ref_std"].values == pytest.approx(res.std[len(par)])
        assert list(ds["block"].values) == ["force:ref"]
        assert ds["posterior_covariance"].shape == (len(par), len(par))
        assert int(ds["n_simulations"]) == res.counts.simulations
        assert ds.attrs["algorithm"] == "GN"
        c = res.covariance
        diff_std = np.sqrt(c[0, 0] + c[1, 1] - 2 * c[0, 1])
        np.testing.assert_allclose(ds["pair_difference_std"].values[0], diff_std)
        mean_err = 0.5 * (res.theta[2] + res.theta[3] - truth[2] - truth[3])
        np.testing.assert_allclose(ds["pair_mean_error"].values[1], mean_err)
        assert ds["pair"].values[0] == "L_d.s01.p1.w1|L_d.s01.p1.w2"


def test_windows_pairs_and_parameter_checks():
    from inverse.gn.parameters import GNParameters, twin_pairs, windows_of

    assert windows_of([8, 9, 10, 11, 12], 2, 1) == [(8, 9), (9, 10), (10, 11), (11, 12)]
    assert windows_of([8, 9, 10, 11, 12], 3, 0) == [(8, 9, 10), (11, 12)]
    assert windows_of([3, 1, 2], None) == [(1, 2, 3)]
    with pytest.raises(UserError, match="window.overlap: must be an integer in 0..1"):
        windows_of([1, 2, 3], 2, 2)
    names = ["L_d.s01.p1.w1", "L_d.s01.p1.w2", "H_mw.m02", "L_d.s01.p2.w2", "L_d.s01.p2.w1"]
    assert twin_pairs(names) == ((0, 1), (4, 3))
    with pytest.raises(UserError, match="H_mw.m02: lower bound must be below the upper"):
        GNParameters(("H_mw.m02",), np.array([0.05]), np.array([-0.05]), [2], [40.0])
    p = GNParameters(
        ("a", "b"), np.array([-0.025, -0.05]), np.array([0.025, 0.01]), [1, 1], [1.0, 2.0]
    )
    np.testing.assert_array_equal(p.prior_std, [0.0125, 0.025])  # (bound / 2)


def test_replay_refuses_a_journal_of_another_run(tmp_path):
    from inverse.evaluator import EvalRequest
    from inverse.replay import ReplayingEvaluator
    from inverse.store import Journal

    par = dropper_parameters(n_spans=1)
    toy = CausalToy(par, model_grid(100.0))
    j = Journal(tmp_path / "j.jsonl", "key")
    ReplayingEvaluator(SerialEvaluator(toy), j).map([EvalRequest(np.zeros(len(par)))])
    ev = ReplayingEvaluator(SerialEvaluator(toy), Journal(tmp_path / "j.jsonl", "key"))
    with pytest.raises(UserError, match="evaluation 0 was of another parameter vector"):
        ev.map([EvalRequest(np.full(len(par), 1e-3))])
    ev = ReplayingEvaluator(SerialEvaluator(toy), Journal(tmp_path / "j.jsonl", "key"))
    (res,) = ev.map([EvalRequest(np.zeros(len(par)))])
    np.testing.assert_array_equal(res.force, toy.force(np.zeros(len(par))))
    assert ev.counts.replayed == 1 and toy.calls == 1


def test_parameters_from_a_layout_and_span_restarts():
    from types import SimpleNamespace

    from inverse.gn.parameters import GNParameters

    P = SimpleNamespace
    layout = P(parameters=[
        P(name="L_d.s03.p1.w1", lower=-0.025, upper=0.025, x=105.0, span=3, mast=0),
        P(name="L_d.s03.p1.w2", lower=-0.025, upper=0.025, x=105.0, span=3, mast=0),
        P(name="H_mw.m04", lower=-0.05, upper=0.05, x=150.0, span=0, mast=4),
    ])  # fmt: skip
    gp = GNParameters.from_layout(layout)
    assert gp.span.tolist() == [3, 3, 4] and gp.pairs == ((0, 1),)
    np.testing.assert_array_equal(gp.prior_std, [0.0125, 0.0125, 0.025])

    par = dropper_parameters(n_spans=2)
    x = model_grid(160.0)
    toy = CausalToy(par, x)
    obs = _record(toy, x, np.zeros(len(par)), np.random.default_rng(0))
    prob = GNProblem(par, ObservationSet([obs]))
    jacobian_at(prob, SerialEvaluator(toy), np.zeros(len(par)),
                config=toy_config(column_margin=5.0, restart_per="span"))  # fmt: skip
    rx = {r.restart_x for r in toy.requests[1:]}
    assert rx == {par.x[par.span == s].min() - 5.0 for s in (1, 2)}


def test_journal_stores_columns_exactly_as_differences_from_their_incumbent(tmp_path):
    from inverse.evaluator import EvalRequest
    from inverse.replay import ReplayingEvaluator
    from inverse.store import Journal

    par = dropper_parameters(n_spans=1)
    toy = CausalToy(par, model_grid(100.0), contact_height=True)
    inc = np.random.default_rng(1).uniform(-0.01, 0.01, len(par))
    col = inc.copy()
    col[2] += 2e-4
    reqs = [EvalRequest(inc), EvalRequest(col, restart_x=40.0, incumbent=inc, stop_x=70.0)]
    ev = ReplayingEvaluator(SerialEvaluator(toy), Journal(tmp_path / "j.jsonl", "k"))
    first = [ev.map([r])[0] for r in reqs]
    again = ReplayingEvaluator(SerialEvaluator(toy), Journal(tmp_path / "j.jsonl", "k"))
    replayed = [again.map([r])[0] for r in reqs]
    for a, b in zip(first, replayed, strict=True):
        np.testing.assert_array_equal(a.force, b.force)  # NaN tail included
        np.testing.assert_array_equal(a.observables["contact_height"],
                                      b.observables["contact_height"])  # fmt: skip
    assert np.isnan(replayed[1].force[-1]) and again.counts.replayed == 2 and toy.calls == 2
    rec = Journal(tmp_path / "j.jsonl", "k").get(1)
    assert rec["base"] == 0
    # the NaN tail after stop_x is not stored (before restart_x the filter's infinite impulse
    # response leaves differences of rounding size, so those samples are kept: exactness first)
    assert rec["force"]["nan_from"] == np.searchsorted(toy.x, 70.0)
    assert rec["force"]["hi"] - rec["force"]["lo"] <= rec["force"]["nan_from"] < 0.75 * toy.x.size
    # a complete run's force reads back without its base; a column's needs the base
    from inverse.replay import decode_standalone

    first_rec = Journal(tmp_path / "j.jsonl", "k").get(0)
    np.testing.assert_array_equal(decode_standalone(first_rec["force"]), first[0].force)
    with pytest.raises(ValueError, match="relative"):
        decode_standalone(rec["force"])


def test_static_data_are_fitted_first_with_static_solves():
    par = dropper_parameters(n_spans=1)
    pts = [
        (float(xp), w, "height") for xp in np.arange(22, 70, 4.0) for w in ("contact1", "contact2")
    ]
    toy = CausalToy(par, model_grid(110.0), survey_points=pts)
    rng = np.random.default_rng(31)
    truth = rng.uniform(-0.02, 0.02, len(par))
    sv = Survey("s.csv", np.array([p[0] for p in pts]), tuple(p[1] for p in pts),
                tuple(p[2] for p in pts), toy.survey(truth) + rng.normal(0, 2e-3, len(pts)),
                np.full(len(pts), 2e-3))  # fmt: skip
    obs = _record(toy, toy.x, truth, rng, sector=(10, 100))
    prob = GNProblem(par, ObservationSet([obs, SurveyObservation(sv)]))
    first = identify_gn(prob, SerialEvaluator(toy), config=toy_config())
    direct = identify_gn(prob, SerialEvaluator(toy), config=toy_config(static_first=False))
    assert [w.stage for w in first.windows] == ["static", "all"]
    assert first.counts.static_solves > 0 and direct.counts.static_solves == 0
    n = len(par)
    # the static stage ends near the truth (survey alone), so the full fit needs fewer steps
    static_err = np.sqrt(np.mean((first.windows[0].theta - truth) ** 2))
    assert static_err < np.sqrt(np.mean(truth**2)) / 2
    assert first.windows[1].iterations <= direct.windows[0].iterations
    assert np.all(np.abs(first.theta - direct.theta) < 0.1 * direct.std[:n])


def test_step_cap_limits_each_move():
    par = dropper_parameters(n_spans=1)
    x = model_grid(110.0)
    toy = CausalToy(par, x)
    truth = np.random.default_rng(5).uniform(-0.02, 0.02, len(par))
    obs = RecordObservation("ref", x, x, toy.force(truth), (10, 100), SPEED, DT, 2.0,
                            butter_lowpass, estimate=())  # fmt: skip
    prob = GNProblem(par, ObservationSet([obs]))
    one_step = toy_config(max_iterations=1, max_step=0.1, max_swap_rounds=0)  # one move exactly
    one = identify_gn(prob, SerialEvaluator(toy), config=one_step)
    assert np.max(np.abs(one.theta) / par.prior_std) == pytest.approx(0.1, rel=1e-9)
    capped = identify_gn(prob, SerialEvaluator(toy), config=toy_config(max_step=0.25))
    assert np.all(np.abs(capped.theta - truth) < 0.5 * capped.std[: len(par)])


class _CurvedToy(LinearToy):
    """``LinearToy`` plus ``c (theta_0 / 25 mm)^2 pattern``: the Hessian of Phi is not J^T J."""

    def __init__(self, params, x, c: float):
        super().__init__(params, x, seed=1)
        self.G[:, 0] *= 0.02  # theta_0 weakly seen: its curvature is where J^T J errs
        self.c = c
        self.pattern = 40.0 * np.exp(-np.abs(self.x - params.x[0]) / 10.0)

    def quad(self, theta) -> np.ndarray:
        return self.c * (np.asarray(theta)[0] / 0.025) ** 2 * self.pattern

    def __call__(self, req):
        res = super().__call__(req)
        return ForwardResult(res.force + self.quad(req.theta), res.wall_time, {}, {})


def test_measured_curvature_is_the_exact_hessian_of_a_nonlinear_toy():
    par = dropper_parameters(n_spans=1, positions=2)
    x = model_grid(100.0)
    toy = _CurvedToy(par, x, c=-1.0)
    rng = np.random.default_rng(4)
    truth = rng.normal(0.0, 0.008, len(par))
    truth[0] = 0.0
    raw_std = 1.0
    # a misfit along the curvature term's pattern that the model cannot absorb (its sign is
    # the other): at the solution theta_0 = 0, where J^T J sees almost nothing of theta_0 and
    # the residual-curvature term of the Hessian is all there is
    y = toy.base + toy.G @ truth + 0.3 * toy.pattern + rng.normal(0, raw_std, x.size)
    rec = RecordObservation("ref", x, x, y, (10.0, 90.0), SPEED, DT, raw_std, None, estimate=())
    prob = GNProblem(par, ObservationSet([rec]))
    # a short probe step: the second difference tends to the Hessian (the default step of 1
    # posterior std gives the secant over the posterior's width, here 35 % above it)
    cfg = toy_config(
        **{**TIGHT.to_dict(), "curvature_directions": 2, "curvature_step": 0.05,
           "max_swap_rounds": 0}
    )  # fmt: skip
    res = identify_gn(prob, SerialEvaluator(toy), config=cfg)
    # the exact half Hessian of Phi at the solution, in prior-scaled variables
    fb = rec.blocks[0]
    idx = np.searchsorted(x, fb.x)
    th = res.theta
    r = ((toy.base + toy.G @ th + toy.quad(th))[idx] - fb.observed) / raw_std
    J = toy.G[idx].copy()
    J[:, 0] += 2.0 * toy.c * th[0] / 0.025**2 * toy.pattern[idx]
    J /= raw_std
    h = J.T @ J + np.diag(1.0 / par.prior_std**2)
    h[0, 0] += float(r @ (2.0 * toy.c / 0.025**2 * toy.pattern[idx] / raw_std))
    h_u = h * np.outer(par.prior_std, par.prior_std)
    cv = res.curvature
    exact = np.einsum("ik,ij,jk->k", cv.directions, h_u, cv.directions)
    np.testing.assert_allclose(cv.measured, exact, rtol=0.02)
    assert np.max(np.abs(cv.ratio - 1.0)) > 0.2  # J^T J was wrong there: the test can fail
    # and the covariance is the measured one, not Gauss-Newton's
    assert not np.allclose(res.covariance, cv.covariance_gauss_newton, rtol=0.05)
    # the whole Hessian (gradient differences along every direction): its inverse
    whole = toy_config(**{**cfg.to_dict(), "hessian_max_variables": len(par)})
    res = identify_gn(prob, SerialEvaluator(toy), config=whole)
    assert res.curvature.method == "hessian"
    assert res.curvature.min_eigenvalue > 1.0 and res.curvature.prior_directions == 0
    np.testing.assert_allclose(res.theta, th, rtol=0, atol=1e-9)
    want = np.linalg.inv(h_u) * np.outer(par.prior_std, par.prior_std)
    np.testing.assert_allclose(res.covariance, want, rtol=0.02, atol=0.02 * np.abs(want).max())


def test_parabola_shrink_is_the_minimum_of_the_interpolating_parabola():
    # Phi(a) = 1 - 2a + 3a^2: slope -2 at 0, Phi(1) = 2, minimum at a = 1/3
    assert parabola_shrink(-2.0, 1.0, 2.0) == pytest.approx(1.0 / 3.0)
    assert parabola_shrink(-2.0, 1.0, 100.0) == 0.1  # a blow-up: the shortest allowed
    assert parabola_shrink(-2.0, 1.0, np.inf) == 0.1
    assert parabola_shrink(-2.0, 1.0, -1.5) == 0.5  # no curvature seen: half the step


def test_damping_follows_the_trust_radius_updates():
    par, toy, truth, obs = _noise_free_causal(10.0, 12, 0.025)
    cfg = toy_config(max_swap_rounds=0, lambda0=1e-6)  # a first step too long: rejected
    res = identify_gn(GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=cfg)
    hist = res.windows[0].history
    rejected = [h for h in hist if not h["rho"] > 1e-4]
    assert rejected, "the toy must be nonlinear enough to reject a step"
    for h, nxt in zip(hist, hist[1:], strict=False):
        if nxt["objective"] != h["trial"] and nxt["objective"] != h["objective"]:
            continue  # the window moved on (a new Jacobian at a swapped point): not a successor
        if h["rho"] >= 0.75:
            assert nxt["lambda"] == pytest.approx(0.5 * h["lambda"])
        elif h["rho"] >= 0.25:
            assert nxt["lambda"] == pytest.approx(h["lambda"])
        else:  # a poor or rejected step: a shorter one next, so more damping
            assert nxt["lambda"] > h["lambda"]
    assert res.fit.chi2[0] < 1.0


def test_a_descent_with_grown_damping_tries_the_gauss_newton_step_before_it_stops(monkeypatch):
    """A trial that stalls at a damping above lambda0 is followed by one at lambda0 (from the
    same state); only when that one stalls too does the descent end."""
    from inverse.gn.window import Window

    par, toy, truth, obs = _noise_free_causal(0.3, 11, 0.02)
    cfg = toy_config(max_swap_rounds=0, polish_directions=0, lambda0=1e-3, jacobian_updates=0)
    real_trial = Window.trial
    seen = []

    def trial(self, s, J, lam, stats, rejections=0):
        seen.append(lam)
        if len(seen) == 1:  # an accepted step after which the damping has grown
            t, _, stalled = real_trial(self, s, J, lam, stats, rejections)
            return t, 100 * cfg.lambda0, stalled
        if lam > cfg.lambda0:
            return s, lam, "ftol"  # predicted too little at this damping
        return real_trial(self, s, J, lam, stats, rejections)

    monkeypatch.setattr(Window, "trial", trial)
    res = identify_gn(GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=cfg)
    assert seen[:3] == [cfg.lambda0, 100 * cfg.lambda0, cfg.lambda0]
    assert res.windows[0].accepted_steps >= 2  # the step from lambda0 was taken
    assert res.fit.chi2[0] < 1.0


def test_multistart_trigger_reads_each_block_not_the_pooled_chi2():
    """A block fit at 2.25 per point beside a good one starts the multistart although the
    pooled chi2 per point (1.74) is under ``multistart_chi2`` = 2 (ca220-small seed 4's
    misaligned record); a 16-row block at 2.25 per point (chi2 36, under its 99.9 % quantile
    39.25 under noise alone) does not; at 2.89 per point (46.2) it does."""
    from types import SimpleNamespace

    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator

    par = dropper_parameters(n_spans=1, positions=4)
    x = model_grid(80.0)
    toy = LinearToy(par, x, seed=2)
    a = RecordObservation("a", x, x, toy.base, (5.0, 75.0), SPEED, DT, 2.0, estimate=())
    b = RecordObservation("b", x, x, toy.base, (5.0, 25.0), SPEED, DT, 2.0, estimate=())
    obs = ObservationSet([a, b])
    assert [s.stop - s.start for s in obs.block_slices] == [55, 16]
    win = Window(
        GNProblem(par, obs), ReplayingEvaluator(SerialEvaluator(toy)),
        toy_config(multistart_chi2=2.0), np.arange(len(par)),
    )  # fmt: skip

    def misfits(ra: float, rb: float) -> bool:
        return win.misfits(SimpleNamespace(residual_w=np.r_[np.full(55, ra), np.full(16, rb)]))

    assert misfits(1.5, 0.0)  # pooled 123.75 / 71 = 1.74 per point
    assert not misfits(0.0, 1.5)  # the small block: 36 < 39.25
    assert misfits(0.0, 1.7)
    assert not misfits(1.0, 1.0)
    assert misfits(1.45, 1.45)  # 2.1 per point everywhere
