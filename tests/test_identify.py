"""Identification on the analytic toy forward: recovery (A4), causality restart, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from common.errors import UserError
from inverse.bo.identify import identify
from inverse.evaluator import EvalRequest, SerialEvaluator
from inverse.objective import error_fc, windows_for
from inverse.reference import Reference
from problem.parameters import as_built_reference, layout_for
from tests.support.toy import ToyForward, make_case

CASE = make_case(identified_spans=(2, 3), analysis_masts=(2, 5))
IDENT = layout_for(CASE, identified_only=True)
DROPPERS = IDENT.subset([n for n in IDENT.names if n.startswith("L_d")])
X = np.arange(0.0, CASE.mast_x[-1], 0.25)
SECTOR = (float(CASE.mast_x[1]), float(CASE.mast_x[4]))

A4_CFG = {
    "bo": {
        "n_calls": 20,
        "batch_size": 4,
        "acq_func": "EI",
        "acq_optimizer": "sampling",
        "n_points": 5000,
        "n_initial_points": 3,
        "gp_restarts": 0,
        "gp_noise": 1e-8,
        "xi": 1e-4,
    },
    "schedule": {"max_inner": 4, "min_rel_decrease": 0.0},
    "seed": 0,
}
SMALL_CFG = {
    "bo": {
        "n_calls": 7,
        "batch_size": 3,
        "acq_optimizer": "sampling",
        "n_initial_points": 3,
        "gp_restarts": 0,
    },
    "schedule": {"max_inner": 1, "max_outer": 1},
    "seed": 5,
}


def reference(layout, seed=3):
    truth = as_built_reference(CASE, seed, layout)
    return truth, Reference(X, ToyForward(layout, X).force(truth), SECTOR, 192 / 3.6, "toy")


@pytest.mark.slow
def test_a4_recovers_dropper_lengths(tmp_path):
    truth, ref = reference(DROPPERS)
    toy = ToyForward(DROPPERS, X)
    out = tmp_path / "identify.nc"
    r = identify(DROPPERS, SerialEvaluator(toy), ref, "A4", A4_CFG, out, true_theta=truth)
    assert r.initial_error > 2.0  # N
    # BO's path changes with the rounding of the BLAS kernel (the GP fits): measured over eight
    # OPENBLAS_CORETYPE settings on an AMD EPYC 59-88x and 0.51-1.14 mm, >= 100x on AVX-512
    # machines; pure random search (n_initial_points = n_calls) 10.5x and
    # 2.77 mm
    assert r.initial_error / r.best_error >= 30.0
    assert np.max(np.abs(r.best_theta - truth)) < 2e-3  # m, of +-25 mm
    # every simulation is counted: one initial, one final, n_calls per subproblem
    assert toy.n_calls == r.n_evaluations == 2 + 20 * len(r.subproblems) == r.n_simulated
    hist = r.error_history
    assert np.all(np.diff(hist) <= 0.0)  # an incumbent is replaced only if the error drops
    with xr.open_dataset(out) as ds:
        assert ds.attrs["algorithm"] == "A4"
        assert json.loads(ds.attrs["config"])["bo"]["n_calls"] == 20
        assert list(ds["parameter"].values) == list(DROPPERS.names)
        np.testing.assert_array_equal(ds["estimate"].values, r.best_theta)
        np.testing.assert_array_equal(ds["true_value"].values, truth)
        assert ds.sizes["evaluation"] == r.n_evaluations
        assert int(ds["subproblem_n_simulations"].sum()) == r.n_evaluations - 2
        assert float(ds["best_error"]) == pytest.approx(r.best_error)
        assert ds["evaluation_error"].attrs["units"] == "N"
        e = ds["evaluation_error_global"].values[1:-1]
        assert np.min(e) == pytest.approx(r.best_error)
    assert not list(tmp_path.glob("*.tmp"))


def test_restart_requests_are_causal(tmp_path):
    """Every candidate equals its incumbent before restart_x, so a restarting forward that
    copies the incumbent's force there gives exactly the same identification."""
    lay = IDENT  # droppers and masts
    truth, ref = reference(lay, seed=4)
    full = ToyForward(lay, X)
    rst = ToyForward(lay, X, honour_restart=True)
    a = identify(lay, SerialEvaluator(full), ref, "A3", SMALL_CFG, tmp_path / "a.nc")
    b = identify(lay, SerialEvaluator(rst), ref, "A3", SMALL_CFG, tmp_path / "b.nc")
    np.testing.assert_array_equal(a.best_theta, b.best_theta)
    n_restart = 0
    for req in rst.requests:
        if req.restart_x is None:
            continue
        n_restart += 1
        changed = req.theta != req.incumbent
        assert np.all(lay.x[changed] > req.restart_x)
    assert n_restart == rst.n_calls - 2 - sum(1 for s in a.subproblems if s.label == "mast 2") * 7


