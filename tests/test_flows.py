"""Prefect flows in Prefect's test harness (private PREFECT_HOME, no server): the identify flow
on the finite-element problem and, with the problem builder swapped for the toy (test support),
its retry from the journal; synth and simulate share the CLI's implementation; the progress
listener; the MPI entry point's command line; worker-side modules do not import Prefect.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from common.errors import UserError
from inverse.bo.identify import SubproblemRecord
from problem.progress import Progress, format_duration, schedule_sizes
from tests.conftest import FAST_TOY_CONFIG as FAST
from tests.conftest import FE_TINY_CONFIG, fe_spec


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    home = tmp_path_factory.mktemp("prefect-home")
    old = {k: os.environ.get(k) for k in ("PREFECT_HOME", "PREFECT_SERVER_ANALYTICS_ENABLED")}
    os.environ["PREFECT_HOME"] = str(home)
    os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
    from prefect.settings import PREFECT_HOME, temporary_settings
    from prefect.testing.utilities import prefect_test_harness

    with (
        temporary_settings({PREFECT_HOME: str(home)}),
        prefect_test_harness(server_startup_timeout=120),
    ):
        yield home
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _toy_builder(**kwargs):
    from tests.support.toy_factory import toy_problem

    return lambda spec: toy_problem(**kwargs)


def _task_run_names(state) -> list[str]:
    """Names of the task runs of a finished flow run, as the Prefect API lists them."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    flt = FlowRunFilter(id=FlowRunFilterId(any_=[state.state_details.flow_run_id]))
    with get_client(sync_client=True) as client:
        return [t.name for t in client.read_task_runs(flow_run_filter=flt)]


def _serial_identify(tmp_path, problem, config, name="direct.nc", **kw):
    from inverse.evaluator import SerialEvaluator
    from problem.identification import identify_problem

    ev = SerialEvaluator(problem.forward_factory.build())
    return identify_problem(problem, ev, config, str(tmp_path / name), **kw)


@pytest.fixture(scope="module")
def toy_direct(tmp_path_factory):
    """The direct serial identification of the toy problem (``FAST``), which the toy flow runs
    (uninterrupted and retried) must equal bit for bit; run once for both."""
    from tests.support.toy_factory import toy_problem

    return _serial_identify(tmp_path_factory.mktemp("toy-direct"), toy_problem(), FAST)


@pytest.mark.slow
def test_identify_flow_on_fe_problem_matches_direct_call(
    harness, fe_reference, fe_tiny_direct, tmp_path
):
    import xarray as xr

    from flows.identify import identify_flow

    _, cache, ref = fe_reference
    spec = fe_spec(cache, ref)
    out = tmp_path / "flow.nc"
    state = identify_flow(
        spec=spec, config=FE_TINY_CONFIG, out=str(out), max_evaluations=9, return_state=True
    )
    summary = state.result()
    assert sorted(_task_run_names(state)) == ["modal-basis", "prepare-identification", "span-03"]
    direct, _ = fe_tiny_direct
    assert summary["stop_reason"] == direct.stop_reason == "budget"
    assert summary["n_evaluations"] == 9 and summary["n_simulated"] == 9
    assert summary["best_error"] == direct.best_error
    assert summary["best_theta"] == [float(v) for v in direct.best_theta]
    assert summary["n_ranks"] == 1
    with xr.open_dataset(out) as ds:
        assert ds.attrs["stop_reason"] == "budget" and ds.attrs["catenary_kind"] == "identify"
        assert ds.sizes["evaluation"] == 9
        assert float(ds.initial_error) > 20.0  # the design is far from the as-built (N)
    # the progress file holds one row per finished subproblem, from the records themselves
    with xr.open_dataset(summary["progress_path"]) as pr:
        assert list(pr.subproblem_evaluations.values) == [1 + 4 * (i + 1) for i in range(2)]


