"""Deployments: prefect.yaml and the Slurm templates render and parse; end to end with a real
Prefect server, a process work pool, ``prefect deploy`` and a worker on the finite-element
problem (ca220-small, small budget; slow).
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.support.waiting import wait_for

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def test_sbatch_template_renders_and_command_parses(tmp_path):
    from flows import run_mpi, slurm_submit

    args = ["--ntasks", "8", "--time", "1-02:00:00", "--partition", "compute", "--account", "rail"]
    proc = subprocess.run(
        [sys.executable, "-m", "flows.slurm_submit", *args, "--dry-run"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    script = proc.stdout
    assert "{{" not in script and "}}" not in script
    sb = dict(
        line[len("#SBATCH --") :].split("=", 1)
        for line in script.splitlines()
        if line.startswith("#SBATCH --")
    )
    assert sb["ntasks"] == "8" and sb["time"] == "1-02:00:00"
    assert sb["partition"] == "compute" and sb["account"] == "rail"
    (launch,) = [ln for ln in script.splitlines() if "flows.run_mpi" in ln]
    argv = shlex.split(launch)
    assert argv[0] == "srun" and argv[2:4] == ["-m", "flows.run_mpi"]
    assert run_mpi.parse_args(argv[4:]).flow_run
    path = tmp_path / "job.sbatch"
    path.write_text(script)
    subprocess.run(["bash", "-n", str(path)], check=True)  # shell syntax
    with pytest.raises(KeyError, match="ntasks"):
        slurm_submit.render("--ntasks={{ ntasks }}", {})
    with pytest.raises(SystemExit):
        slurm_submit.parse_args(["--time", "two hours"])


def test_slurm_job_template_command_parses():
    from prefect.utilities.templating import apply_values

    from flows import slurm_submit

    tpl = json.loads((ROOT / "deploy/slurm/base-job-template.json").read_text())
    props = tpl["variables"]["properties"]
    values = {k: v.get("default") for k, v in props.items()}
    values.update(python="/opt/venv/bin/python", workdir="/shared/catenary", ntasks=16)
    cmd = apply_values(tpl["job_configuration"]["command"], values)
    argv = shlex.split(cmd)
    assert argv[:3] == ["/opt/venv/bin/python", "-m", "flows.slurm_submit"]
    a = slurm_submit.parse_args(argv[3:])
    assert a.ntasks == 16 and a.time == "04:00:00" and a.partition == "" and a.launcher == "srun"
    assert a.workdir == "/shared/catenary"


def test_prefect_yaml_entrypoints_exist():
    import yaml

    from fem.case import builtin_case_names
    from inverse.gn.config import GNConfig
    from inverse.mpi_evaluator import load_target
    from problem.spec import ForwardSpec, IdentificationSpec

    doc = yaml.safe_load((ROOT / "deploy/prefect.yaml").read_text())
    names = {d["name"]: d for d in doc["deployments"]}
    assert {"identify-small", "identify-mpi-local", "identify-slurm", "identify-line",
            "identify-gn-mpi-local"} <= set(names)  # fmt: skip
    for d in doc["deployments"]:
        path, func = d["entrypoint"].split(":")
        assert (ROOT / path).exists()
        fl = load_target(path[:-3].replace("/", ".") + ":" + func)
        assert hasattr(fl, "deploy")  # a Prefect flow
        params = d.get("parameters") or {}
        fl.validate_parameters(params)
        # every deployment runs the finite-element problem of a built-in case
        if "manifest" in params:  # identify-line: the cases come from the manifest
            continue
        fwd = params["spec"]["forward"] if "spec" in params else params["forward"]
        case = ForwardSpec.from_dict(IdentificationSpec.from_dict(params["spec"]).forward
                                     if "spec" in params else fwd).case  # fmt: skip
        assert case in builtin_case_names(), d["name"]
        if params.get("spec", {}).get("algorithm") == "GN":
            GNConfig.from_dict(params["config"]["gn"])
    cmd = names["identify-mpi-local"]["work_pool"]["job_variables"]["command"]
    assert "flows.run_mpi --flow-run" in cmd


from tests.test_prefect_crash import _free_port, _stop  # noqa: E402 - one server helper


@pytest.mark.slow
def test_deploy_and_run_identify_small(fe_reference, fe_tiny_direct, tmp_path):
    import xarray as xr

    from tests.conftest import FE_TINY_CONFIG, fe_spec

    _, cache, ref = fe_reference
    spec = fe_spec(cache, ref)
    t_start = time.monotonic()
    home = tmp_path / "prefect-home"
    home.mkdir()
    port = _free_port()
    env = dict(os.environ)
    env.update(
        PREFECT_HOME=str(home),
        PREFECT_API_URL=f"http://127.0.0.1:{port}/api",
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PREFECT_CLI_PROMPT="false",
        CATENARY_ROOT=str(ROOT),
        PATH=f"{BIN}{os.pathsep}{env.get('PATH', '')}",
    )
    prefect = str(BIN / "prefect")
    out = tmp_path / "identify-small.nc"
    params = {"spec": spec, "config": FE_TINY_CONFIG, "out": str(out), "max_evaluations": 9}
    procs = []
    logs = []

    def start(name, *args):
        log = open(tmp_path / f"{name}.log", "w")
        logs.append(log)
        p = subprocess.Popen(
            [prefect, *args], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        procs.append(p)
        return p

    def run(*args, timeout=60):
        return subprocess.run(
            [prefect, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
        )

    try:
        server = start("server", "server", "start", "--host", "127.0.0.1", "--port", str(port))
        import urllib.request

        def health() -> bool:
            assert server.poll() is None, (tmp_path / "server.log").read_text()
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=1)
                return True
            except OSError:
                return False

        wait_for(health, timeout=120, what="the prefect server's /health")
        t_server = time.monotonic() - t_start
        r = run("work-pool", "create", "catenary-local", "--type", "process")
        assert r.returncode == 0, r.stdout + r.stderr
        tpl = "deploy/slurm/base-job-template.json"  # the server accepts the Slurm pool template
        r = run(
            "work-pool", "create", "catenary-slurm", "--type", "process", "--base-job-template", tpl
        )  # noqa: E501
        assert r.returncode == 0, r.stdout + r.stderr
        r = run(
            "--no-prompt", "deploy", "--prefect-file", "deploy/prefect.yaml", "-n", "identify-small"
        )  # noqa: E501
        assert r.returncode == 0 and "successfully created" in r.stdout, r.stdout + r.stderr
        start("worker", "worker", "start", "--pool", "catenary-local", "--limit", "1")
        r = run(
            "deployment", "run", "identify/identify-small", "--params", json.dumps(params),
            "--watch", "--watch-timeout", "600", timeout=620,
        )  # fmt: skip
        assert r.returncode == 0 and "Completed" in r.stdout, (
            r.stdout + r.stderr + (tmp_path / "worker.log").read_text()
        )
        direct, _ = fe_tiny_direct
        with xr.open_dataset(out) as ds:
            assert ds.attrs["algorithm"] == "A4" and ds.attrs["stop_reason"] == "budget"
            assert ds.sizes["evaluation"] == 9
            # the worker's process: equal to 1e-9 (BLAS reductions may round differently)
            np.testing.assert_allclose(ds.estimate.values, direct.best_theta, atol=1e-9)
            assert float(ds.best_error) == pytest.approx(direct.best_error, rel=1e-9)
        # the progress line in the run's logs, relayed by the worker (possibly after the run's
        # COMPLETED state reached the server)
        wait_for(lambda: (tmp_path / "worker.log").read_text(),
                 lambda log: "subproblem 2 of 8" in log, timeout=60,
                 what="'subproblem 2 of 8' in the worker's log")  # fmt: skip
    finally:
        for p in reversed(procs):
            _stop(p)
        for f in logs:
            f.close()
    elapsed = time.monotonic() - t_start
    print(f"deploy integration: server up {t_server:.1f} s, total {elapsed:.1f} s")


def _flow_run_pid(run_id: str) -> int | None:
    """The process whose environment names the flow run (the worker's flow-run process)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            env = (proc / "environ").read_bytes()
        except OSError:
            continue
        if f"PREFECT__FLOW_RUN_ID={run_id}".encode() in env.split(b"\0"):
            return int(proc.name)
    return None


def _journal_records(out: Path) -> int:
    """Evaluations in the journal(s) beside ``out`` (header lines excluded)."""
    n = 0
    for j in out.parent.glob(f"{out.stem}.journal-*.jsonl"):
        n += sum(1 for line in j.read_text().splitlines() if line.startswith('{"i"'))
    return n


@pytest.mark.slow
def test_sigkilled_identify_run_is_crashed_and_a_new_run_resumes(fe_reference, tmp_path):
    """SIGKILL the flow-run process of the identify deployment in the middle of a span task:
    Prefect marks the run CRASHED (the process worker sees its exit); a new run of the
    deployment resumes from the journal, simulates no journaled evaluation again, and ends at
    the answer of the uninterrupted direct run."""

    import xarray as xr

    from inverse.evaluator import SerialEvaluator
    from problem.identification import build_problem, identify_problem
    from tests.conftest import FE_TINY_CONFIG, fe_spec
    from tests.test_prefect_crash import Server

    _, cache, ref = fe_reference
    spec = fe_spec(cache, ref)
    out = tmp_path / "killed.nc"
    budget = 25  # initial + 6 subproblems of 4: several batches, the kill lands inside span-03
    params = {"spec": spec, "config": FE_TINY_CONFIG, "out": str(out), "max_evaluations": budget}
    srv = Server(tmp_path)
    prefect = str(BIN / "prefect")
    try:
        srv.start_server()
        srv.run(prefect, "work-pool", "create", "catenary-local", "--type", "process")
        srv.run(prefect, "--no-prompt", "deploy", "--prefect-file", "deploy/prefect.yaml",
                "-n", "identify-small", timeout=120)  # fmt: skip
        srv.start("worker", prefect, "worker", "start", "--pool", "catenary-local")
        dep = srv.rest("GET", "/deployments/name/identify/identify-small")

        def create_run() -> str:
            body = {"parameters": params}
            return srv.rest("POST", f"/deployments/{dep['id']}/create_flow_run", body)["id"]

        def state(run_id: str) -> str:
            return srv.rest("GET", f"/flow_runs/{run_id}")["state"]["type"]

        first = create_run()
        log = lambda: srv.log("worker")  # noqa: E731
        # at least one batch journaled, the run still going: kill the flow-run process
        wait_for(lambda: (_journal_records(out), state(first)),
                 lambda v: v[0] >= 3 or v[1] in ("COMPLETED", "FAILED", "CRASHED"),
                 timeout=600, poll=0.2, what="3 journaled evaluations", context=log)  # fmt: skip
        assert state(first) == "RUNNING", (state(first), log())
        pid = _flow_run_pid(first)
        assert pid is not None, "flow-run process not found"
        os.kill(pid, signal.SIGKILL)
        wait_for(lambda: state(first), lambda s: s == "CRASHED", timeout=120,
                 what="the killed run CRASHED", context=log)  # fmt: skip
        journaled = _journal_records(out)
        assert 0 < journaled < budget
        second = create_run()
        ended = ("COMPLETED", "FAILED", "CRASHED")
        end = wait_for(lambda: state(second), lambda s: s in ended, timeout=900, poll=1.0,
                       what="the second run to end", context=log)  # fmt: skip
        assert end == "COMPLETED", log()
    finally:
        srv.close()
    problem = build_problem(spec)
    direct = identify_problem(
        problem, SerialEvaluator(problem.forward_factory.build()), FE_TINY_CONFIG,
        str(tmp_path / "direct.nc"), max_evaluations=budget,
    )  # fmt: skip
    with xr.open_dataset(out) as ds:
        assert int(ds.attrs["n_replayed"]) == journaled  # every journaled evaluation replayed
        assert int(ds.attrs["n_simulated_this_run"]) == budget - journaled
        np.testing.assert_allclose(ds.estimate.values, direct.best_theta, atol=1e-9)
        # the same geometry; its ErrorFc computed in other processes agrees to rounding
        # (measured 3e-13 relative), not bit for bit
        assert float(ds.best_error) == pytest.approx(direct.best_error, rel=1e-9)