@pytest.mark.slow
def test_resume_after_crash_equals_uninterrupted(tmp_path):
    truth, ref = reference(IDENT, seed=6)
    ok = identify(
        IDENT,
        SerialEvaluator(ToyForward(IDENT, X)),
        ref,
        "A2",
        SMALL_CFG,
        tmp_path / "ok" / "identify.nc",
    )
    out = tmp_path / "run" / "identify.nc"
    crash = ToyForward(IDENT, X, fail_after=40)  # dies inside a batch of 3
    with pytest.raises(RuntimeError, match="simulated crash"):
        identify(IDENT, SerialEvaluator(crash), ref, "A2", SMALL_CFG, out)
    journal = next(out.parent.glob("identify.journal-*.jsonl"))
    n_done = len(journal.read_text().splitlines()) - 1  # minus the header
    # the initial run, 5 subproblems of 7 (batches 3+3+1), one batch of 3; the batch in flight
    # (calls 40, 41: the 41st crashed) is lost although call 40 finished
    assert n_done == 1 + 5 * 7 + 3 and crash.n_calls == 40
    with open(journal, "a") as f:  # a torn line, as a kill -9 mid-write would leave
        f.write('{"i": 99, "sub": 3, "val')
    again = ToyForward(IDENT, X)
    res = identify(IDENT, SerialEvaluator(again), ref, "A2", SMALL_CFG, out)
    assert res.n_replayed == n_done
    assert again.n_calls == res.n_simulated == ok.n_evaluations - n_done
    assert res.n_evaluations == ok.n_evaluations
    np.testing.assert_array_equal(res.best_theta, ok.best_theta)
    assert res.best_error == ok.best_error
    np.testing.assert_array_equal(res.error_history, ok.error_history)
    with xr.open_dataset(out) as a, xr.open_dataset(tmp_path / "ok" / "identify.nc") as b:
        np.testing.assert_array_equal(a["evaluation_values"].values, b["evaluation_values"].values)
        assert int(a["evaluation_replayed"].sum()) == n_done
    # rerun of a finished run: nothing simulated
    third = ToyForward(IDENT, X)
    r3 = identify(IDENT, SerialEvaluator(third), ref, "A2", SMALL_CFG, out)
    assert third.n_calls == 0 and r3.n_replayed == ok.n_evaluations
    # a different seed is a different run: new journal, simulated again
    cfg = dict(SMALL_CFG, seed=6, bo=dict(SMALL_CFG["bo"], n_calls=3))
    other = ToyForward(IDENT, X)
    identify(IDENT, SerialEvaluator(other), ref, "A4", cfg, out)
    assert other.n_calls > 0 and len(list(out.parent.glob("identify.journal-*.jsonl"))) == 2


def test_a5_uses_span_error(tmp_path):
    truth, ref = reference(DROPPERS, seed=8)
    cfg = dict(A4_CFG, bo=dict(A4_CFG["bo"], n_calls=12, n_points=1000), schedule={"max_inner": 2})
    toy = ToyForward(DROPPERS, X)
    r = identify(DROPPERS, SerialEvaluator(toy), ref, "A5", cfg, tmp_path / "a5.nc")
    assert {s.window for s in r.subproblems} == {"span 2", "span 3"}
    assert r.best_error < 0.2 * r.initial_error
    # the subproblem's objective is the span error of the incumbent it returns
    last = r.subproblems[-1]
    w = windows_for(DROPPERS.mast_x, DROPPERS.spans, SECTOR)[last.window]
    assert last.best_error == pytest.approx(error_fc(toy.force(r.best_theta), ref.force, X, w))


def test_bad_inputs(tmp_path):
    truth, ref = reference(DROPPERS)
    ev = SerialEvaluator(ToyForward(DROPPERS, X))
    with pytest.raises(UserError, match="A1, A2, A3, A4, A5"):
        identify(DROPPERS, ev, ref, "B7", SMALL_CFG, tmp_path / "x.nc")
    with pytest.raises(UserError, match="config: nonsense: unknown key"):
        identify(DROPPERS, ev, ref, "A4", {"nonsense": 1}, tmp_path / "x.nc")
    bad = DROPPERS.zeros()
    bad[0] = 0.1
    with pytest.raises(UserError, match=r"initial_theta: L_d.s02.p1.w1: .*\[-0.025, 0.025\]"):
        identify(DROPPERS, ev, ref, "A4", SMALL_CFG, tmp_path / "x.nc", initial_theta=bad)
    assert ev.n_simulations == 0


