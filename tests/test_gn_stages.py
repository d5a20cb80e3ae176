"""Where the simulations go: the stage table of a Gauss-Newton run (per step and per phase:
descent, swaps, multistart, polish, posterior) adds up to the run's totals, is written to the
result file, survives a resume from the journals (counted as replayed), and is printed by the
report."""

from __future__ import annotations

import numpy as np
import xarray as xr

from inverse.evaluator import SerialEvaluator
from inverse.gn.run import identify_gn
from inverse.replay import COUNT_KINDS
from problem.gn import _add_stage_table, gn_run_config
from tests.support.gn_toys import CausalToy
from tests.test_gn_windows import _problem

# the defaults (static stage, continuation, multistarts, polish, measured posterior) on a toy
CFG = {"gn": {"window_size": 1, "max_iterations": 4, "chi2_tol": 1e-3}}
PHASES = {"descent", "swaps", "multistart", "polish", "posterior"}


def _sum(rows, key):
    return sum(int(r[key]) for r in rows)


def test_the_stage_table_adds_up_and_survives_a_resume(tmp_path):
    prob, (par, x, pts) = _problem()
    cfg = gn_run_config(CFG)
    toy = CausalToy(par, x, survey_points=pts)
    res = identify_gn(prob, SerialEvaluator(toy), config=cfg, journal_dir=tmp_path, key="k")
    steps = res.steps
    assert [s["stage"] for s in steps][0] == "static" and len(steps) >= 3
    totals = res.counts.to_dict()
    for k in COUNT_KINDS:
        assert _sum([s["counts"] for s in steps], k) == totals[k], k
    for s in steps:
        assert set(s["phases"]) <= PHASES and s["phases"], s["label"]
        for k in COUNT_KINDS:
            assert sum(int(c[k]) for c in s["phases"].values()) == s["counts"][k], (s["label"], k)
    assert any("posterior" in s["phases"] for s in steps)
    assert len(toy.requests) == totals["simulations"] + totals["static_solves"]
    # the result file's table, and a resume that replays every evaluation
    ds = xr.Dataset()
    _add_stage_table(ds, steps)
    for k in COUNT_KINDS:
        assert int(ds[f"step_{k}"].sum()) == totals[k] == int(ds[f"phase_{k}"].sum()), k
    again = identify_gn(prob, SerialEvaluator(CausalToy(par, x, survey_points=pts)), config=cfg,
                        journal_dir=tmp_path, key="k")  # fmt: skip
    np.testing.assert_array_equal(again.theta, res.theta)
    replayed = again.counts.to_dict()
    assert replayed["replayed"] == replayed["simulations"] + replayed["static_solves"] > 0
    assert [s["counts"]["replayed"] for s in again.steps] == [
        s["counts"]["simulations"] + s["counts"]["static_solves"] for s in again.steps
    ]


def test_a_step_starts_on_the_previous_steps_results_carried_not_simulated(monkeypatch):
    """The forward is deterministic: a continuation step's start point and first Jacobian are
    the previous step's last evaluations, carried (not simulated); without the carry the run
    takes the same path bit for bit and simulates exactly those again."""
    import inverse.replay

    prob, (par, x, pts) = _problem()
    cfg = gn_run_config({"gn": {**CFG["gn"], "window_size": "all"}})
    carried = identify_gn(prob, SerialEvaluator(CausalToy(par, x, survey_points=pts)), config=cfg)
    monkeypatch.setattr(inverse.replay, "CARRIED", 0)
    plain = identify_gn(prob, SerialEvaluator(CausalToy(par, x, survey_points=pts)), config=cfg)
    np.testing.assert_array_equal(carried.theta, plain.theta)
    np.testing.assert_array_equal(carried.std, plain.std)
    c, p = carried.counts.to_dict(), plain.counts.to_dict()
    assert p["carried"] == 0 and c["carried"] > 0
    assert (
        p["simulations"] + p["static_solves"]
        == c["simulations"] + c["static_solves"] + c["carried"]
    )
    dynamic = [s for s in carried.steps if s["stage"] in ("lowpass", "all")]
    assert len(dynamic) >= 2
    for s in dynamic[1:]:  # the start point and one column per parameter
        assert s["counts"]["carried"] >= 1 + len(par), s["label"]