def test_identify_flow_matches_direct_call_on_toy(harness, toy_direct, tmp_path, monkeypatch):
    import xarray as xr

    import flows.identify
    from flows.identify import identify_flow

    monkeypatch.setattr(flows.identify, "build_problem", _toy_builder())
    monkeypatch.setattr(flows.identify, "modal_basis", lambda spec: {})  # no basis for the toy
    out = tmp_path / "flow.nc"
    state = identify_flow(
        spec={"forward": {"case": "toy"}}, config=FAST, out=str(out), return_state=True
    )
    summary = state.result()
    assert sorted(_task_run_names(state)) == ["prepare-identification", "span-02", "span-03",
                                             "span-04"]  # fmt: skip
    direct = toy_direct
    assert summary["best_error"] == direct.best_error
    assert summary["n_evaluations"] == 50 and summary["n_simulated"] == 50
    assert summary["stop_reason"] == "completed"
    with xr.open_dataset(out) as ds:
        np.testing.assert_array_equal(ds.estimate.values, direct.best_theta)
        assert ds.sizes["subproblem"] == 6 and ds.sizes["evaluation"] == 50
        assert ds.best_error < 0.5 * ds.initial_error
        hist = ds.subproblem_global_error.values
    with xr.open_dataset(summary["progress_path"]) as pr:
        np.testing.assert_array_equal(pr.subproblem_global_error.values, hist)
        assert list(pr.subproblem_evaluations.values) == [1 + 8 * (i + 1) for i in range(6)]
        assert np.all(np.diff(pr.subproblem_elapsed.values) >= 0)


def test_identify_task_retry_resumes_from_journal(harness, toy_direct, tmp_path, monkeypatch):
    """The forward raises once inside span 3's work unit; the unit's task retry starts from the
    unit's initial state, replays the journal and ends at the uninterrupted answer."""
    import flows.identify
    from flows.identify import identify_flow

    marker = tmp_path / "fail-once"
    marker.touch()
    builder = _toy_builder(fail_marker=str(marker), fail_after_calls=21)
    monkeypatch.setattr(flows.identify, "build_problem", builder)
    monkeypatch.setattr(flows.identify, "modal_basis", lambda spec: {})
    summary = identify_flow(
        spec={"forward": {"case": "toy"}}, config=FAST, out=str(tmp_path / "r.nc")
    )
    assert not marker.exists()
    direct = toy_direct
    assert summary["best_error"] == direct.best_error
    assert summary["best_theta"] == [float(v) for v in direct.best_theta]
    # span 3's first batch (4 evaluations) was journaled before the failing batch
    assert summary["n_replayed"] == 4 and summary["n_simulated"] == 46
    assert summary["n_units"] == 3


def test_synth_and_simulate_flows_write_the_cli_files(harness, fe_reference, tmp_path):
    """synth_flow writes the same file as ``catenary synth``; simulating its true parameters
    with simulate_flow reproduces its force; ``catenary plot`` opens both."""
    import xarray as xr

    from catenary.cli import main
    from flows.simulate import simulate_flow
    from flows.synth import synth_flow
    from problem.parameters import layout_for, write_parameters
    from problem.setup import shared_setup
    from problem.spec import ForwardSpec

    _, cache, cli_ref = fe_reference
    fwd = fe_spec(cache, cli_ref)["forward"]
    ref = tmp_path / "ref.nc"
    synth_flow(forward=fwd, seed=3, dropper_spans="3:3", out=str(ref))
    with xr.open_dataset(ref) as a, xr.open_dataset(cli_ref) as b:
        assert set(a.variables) == set(b.variables)
        for k in ("catenary_kind", "case", "reference_seed", "speed_kmh", "dropper_draw"):
            assert a.attrs[k] == b.attrs[k], k
        np.testing.assert_array_equal(a.contact_force_filtered.values, b.contact_force_filtered)
        truth = a.true_parameters.values
    case = shared_setup(ForwardSpec.from_dict(fwd)).case
    par = tmp_path / "true.nc"
    write_parameters(par, layout_for(case), truth)
    run = tmp_path / "run.nc"
    simulate_flow(forward=fwd, geometry=str(par), out=str(run))
    with xr.open_dataset(run) as ds, xr.open_dataset(ref) as r:
        np.testing.assert_array_equal(ds.contact_force_filtered.values, r.contact_force_filtered)
        assert ds.attrs["catenary_kind"] == "run"
    for f in (ref, run):
        assert main(["plot", str(f), "--out", str(f.with_suffix(".png"))]) == 0
        assert f.with_suffix(".png").stat().st_size > 10_000


