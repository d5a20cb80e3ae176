"""Gauss-Newton step by step (inverse.gn.run.GNRun, whose steps the identify flow runs as task
runs) on a toy forward: the steps and their names, the result equal to identify_gn's bit for bit
(static stage, windows, joint posterior, pair means), the journals shared with identify_gn, the
step hook, and a failed step that is run again replaying its journal."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from inverse.evaluator import SerialEvaluator
from inverse.gn.config import GNConfig
from inverse.gn.plan import GNStep, gn_steps
from inverse.gn.run import GNRun, identify_gn
from inverse.gn.state import GNProblem
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from inverse.survey import Survey, SurveyObservation
from problem.gn import gn_journal, gn_run_config
from tests.support.gn_toys import (
    DT,
    SPEED,
    CausalToy,
    butter_lowpass,
    dropper_parameters,
    model_grid,
    survey_points_every,
)

# the defaults on a toy, but a tighter chi2_tol: the toy's windows gain less than the default's
# 0.5 in some stages, and these tests check that every window moves
CFG = {"gn": {"window_size": 1, "max_iterations": 4, "chi2_tol": 1e-3}}


def _problem(n_spans=2, survey=True):
    par = dropper_parameters(n_spans=n_spans)
    x = model_grid(55.0 * n_spans + 50.0)
    pts = survey_points_every(8.0, 22.0, x[-1] - 10.0) if survey else None
    toy = CausalToy(par, x, survey_points=pts)
    rng = np.random.default_rng(12)
    truth = rng.uniform(-0.015, 0.015, len(par))
    raw = toy.raw_force(truth) + rng.normal(0.0, 2.0, x.size)
    obs = [RecordObservation("ref", x, x, butter_lowpass(raw, DT), (10.0, x[-1] - 10.0), SPEED,
                             DT, 2.0, butter_lowpass, estimate=("offset",))]  # fmt: skip
    if survey:
        sv = Survey("s.csv", np.array([p[0] for p in pts]), tuple(p[1] for p in pts),
                    tuple(p[2] for p in pts), toy.survey(truth) + rng.normal(0, 2e-3, len(pts)),
                    np.full(len(pts), 2e-3))  # fmt: skip
        obs.append(SurveyObservation(sv))
    return GNProblem(par, ObservationSet(obs)), (par, x, pts)


def _gn(problem):
    return SimpleNamespace(problem=problem, key="toy-key")


def _stepped(prob, evaluator, config: dict, out) -> GNRun:
    """A run driven step by step on the journals a CLI run with ``config`` writes to ``out``."""
    cfg = gn_run_config(config)
    return GNRun(prob, evaluator, cfg, *gn_journal(_gn(prob), cfg, out))


def test_pair_means_first_runs_step_by_step_as_in_identify_gn(tmp_path):
    prob, (par, x, _) = _problem(survey=False)
    cfg = {"gn": {**CFG["gn"], "pair_means_first": True, "cutoffs": []}}
    run = _stepped(prob, SerialEvaluator(CausalToy(par, x)), cfg, tmp_path / "a.nc")
    assert [s.label for s in run.steps if s.tied] == ["pairs-w0", "pairs-w1"]
    seen = []

    def hook(step, attempt):
        seen.append(step.label)
        return attempt()

    res = identify_gn(prob, SerialEvaluator(CausalToy(par, x)), config=gn_run_config(cfg),
                      step_runner=hook)  # fmt: skip
    _run_all(run)
    assert seen == [s.label for s in run.steps]
    assert [w.stage for w in res.windows][:2] == ["pairs", "pairs"]
    np.testing.assert_array_equal(run.result().theta, res.theta)
    np.testing.assert_array_equal(run.result().covariance, res.covariance)


def test_steps_follow_identify_gn_and_are_named_by_span():
    prob, _ = _problem()
    steps = gn_steps(prob, GNConfig(window_size=1, cutoffs=()))
    assert [s.label for s in steps] == ["static-w0", "static-w1", "w0", "w1", "final"]
    assert [s.task_name for s in steps] == ["static-window-01", "static-window-02", "window-01",
                                            "window-02", "joint-posterior"]  # fmt: skip
    assert [s.label for s in gn_steps(prob, GNConfig(cutoffs=()))] == ["static-w0", "w0"]
    assert GNStep("w0", "all", (3, 4)).task_name == "window-03-04"
    steps = gn_steps(prob, GNConfig(window_size=1, cutoffs=[5.0]))
    assert [s.label for s in steps][2:4] == ["lowpass-5Hz-w0", "lowpass-5Hz-w1"]
    assert steps[2].task_name == "lowpass-5Hz-window-01"
    prob1, _ = _problem(survey=False)
    plain = GNConfig(window_size=1, cutoffs=())
    assert [s.label for s in gn_steps(prob1, plain)] == ["w0", "w1", "final"]
    tied = gn_steps(prob, GNConfig(cutoffs=[5.0], pair_means_first=True))
    assert [(s.label, s.tied) for s in tied] == [("static-w0", False), ("lowpass-5Hz-w0", True),
                                                 ("pairs-w0", True), ("w0", False)]  # fmt: skip
    assert [s.stage_name for s in tied] == ["static", "lowpass-5Hz-pairs", "pairs", "all"]


def _run_all(run: GNRun) -> list[dict]:
    return [run.run_step(s) for s in run.steps]


@pytest.mark.slow
def test_step_by_step_equals_identify_gn_and_shares_its_journals(tmp_path):
    prob, (par, x, pts) = _problem()
    cfg = gn_run_config(CFG)  # the defaults: continuation, multistart, polish
    assert cfg.cutoffs
    _, key = gn_journal(_gn(prob), cfg, tmp_path / "direct.nc")  # the key a CLI run would use
    direct = identify_gn(prob, SerialEvaluator(CausalToy(par, x, survey_points=pts)), config=cfg,
                         journal_dir=tmp_path / "direct.gn-journal", key=key)  # fmt: skip
    toy = CausalToy(par, x, survey_points=pts)
    run = _stepped(prob, SerialEvaluator(toy), CFG, tmp_path / "stepped.nc")
    records = _run_all(run)
    res = run.result()
    np.testing.assert_array_equal(res.theta, direct.theta)
    np.testing.assert_array_equal(res.nuisance, direct.nuisance)
    np.testing.assert_array_equal(res.covariance, direct.covariance)
    np.testing.assert_array_equal(res.fit.chi2, direct.fit.chi2)
    assert res.objective == direct.objective and res.stop_reason == direct.stop_reason
    assert res.counts.to_dict() == direct.counts.to_dict()
    assert [w.stage for w in res.windows] == [w.stage for w in direct.windows]
    # per step: the fit got better, counts add up to the run's, changed names are the span's
    for r in records[:-1]:
        assert r["after"]["chi2"] <= r["before"]["chi2"]
        assert r["changed"] and all(f"s{r['spans'][0]:02d}" in n for n in r["changed"])
    names = [r["name"] for r in records]
    assert "lowpass-2Hz-window-01" in names and "lowpass-10Hz-window-02" in names
    w1 = records[names.index("window-02")]
    assert w1["name"] == "window-02" and w1["before"]["chi2_per_nu"] > w1["after"]["chi2_per_nu"]
    assert len(w1["before"]["block_residual_rms"]) == len(prob.observations.blocks)
    assert sum(r["counts"]["simulations"] for r in records) == res.counts.simulations
    assert records[-1]["name"] == "joint-posterior"
    # one column per parameter (full runs: the FE defaults have no restart margin), those of the
    # last window's parameters carried from its final Jacobian
    last = records[-1]["counts"]
    assert last["full_runs"] + last["carried"] >= len(par) and last["carried"] > 0
    assert toy.calls == res.counts.simulations + res.counts.static_solves
    # the journals are identify_gn's files: a direct run in the same folder replays everything
    again = CausalToy(par, x, survey_points=pts)
    replay = identify_gn(prob, SerialEvaluator(again), config=cfg,
                         journal_dir=tmp_path / "stepped.gn-journal", key=key)  # fmt: skip
    assert again.calls == 0 and replay.counts.replayed == toy.calls
    np.testing.assert_array_equal(replay.theta, res.theta)


@pytest.mark.slow
def test_a_failed_step_runs_again_from_its_journal(tmp_path):
    prob, (par, x, _) = _problem(survey=False)
    fresh = _stepped(prob, SerialEvaluator(CausalToy(par, x)), CFG, tmp_path / "a.nc")
    fresh_records = _run_all(fresh)
    sims = [r["counts"]["simulations"] for r in fresh_records]
    fail_after = sims[0] + sims[1] // 2  # inside the second window
    crashing = CausalToy(par, x, fail_after=fail_after)
    run = _stepped(prob, SerialEvaluator(crashing), CFG, tmp_path / "b.nc")
    assert [s.label for s in run.steps[:2]] == ["lowpass-2Hz-w0", "lowpass-2Hz-w1"]
    done = run.run_step(run.steps[0])["counts"]["simulations"]
    assert crashing.calls < fail_after
    with pytest.raises(RuntimeError, match="simulated crash"):
        run.run_step(run.steps[1])
    np.testing.assert_array_equal(run.theta, run.windows[-1].theta)  # state kept at the start
    assert len(run.windows) == 1
    run.ev.evaluator = SerialEvaluator(healthy := CausalToy(par, x))
    second = run.run_step(run.steps[1])
    for step in run.steps[2:]:
        run.run_step(step)
    # the journal holds the batches finished before the crash (a batch is journaled whole)
    replayed = second["counts"]["replayed"]
    assert 0 < replayed <= fail_after - done
    assert second["counts"]["simulations"] == sims[1]
    np.testing.assert_array_equal(run.result().theta, fresh.result().theta)
    np.testing.assert_array_equal(run.result().covariance, fresh.result().covariance)
    assert healthy.calls == fresh.ev.counts.simulations - done - replayed
