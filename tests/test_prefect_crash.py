"""A SIGKILLed flow-run process ends CRASHED: with a real ``prefect server start`` (127.0.0.1),
process work pools and workers, all started and stopped here (slow, about 3 minutes).

1. Worker alive: the worker sees the flow-run process exit with -9 and reports CRASHED.
2. Worker killed too (a lost node): the heartbeat automation of
   ``deploy/slurm/crash_automation.py`` reports CRASHED when the heartbeats stop.
3. On the single-node Slurm cluster (skipped without one): the Slurm pool's job command submits
   ``sbatch --wait``; rank 0 of the 2-rank job is SIGKILLed; srun ends the step, the job fails, the
   worker reports CRASHED.

The probe flow is ``tests/prefect_crash_flow.py`` (one task ``span-08`` that sleeps). The test
process talks to the server over its REST API only, so no Prefect setting leaks into it.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from datetime import UTC, datetime
from pathlib import Path

import pytest

from tests.support.waiting import wait_for
from tests.test_slurm_cluster import _slurm_up, wait_for_free_node

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
HEARTBEAT_S = 30  # Prefect's minimum
WITHIN_S = 45  # automation window; >= 1.5 heartbeats here to keep the test short


def test_crash_automation_definition():
    """The automation's trigger and action, without a server."""
    from datetime import timedelta
    from importlib import util

    spec = util.spec_from_file_location(
        "crash_automation", ROOT / "deploy/slurm/crash_automation.py"
    )
    mod = util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    a = mod.crash_automation(540)
    assert a.trigger.posture.value == "Proactive" and a.trigger.within == timedelta(seconds=540)
    assert a.trigger.after == {"prefect.flow-run.heartbeat"}
    assert a.trigger.expect == {"prefect.flow-run.*"} and a.trigger.for_each == {
        "prefect.resource.id"
    }
    (action,) = a.actions
    assert action.state.value == "CRASHED" and "540 s" in action.message
    with pytest.raises(SystemExit):
        mod.main(["--within", "10"])  # below the minimum heartbeat frequency


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT to the process group we started, then SIGKILL if it lingers."""
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGINT, 10), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


class Server:
    """A Prefect server on 127.0.0.1 with its own PREFECT_HOME, and the processes around it."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.port = _free_port()
        self.api = f"http://127.0.0.1:{self.port}/api"
        self.env = dict(os.environ)
        self.env.update(
            PREFECT_HOME=str(tmp / "prefect-home"),
            PREFECT_API_URL=self.api,
            PREFECT_SERVER_ANALYTICS_ENABLED="false",
            PREFECT_CLI_PROMPT="false",
            PREFECT_FLOWS_HEARTBEAT_FREQUENCY=str(HEARTBEAT_S),
            CATENARY_ROOT=str(ROOT),
            OMPI_ALLOW_RUN_AS_ROOT="1",
            OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
            PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
        )
        self.procs: list[subprocess.Popen] = []
        self.logs = []

    def start(self, name: str, *argv: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        self.logs.append(log)
        p = subprocess.Popen(
            list(argv), cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        self.procs.append(p)
        return p

    def start_server(self, timeout: float = 120.0) -> subprocess.Popen:
        """``prefect server start`` on 127.0.0.1, waited for until /health answers."""
        p = self.start("server", str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1",
                       "--port", str(self.port))  # fmt: skip
        deadline = time.monotonic() + timeout
        while True:
            assert p.poll() is None, self.log("server")
            try:
                urllib.request.urlopen(self.api + "/health", timeout=1)
                return p
            except OSError:
                assert time.monotonic() < deadline, f"prefect server did not start in {timeout} s"
                time.sleep(0.5)

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def run(self, *argv: str, timeout: float = 90) -> subprocess.CompletedProcess:
        r = subprocess.run(
            list(argv), cwd=ROOT, env=self.env, capture_output=True, text=True, timeout=timeout
        )
        assert r.returncode == 0, r.stdout + r.stderr
        return r

    def rest(self, method: str, path: str, body: dict | None = None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(
            self.api + path, data=data, method=method, headers={"Content-Type": "application/json"}
        )
        for attempt in range(6):  # the server answers 503 while SQLite is busy; retry as
            try:  # Prefect's own client does
                with urllib.request.urlopen(req, timeout=30) as r:
                    return json.loads(r.read() or "null")
            except urllib.error.HTTPError as e:
                if e.code not in (429, 502, 503) or attempt == 5:
                    raise
                time.sleep(1.0 + attempt)

    def close(self) -> None:
        for p in reversed(self.procs):
            _stop(p)
        for f in self.logs:
            f.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):  # used by the slow tests only
    tmp = tmp_path_factory.mktemp("prefect-crash")
    srv = Server(tmp)
    try:
        srv.start_server()
        prefect = str(BIN / "prefect")
        srv.run(prefect, "work-pool", "create", "crash-local", "--type", "process")
        tpl = str(ROOT / "deploy/slurm/base-job-template.json")
        srv.run(prefect, "work-pool", "create", "crash-slurm", "--type", "process",
                "--base-job-template", tpl)  # fmt: skip
        srv.run(sys.executable, str(ROOT / "deploy/slurm/crash_automation.py"),
                "--within", str(WITHIN_S))  # fmt: skip
        (tmp / "prefect.yaml").write_text(_prefect_yaml(tmp))
        r = srv.run(prefect, "--no-prompt", "deploy", "--prefect-file", str(tmp / "prefect.yaml"),
                    "--all", timeout=120)  # fmt: skip
        assert "crash-local" in r.stdout and "crash-slurm" in r.stdout, r.stdout
        yield srv
    finally:
        srv.close()


def _prefect_yaml(tmp: Path) -> str:
    slurm_vars = {
        "ntasks": 2,
        "time_limit": "00:10:00",
        "job_name": "crash-probe",
        "python": sys.executable,
        "workdir": str(ROOT),
    }
    return f"""
name: crash-test
prefect-version: 3.9.4
build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{ROOT}"
deployments:
  - name: crash-local
    entrypoint: tests/prefect_crash_flow.py:crash_probe
    work_pool: {{name: crash-local, job_variables: {{}}}}
  - name: crash-slurm
    entrypoint: tests/prefect_crash_flow.py:crash_probe
    work_pool: {{name: crash-slurm, job_variables: {json.dumps(slurm_vars)}}}
"""


def _create_run(srv: Server, deployment: str, pid_file: Path) -> str:
    dep = srv.rest("GET", f"/deployments/name/crash-probe/{deployment}")
    body = {"parameters": {"pid_file": str(pid_file)}}
    run = srv.rest("POST", f"/deployments/{dep['id']}/create_flow_run", body)
    return run["id"]


def _state(srv: Server, run_id: str) -> dict:
    return srv.rest("GET", f"/flow_runs/{run_id}")["state"]


def _events(srv: Server, run_id: str, names: list[str] | None = None) -> list[dict]:
    """The server's events of the run (up to 50, oldest first), of these names if given."""
    flt = {"resource": {"id": [f"prefect.flow-run.{run_id}"]}, "order": "ASC"}
    if names is not None:
        flt["event"] = {"name": names}
    return srv.rest("POST", "/events/filter", {"filter": flt, "limit": 50})["events"]


def _heartbeats(srv: Server, run_id: str) -> int:
    """Number of ``prefect.flow-run.heartbeat`` events the server has for the run."""
    return len(_events(srv, run_id, ["prefect.flow-run.heartbeat"]))


def _since_last_heartbeat(srv: Server, run_id: str) -> float | None:
    """Seconds since the run's latest heartbeat occurred (None before the first)."""
    beats = _events(srv, run_id, ["prefect.flow-run.heartbeat"])
    if not beats:
        return None
    last = max(datetime.fromisoformat(e["occurred"]) for e in beats)
    return (datetime.now(UTC) - last).total_seconds()


def _state_type(srv: Server, run_id: str, want: str):
    """Wait-probe pair: the run's state type, and whether it is ``want``."""
    return (lambda: _state(srv, run_id)["type"]), (lambda t: t == want)


def _timeline(srv: Server, run_id: str) -> str:
    """The run's state and message, and its events' occurred/received times, for failures."""
    state = _state(srv, run_id)
    lines = [f"state {state['type']}: {state.get('message')!r}"]
    lines += [
        f"  {e['event']}: occurred {e['occurred']}, received {e['received']}"
        for e in _events(srv, run_id)
    ]
    return "\n".join(lines)


def _pid(pid_file: Path) -> tuple[int, str]:
    pid, _, job = pid_file.read_text().partition(" ")
    return int(pid), job.strip()


def _start_and_kill(srv: Server, deployment: str, pid_file: Path, start_timeout: float):
    """Run the deployment, wait for its task to run under its name, SIGKILL the flow-run
    process."""
    run_id = _create_run(srv, deployment, pid_file)
    timeline = lambda: _timeline(srv, run_id)  # noqa: E731
    wait_for(pid_file.exists, timeout=start_timeout, what=f"flow run {run_id} to start its task",
             context=timeline)  # fmt: skip
    wait_for(*_state_type(srv, run_id, "RUNNING"), timeout=30, what="the run RUNNING",
             context=timeline)  # fmt: skip
    pid, job = _pid(pid_file)
    # the task run reaches the server as events: first under Prefect's default name
    # (sleeping_span-xxx), renamed span-08 once its task_run_name is applied
    flt = {"flow_runs": {"id": {"any_": [run_id]}}}
    wait_for(lambda: [t["name"] for t in srv.rest("POST", "/task_runs/filter", flt)],
             lambda names: names == ["span-08"], timeout=60, what="one task run named span-08",
             context=timeline)  # fmt: skip
    os.kill(pid, signal.SIGKILL)
    return run_id, pid, job, time.monotonic()


def _crashed(srv: Server, run_id: str, timeout: float, what: str = "the run CRASHED") -> dict:
    """Wait for the run's CRASHED state; return it."""
    return wait_for(
        lambda: _state(srv, run_id), lambda s: s["type"] == "CRASHED", timeout=timeout,
        what=what, poll=1.0, context=lambda: _timeline(srv, run_id),
    )  # fmt: skip


@pytest.mark.slow
def test_killed_flow_run_process_crashed_by_worker(server):
    worker = server.start("worker-local", str(BIN / "prefect"), "worker", "start",
                          "--pool", "crash-local", "--limit", "1")  # fmt: skip
    pid_file = server.tmp / "local.pid"
    try:
        run_id, pid, _, t_kill = _start_and_kill(server, "crash-local", pid_file, 120)
        state = _crashed(server, run_id, 60)
        print(f"worker alive: CRASHED {time.monotonic() - t_kill:.1f} s after SIGKILL")
        flt = {"flow_runs": {"id": {"any_": [run_id]}}}
        for task in server.rest("POST", "/task_runs/filter", flt):
            print(f"task run {task['name']}: {task['state']['type']}")
        assert "exited with status code" in state["message"], _timeline(server, run_id)
        assert worker.poll() is None  # the worker goes on
    finally:
        # and stops here: left polling crash-local, it took the next test's run in CI and
        # reported it CRASHED 2 s after the kill, while the "lost" worker was another
        _stop(worker)


@pytest.mark.slow
def test_killed_worker_and_flow_run_crashed_by_heartbeat_automation(server):
    worker = server.start("worker-nohb", str(BIN / "prefect"), "worker", "start",
                          "--pool", "crash-local", "--limit", "1")  # fmt: skip
    pid_file = server.tmp / "lost-node.pid"
    run_id = _create_run(server, "crash-local", pid_file)
    timeline = lambda: _timeline(server, run_id)  # noqa: E731
    wait_for(pid_file.exists, timeout=120, what="the flow run to start its task", context=timeline)
    submitted = f"submitting flow run '{run_id}'"
    wait_for(lambda: server.log("worker-nohb"), lambda log: submitted in log, timeout=30,
             what="this worker to submit the run", context=timeline)  # fmt: skip
    pid, _ = _pid(pid_file)
    # the automation arms on a heartbeat (a run killed before its first one stays RUNNING), and
    # acts WITHIN_S after the last one: kill just after one, so that "still RUNNING 2 s after
    # the kill" below holds with WITHIN_S - 10 s to spare on a loaded machine
    wait_for(lambda: _since_last_heartbeat(server, run_id), lambda s: s is not None and s < 10,
             timeout=HEARTBEAT_S + 60, what="a heartbeat of the run in the last 10 s",
             context=timeline)  # fmt: skip
    assert _state(server, run_id)["type"] == "RUNNING", timeline()
    os.killpg(worker.pid, signal.SIGKILL)  # the worker first: nobody sees the exit code
    worker.wait(10)
    os.kill(pid, signal.SIGKILL)
    t_kill = time.monotonic()
    time.sleep(2)
    # a zombie until the automation acts
    assert _state(server, run_id)["type"] == "RUNNING", timeline()
    state = _crashed(server, run_id, WITHIN_S + HEARTBEAT_S + 30,
                     "the heartbeat automation to mark the run CRASHED")  # fmt: skip
    print(f"worker lost: CRASHED {time.monotonic() - t_kill:.1f} s after SIGKILL")
    assert "No heartbeat" in state["message"], timeline()


@pytest.mark.slow
@pytest.mark.cluster
@pytest.mark.skipif(not _slurm_up(), reason="no running Slurm cluster")
def test_killed_rank0_of_slurm_job_crashed_by_worker(server):
    wait_for_free_node()  # a previous test's job may still be completing
    worker = server.start("worker-slurm", str(BIN / "prefect"), "worker", "start",
                          "--pool", "crash-slurm", "--limit", "1")  # fmt: skip
    pid_file = server.tmp / "slurm.pid"
    run_id, pid, job, t_kill = _start_and_kill(server, "crash-slurm", pid_file, 180)
    assert job, "the flow run did not run inside a Slurm job"
    try:
        state = _crashed(server, run_id, 90)
        print(f"slurm job {job}: CRASHED {time.monotonic() - t_kill:.1f} s after SIGKILL of rank 0")
        assert "exited with status code" in state["message"], _timeline(server, run_id)
        show = ["scontrol", "show", "job", job]
        wait_for(
            lambda: subprocess.run(show, capture_output=True, text=True).stdout,
            lambda info: "JobState=FAILED" in info,
            timeout=60,
            what=f"job {job} FAILED",
        )
        assert f"slurm_submit: job {job} submitted" in server.log("worker-slurm")
    finally:
        subprocess.run(["scancel", job], check=False)
    assert worker.poll() is None