def test_identify_flow_rejects_bad_input(harness, fe_reference, tmp_path):
    from flows.identify import identify_flow

    _, cache, ref = fe_reference
    state = identify_flow(
        spec=fe_spec(cache, ref, algorithm="A9"), out=str(tmp_path / "x.nc"), return_state=True
    )
    assert state.is_failed()
    with pytest.raises(UserError, match="A9"):
        state.result()
    state = identify_flow(
        spec=fe_spec(cache, ref), config={"bo": {"n_calls": 0}}, out=str(tmp_path / "y.nc"),
        return_state=True,
    )  # fmt: skip
    with pytest.raises(UserError, match="bo.n_calls"):
        state.result()


def _record(i, before, best, glob, n):
    return SubproblemRecord(i, f"span 2 pair {i + 1}", ("a",), "global", before, best, glob,
                            True, 8, 0.0, 0.0, 1, n)  # fmt: skip


def test_progress_line_and_eta():
    t = [100.0]
    lines = []
    p = Progress(4, lines.append, n_max=16, clock=lambda: t[0])
    assert p.line() == "subproblem 0 of 4 (<= 16), elapsed 0s, ETA -"
    t[0] = 130.0
    p(_record(0, 3.569, 2.936, 2.936, 9))
    assert lines[-2] == "[0] span 2 pair 1 (global): 3.569 -> 2.936 N, global 2.936 N"
    # 30 s for 1 of 4 subproblems: 90 s left
    assert lines[-1] == (
        "subproblem 1 of 4 (<= 16), 9 evaluations, best ErrorFc 2.936 N, elapsed 30s, ETA 1m30s"
    )
    assert format_duration(3725) == "1h02m"


def test_schedule_sizes_of_toy():
    from inverse.bo.schedules import ScheduleConfig, build_schedule
    from tests.support.toy_factory import toy_problem

    lay = toy_problem().layout
    # toy: spans 2..4 with 2 pairs each; A4 = per span repeat (max_inner) over its pairs
    assert schedule_sizes(build_schedule(lay, "A4", ScheduleConfig(max_inner=3))) == (6, 18)
    # A1: one outer repeat over the masts of the layout (2, 3, 4) and the 6 pairs
    one, most = schedule_sizes(build_schedule(lay, "A1", ScheduleConfig(max_outer=2)))
    assert most == 2 * one and one == len(lay.masts) + 6


def test_run_mpi_command_line():
    from flows.run_mpi import parse_args

    a = parse_args(["--flow-run"])
    assert a.flow_run and a.flow is None
    a = parse_args(["identify", "--params", '{"spec": {}}'])
    assert a.flow == "identify" and not a.flow_run
    for bad in ([], ["identify", "--flow-run"], ["nonsense"]):
        with pytest.raises(SystemExit):
            parse_args(bad)