def test_plot_identify(tmp_path):
    from catenary.commands.plot import plot_file

    truth, ref = reference(DROPPERS, seed=2)
    cfg = dict(SMALL_CFG, bo=dict(SMALL_CFG["bo"], n_calls=3))
    identify(
        DROPPERS,
        SerialEvaluator(ToyForward(DROPPERS, X)),
        ref,
        "A4",
        cfg,
        tmp_path / "r.nc",
        true_theta=truth,
    )
    with pytest.warns(UserWarning, match="no wire heights"):  # a toy case: no static model
        plot_file(tmp_path / "r.nc", str(tmp_path / "r.png"))
    assert (tmp_path / "r.png").stat().st_size > 20_000


def test_result_file_is_written_after_every_subproblem(tmp_path):
    """The netCDF result exists (complete = 0) while the run goes on, and is complete at the end."""
    import xarray as xr

    case = make_case()
    layout = layout_for(case, identified_only=True).subset(
        [n for n in layout_for(case, identified_only=True).names if n.startswith("L_d")][:4]
    )
    x = np.linspace(0.0, float(case.mast_x[-1]), 600)
    truth = layout.zeros() + 0.01
    fwd = ToyForward(layout, x)
    ref_force = fwd(EvalRequest(truth)).force
    sector = (float(case.mast_x[1]), float(case.mast_x[-2]))
    ref = Reference(x, ref_force, sector, 53.3)
    out = tmp_path / "id.nc"
    seen = []

    def log(line):
        if out.exists():
            with xr.open_dataset(out) as ds:
                seen.append((int(ds.attrs["complete"]), ds.sizes["subproblem"]))

    cfg = {
        "bo": {"n_calls": 6, "batch_size": 3, "n_initial_points": 2},
        "schedule": {"max_inner": 1},
    }
    identify(layout, SerialEvaluator(fwd), ref, "A4", cfg, out, on_subproblem=log)
    assert seen and all(c == 0 for c, _ in seen)
    assert [n for _, n in seen] == sorted(n for _, n in seen)
    with xr.open_dataset(out) as ds:
        assert int(ds.attrs["complete"]) == 1


def test_trust_region_passes_search_near_the_incumbent(tmp_path):
    """With bo.trust_shrink, a later pass over the same pair samples only inside a box around
    the pass-start incumbent (here: no wider than the first pass's move allows); the first
    pass uses the full bounds."""
    truth, ref = reference(DROPPERS)
    toy = ToyForward(DROPPERS, X)
    cfg = json.loads(json.dumps(A4_CFG))
    cfg["bo"].update(trust_shrink=0.2, trust_expand=0.0, n_calls=12)
    cfg["schedule"]["max_inner"] = 2
    out = tmp_path / "identify.nc"
    r = identify(DROPPERS, SerialEvaluator(toy), ref, "A4", cfg, out, true_theta=truth)
    with xr.open_dataset(out) as ds:
        sub = ds["evaluation_subproblem"].values
        vals = ds["evaluation_values"].values
        names = [tuple(str(n).split(",")) for n in ds["subproblem_variables"].values]
    seen: dict = {}
    for j, rec in enumerate(r.subproblems):
        cols = [DROPPERS.index(n) for n in rec.names]
        v = vals[sub == j][:, : len(cols)]
        half = 0.5 * (DROPPERS.bounds[cols, 1] - DROPPERS.bounds[cols, 0])
        spread = np.max(np.abs(v - np.median(v, axis=0)), axis=0)
        if rec.names in seen:
            assert np.all(spread <= 2 * 0.2 * half + 1e-12)  # inside the trust box
        else:
            assert np.any(spread > 0.4 * half)  # the first pass explores the full box
        seen[rec.names] = True
    assert len(seen) < len(r.subproblems)  # some pairs were visited twice
    assert [tuple(rec.names) for rec in r.subproblems] == names


def test_budget_stops_cleanly_and_a_larger_budget_continues_to_the_fresh_run(tmp_path):
    """--max-evaluations: at N (replayed evaluations included) the run stops with a valid result
    file (stop_reason 'budget'); the same call with a larger budget replays the first N and
    equals a fresh run with that budget, bit for bit. 17 cuts a batch of 3 in two."""
    truth, ref = reference(DROPPERS)
    out = tmp_path / "budget.nc"
    toy = ToyForward(DROPPERS, X)
    first = identify(DROPPERS, SerialEvaluator(toy), ref, "A4", SMALL_CFG, out, max_evaluations=17)
    assert first.stop_reason == "budget" and first.n_evaluations == 17 == toy.n_calls
    with xr.open_dataset(out) as ds:
        assert ds.attrs["stop_reason"] == "budget" and int(ds.attrs["complete"]) == 0
        assert ds.sizes["evaluation"] == 17
        np.testing.assert_array_equal(ds.estimate.values, first.best_theta)
    toy2 = ToyForward(DROPPERS, X)
    more = identify(DROPPERS, SerialEvaluator(toy2), ref, "A4", SMALL_CFG, out, max_evaluations=23)
    assert more.n_replayed == 17 and more.n_simulated == toy2.n_calls == 23 - 17
    fresh = identify(
        DROPPERS, SerialEvaluator(ToyForward(DROPPERS, X)), ref, "A4", SMALL_CFG,
        tmp_path / "fresh.nc", max_evaluations=23,
    )  # fmt: skip
    assert fresh.n_replayed == 0
    np.testing.assert_array_equal(more.best_theta, fresh.best_theta)
    assert more.best_error == fresh.best_error and more.stop_reason == fresh.stop_reason
    with xr.open_dataset(out) as a, xr.open_dataset(tmp_path / "fresh.nc") as b:
        np.testing.assert_array_equal(a.evaluation_values.values, b.evaluation_values.values)
        np.testing.assert_array_equal(a.evaluation_error.values, b.evaluation_error.values)
    # without a budget the run completes, and the budgeted prefix is still replayed
    done = identify(DROPPERS, SerialEvaluator(ToyForward(DROPPERS, X)), ref, "A4", SMALL_CFG, out)
    assert done.stop_reason == "completed" and done.n_replayed == 23 and done.n_evaluations == 30
    with pytest.raises(UserError, match="max-evaluations"):
        identify(DROPPERS, SerialEvaluator(toy), ref, "A4", SMALL_CFG, out, max_evaluations=0)


def test_work_units_are_span_windows_and_a_retried_unit_ends_at_the_same_answer(tmp_path):
    """A4 runs one unit per span; a unit whose forward fails mid-way is retried from the
    unit's initial state, replays the journal, and the run equals the uninterrupted one."""
    truth, ref = reference(DROPPERS)
    clean = identify(DROPPERS, SerialEvaluator(ToyForward(DROPPERS, X)), ref, "A4", SMALL_CFG,
                     tmp_path / "clean.nc")  # fmt: skip
    assert [u.name for u in clean.units] == ["span-02", "span-03"]
    u2 = clean.units[1]
    assert u2.error_before == clean.units[0].error_after and u2.n_subproblems == 2
    assert u2.n_evaluations == 14 and u2.n_simulated == 14
    assert set(u2.changed) <= {n for n in DROPPERS.names if n.startswith("L_d.s03")} and u2.changed
    attempts: list[str] = []

    def retrying(name, attempt):
        for _ in range(3):
            attempts.append(name)
            try:
                return attempt()
            except RuntimeError:
                continue
        raise AssertionError("no attempt succeeded")

    class FailOnce(SerialEvaluator):
        """Raises once, at the batch that would take the run past 20 simulations."""

        def __init__(self, forward):
            super().__init__(forward)
            self.count, self.failed = 0, False

        def map(self, requests):
            if not self.failed and self.count + len(requests) > 20:  # inside span 3's unit
                self.failed = True
                raise RuntimeError("injected failure")
            self.count += len(requests)
            return super().map(requests)

    out = tmp_path / "retried.nc"
    ev = FailOnce(ToyForward(DROPPERS, X))
    got = identify(DROPPERS, ev, ref, "A4", SMALL_CFG, out, unit_runner=retrying)
    assert attempts == ["span-02", "span-03", "span-03"]
    np.testing.assert_array_equal(got.best_theta, clean.best_theta)
    assert got.best_error == clean.best_error
    assert got.n_replayed > 0 and got.n_simulated + got.n_replayed == got.n_evaluations
    assert [u.to_dict() | {"wall_time": 0} for u in got.units][0]["name"] == "span-02"