def test_worker_side_modules_do_not_import_prefect_or_initialise_petsc():
    code = (
        "import sys, flows, flows.run_mpi, flows.slurm_submit, problem.evaluator_ranks, "
        "problem.progress, problem.collective, problem.basis, problem.line.run, "
        "inverse.mpi_evaluator, problem.identification, problem.forward, problem.runs\n"
        "assert 'petsc4py.PETSc' not in sys.modules, 'PETSc initialised at import'\n"
        "from tests.support.toy_factory import toy_problem\n"
        "toy_problem().forward_factory.build()\n"
        "assert not any(m == 'prefect' or m.startswith('prefect.') for m in sys.modules), 'prefect'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=os.getcwd())


@pytest.mark.slow
def test_run_mpi_two_ranks_matches_serial(fe_reference, fe_tiny_direct, tmp_path):
    """``mpirun -n 2 python -m flows.run_mpi identify``: rank 0 runs the Prefect flow (ephemeral)
    on the FE problem, rank 1 evaluates; the result equals the serial direct call bit for bit."""
    import json

    import xarray as xr

    _, cache, ref = fe_reference
    spec = fe_spec(cache, ref)
    out = tmp_path / "mpi.nc"
    params = {"spec": spec, "config": FE_TINY_CONFIG, "out": str(out), "max_evaluations": 9}
    env = dict(
        os.environ,
        PREFECT_HOME=str(tmp_path / "home"),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        OMPI_ALLOW_RUN_AS_ROOT="1",
        OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
    )
    for k in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte"))]:
        env.pop(k)  # when this test itself runs under mpirun
    cmd = ["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-m", "flows.run_mpi"]
    cmd += ["identify", "--params", json.dumps(params)]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert '"state": "COMPLETED"' in r.stdout
    assert "on 2 worker(s)" in r.stdout + r.stderr
    direct, _ = fe_tiny_direct
    # other processes (mpirun ranks): equal to 1e-9 m and 1e-9 relative in ErrorFc (their BLAS
    # reductions may round differently: measured 4e-13 m at most)
    with xr.open_dataset(out) as ds:
        np.testing.assert_allclose(ds.estimate.values, direct.best_theta, rtol=0, atol=1e-9)
        assert float(ds.best_error) == pytest.approx(direct.best_error, rel=1e-9)


@pytest.fixture(scope="session")
def gn_reference(tmp_path_factory, basis_cache):
    """The GN problem's records, built once per run for every xdist worker (its tests are not
    tied to the worker of this module's harness)."""
    from tests.support.gn_fe import make_gn_reference
    from tests.support.shared_dirs import built_once

    d = built_once(tmp_path_factory, "gn-reference",
                   lambda d: make_gn_reference(d, cache=basis_cache))  # fmt: skip
    return basis_cache, d / "reference.nc", d / "reference.survey.csv"


@pytest.mark.slow
def test_gn_flow_runs_one_task_per_window_and_equals_the_direct_run(
    harness, gn_reference, tmp_path, monkeypatch
):
    """GN on the FE problem (force + survey, two windows): one task run per window and one for
    the joint posterior; the forward fails once inside window-03, whose task retry replays
    the window's journal; the direct ``run_gn`` on the same journals replays every evaluation
    (the same path) and writes the same result."""
    import xarray as xr

    import flows.identify_gn
    from flows.identify import identify_flow
    from inverse.evaluator import SerialEvaluator
    from inverse.mpi_evaluator import ForwardFactory
    from problem.gn import build_gn, run_gn
    from tests.support.gn_fe import GN_FE_CONFIG, GN_FE_STEPS, gn_spec

    cache, ref, survey = gn_reference
    spec = gn_spec(cache, ref, survey)
    marker = tmp_path / "fail-once"
    marker.touch()

    def faulty_build(spec, **kw):
        gn = build_gn(spec, **kw)
        f = gn.forward_factory
        # after 34 + 33 static solves, window-03's start point and its 32 columns (one
        # journaled batch each), call 101 is its first trial run
        gn.forward_factory = ForwardFactory(
            "tests.support.faulty_forward:faulty_forward",
            {"target": f.target, "kwargs": f.kwargs, "fail_marker": str(marker),
             "fail_after_calls": 100},
        )  # fmt: skip
        return gn

    monkeypatch.setattr(flows.identify_gn, "build_gn", faulty_build)
    out = tmp_path / "flow.nc"
    state = identify_flow(spec=spec, config=GN_FE_CONFIG, out=str(out), return_state=True)
    summary = state.result()
    assert not marker.exists()  # the failure happened
    names = _task_run_names(state)
    assert sorted(set(names)) == sorted(["modal-basis", "prepare-gauss-newton", *GN_FE_STEPS])
    assert summary["steps"] == GN_FE_STEPS
    assert 0 < summary["n_replayed"] < 40  # window-03's batches journaled before the failure
    assert summary["n_computed"] == summary["n_evaluations"] - summary["n_replayed"]
    # the direct run replays the flow's journals: every evaluation, same parameter vectors
    gn = build_gn(spec)
    direct_out = tmp_path / "flow-direct.nc"
    (tmp_path / "flow-direct.gn-journal").symlink_to(tmp_path / "flow.gn-journal")
    forward = gn.forward_factory.build()
    calls = []
    res = run_gn(gn, SerialEvaluator(lambda r: calls.append(r) or forward(r)), GN_FE_CONFIG,
                 str(direct_out))  # fmt: skip
    assert calls == [] and res.counts.replayed == res.counts.simulations + res.counts.static_solves
    with xr.open_dataset(out) as a, xr.open_dataset(direct_out) as b:
        for v in ("estimate", "posterior_std", "posterior_covariance", "chi2", "nu"):
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
        assert a.sizes["window"] == 4
        assert np.all(a.posterior_std.values < a.prior_std.values)
        # the misfit flag: chi2/nu above its 99.9 % quantile; the inflated std follows it
        flagged = a.chi2_per_nu.values > a.chi2_per_nu_limit.values
        np.testing.assert_array_equal(a.misfit.values, flagged.astype(np.int8))
        birge = float(a.chi2.sum() / a.nu.sum())
        scale = np.sqrt(max(1.0, birge)) if flagged.any() else 1.0
        np.testing.assert_allclose(a.posterior_std_inflated, a.posterior_std * scale, rtol=1e-12)
    np.testing.assert_array_equal(summary["best_theta"], res.theta)
    assert summary["posterior_std"] == [float(v) for v in res.std[: len(gn.layout)]]


@pytest.mark.slow
def test_run_mpi_solves_the_modal_basis_on_both_ranks(fe_reference, tmp_path):
    """Under ``mpirun -n 2 python -m flows.run_mpi identify`` the ``modal-basis`` task solves
    the basis with both ranks (an empty cache), equal to the serial solve; the next run finds it
    in the cache, again on both ranks."""
    import json

    import xarray as xr

    _, cache, ref = fe_reference
    spec = fe_spec(tmp_path / "cache", ref)
    params = {"spec": spec, "config": FE_TINY_CONFIG, "out": str(tmp_path / "id.nc"),
              "max_evaluations": 1}  # fmt: skip
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "home"))
    for k in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte"))]:
        env.pop(k)  # when this test itself runs under mpirun
    cmd = ["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-m", "flows.run_mpi"]
    cmd += ["identify", "--params", json.dumps(params)]
    logs = []
    for _ in range(2):
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
        logs.append(r.stdout + r.stderr)
    assert "(solve on 2 rank(s)" in logs[0] and "(cache on 2 rank(s)" in logs[1]
    (mine,) = (tmp_path / "cache").glob("basis-*.nc")
    (serial,) = [p for p in cache.glob("basis-*.nc") if p.name == mine.name]
    with xr.open_dataset(mine) as a, xr.open_dataset(serial) as b:
        assert a.sizes["mode"] == b.sizes["mode"] > 100
        np.testing.assert_allclose(a.frequency_hz.values, b.frequency_hz.values, rtol=1e-9)


@pytest.mark.slow
def test_gn_flow_on_two_ranks_matches_serial(gn_reference, tmp_path):
    """``mpirun -n 2 python -m flows.run_mpi identify`` with algorithm GN on one window (span
    3; the GN flow with two windows is the test above): the window task's Jacobian batches go
    to both ranks; the result equals the serial direct run to 1e-9 m."""
    import json

    import xarray as xr

    from inverse.evaluator import SerialEvaluator
    from problem.gn import build_gn, run_gn
    from tests.support.gn_fe import GN_FE_CONFIG, gn_spec

    cache, ref, survey = gn_reference
    spec = gn_spec(cache, ref, survey, spans=(3, 3))
    out = tmp_path / "mpi.nc"
    params = {"spec": spec, "config": GN_FE_CONFIG, "out": str(out)}
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "home"))
    for k in [k for k in env if k.startswith(("OMPI_COMM_WORLD", "PMIX_", "OMPI_MCA_orte"))]:
        env.pop(k)  # when this test itself runs under mpirun
    cmd = ["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-m", "flows.run_mpi"]
    cmd += ["identify", "--params", json.dumps(params)]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    log = r.stdout + r.stderr
    assert r.returncode == 0 and '"state": "COMPLETED"' in r.stdout, log
    assert "on 2 worker(s)" in log and "window-03: chi2/nu" in log, log
    gn = build_gn(spec)
    direct = run_gn(gn, SerialEvaluator(gn.forward_factory.build()), GN_FE_CONFIG,
                    str(tmp_path / "serial.nc"))  # fmt: skip
    with xr.open_dataset(out) as ds:
        np.testing.assert_allclose(ds.estimate.values, direct.theta, rtol=0, atol=1e-9)
        # the std of the weakest directions comes from second differences of Phi (measured
        # curvature), which magnify the rounding-level differences of which rank ran which
        # evaluation: 1.3e-6 relative on a dropper left near its prior (6.9 of 12.5 mm)
        np.testing.assert_allclose(ds.posterior_std.values, direct.std[: len(gn.layout)],
                                   rtol=1e-5)  # fmt: skip
