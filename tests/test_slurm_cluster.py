"""On a running Slurm cluster (``deploy/slurm/start-cluster.sh``): the project's sbatch template,
submitted by ``flows.slurm_submit``, starts 2 MPI ranks that see each other, with srun (PMIx) and
with mpirun inside the allocation.

Skipped unless ``sinfo`` answers with an idle or mixed node, or ``CATENARY_TEST_SLURM=1`` asks
for the test (then a missing cluster fails it).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.waiting import wait_for

ROOT = Path(__file__).resolve().parent.parent


def _node_states() -> list[str]:
    """The Slurm node states ``sinfo`` reports (``[]`` without an answer)."""
    if shutil.which("sinfo") is None:
        return []
    try:
        r = subprocess.run(
            ["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, timeout=10, check=False
        )
    except subprocess.TimeoutExpired:
        return []
    return r.stdout.split() if r.returncode == 0 else []


def _free(states: list[str]) -> bool:
    return any(s in ("idle", "mix") for s in states)


def _slurm_up() -> bool:
    return _free(_node_states())


def wait_for_free_node(timeout: float = 180.0) -> None:
    """Wait until a node is idle or mixed: the job of a previous test may still be completing
    (state ``comp``) or hold the node (``alloc``). Fails with the states and the queue seen."""

    def queue() -> str:
        r = subprocess.run(["squeue"], capture_output=True, text=True, timeout=10, check=False)
        return f"squeue:\n{r.stdout}{r.stderr}"

    wait_for(_node_states, _free, timeout=timeout, poll=2.0,
             what="an idle or mixed Slurm node (sinfo)", context=queue)  # fmt: skip


REQUIRED = os.environ.get("CATENARY_TEST_SLURM") == "1"
_skip_without_slurm = pytest.mark.skipif(
    not REQUIRED and not _slurm_up(),
    reason="no running Slurm cluster (deploy/slurm/start-cluster.sh; CATENARY_TEST_SLURM=1)",
)


def needs_slurm(test):
    """Skipped without a running cluster; marked ``cluster`` (left out of ``make check``)."""
    return pytest.mark.cluster(_skip_without_slurm(test))


def _dry_run(*args: str) -> str:
    r = subprocess.run(
        [sys.executable, "-m", "flows.slurm_submit", "--dry-run", *args],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r.stdout


def serve_on_slurm_pool(
    srv, folder: Path, name: str, job_vars: dict, params: dict | None = None, limit: int = 1
) -> None:
    """On ``srv`` (tests.test_prefect_crash.Server): start the server, create the Slurm work
    pool ``test-slurm`` (deploy/slurm/base-job-template.json), deploy ``identify_flow`` as
    ``name`` with these job variables (and parameters) from ``folder/prefect.yaml``, and start
    a worker taking ``limit`` runs at once."""
    import json

    from tests.test_prefect_crash import BIN

    (folder / "prefect.yaml").write_text(
        f"name: {name}\nprefect-version: 3.9.4\nbuild: null\npush: null\n"
        f'pull:\n  - prefect.deployments.steps.set_working_directory:\n      directory: "{ROOT}"\n'
        f"deployments:\n  - name: {name}\n"
        "    entrypoint: flows/identify.py:identify_flow\n"
        + (f"    parameters: {json.dumps(params)}\n" if params is not None else "")
        + f"    work_pool: {{name: test-slurm, job_variables: {json.dumps(job_vars)}}}\n"
    )
    prefect = str(BIN / "prefect")
    srv.start_server()
    tpl = str(ROOT / "deploy/slurm/base-job-template.json")
    srv.run(prefect, "work-pool", "create", "test-slurm", "--type", "process",
            "--base-job-template", tpl)  # fmt: skip
    srv.run(prefect, "--no-prompt", "deploy", "--prefect-file", str(folder / "prefect.yaml"),
            "--all", timeout=120)  # fmt: skip
    srv.start("worker", prefect, "worker", "start", "--pool", "test-slurm", "--limit", str(limit))


def test_rendered_launchers():
    srun = _dry_run("--ntasks=2")
    assert "export SLURM_MPI_TYPE=pmix\n" in srun and "export SLURM_KILL_BAD_EXIT=1\n" in srun
    assert srun.rstrip().splitlines()[-1].endswith("-m flows.run_mpi --flow-run")
    mpirun = _dry_run("--launcher=mpirun", "--mpi=pmi2", "--module=mpi4py.bench", "--run-args=x")
    last = mpirun.rstrip().splitlines()[-1]
    assert last.startswith('mpirun -n "$SLURM_NTASKS" ') and last.endswith("-m mpi4py.bench x")
    assert "export SLURM_MPI_TYPE=pmi2\n" in mpirun
    for bad in ("--mpi=pmix;rm", "--module=a b"):
        r = subprocess.run(
            [sys.executable, "-m", "flows.slurm_submit", "--dry-run", bad],
            cwd=ROOT, capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert r.returncode == 2 and "expected names" in r.stderr


@needs_slurm
@pytest.mark.skipif(os.geteuid() != 0, reason="start-cluster.sh needs root")
def test_start_cluster_is_a_no_op_when_running():
    r = subprocess.run(
        ["bash", str(ROOT / "deploy/slurm/start-cluster.sh")],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert r.returncode == 0 and "already running" in r.stdout, r.stdout + r.stderr


@needs_slurm
@pytest.mark.parametrize("launcher", ["srun", "mpirun"])
def test_two_rank_job_through_slurm_submit(tmp_path, launcher):
    wait_for_free_node()
    env = dict(os.environ)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")  # mpirun as root (containers)
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    job_name = f"catenary-test-{launcher}"
    args = [
        "--ntasks=2",
        "--time=00:02:00",
        f"--job-name={job_name}",
        f"--log-dir={tmp_path}",
        f"--launcher={launcher}",
        "--module=mpi4py.bench",
        "--run-args=helloworld",
    ]
    proc = subprocess.run(
        [sys.executable, "-m", "flows.slurm_submit", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (job_id,) = re.findall(r"slurm_submit: job (\d+) submitted", proc.stdout)
    log = tmp_path / f"{job_name}-{job_id}.out"
    text = log.read_text()
    hello = sorted(re.findall(r"Hello, World! I am process (\d+) of (\d+)", text))
    assert hello == [("0", "2"), ("1", "2")], text
    assert f"job {job_id} ended with exit code 0" in proc.stdout


@needs_slurm
def test_failed_job_exit_code_and_log_tail(tmp_path):
    wait_for_free_node()
    # a module that does not exist: every rank fails, the job fails, its log tail is printed
    args = [
        "--ntasks=1",
        "--time=00:01:00",
        "--job-name=catenary-test-fail",
        f"--log-dir={tmp_path}",
        "--module=catenary_no_such_module",
        "--run-args=",
    ]
    proc = subprocess.run(
        [sys.executable, "-m", "flows.slurm_submit", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode != 0
    assert "No module named catenary_no_such_module" in proc.stdout, proc.stdout


@needs_slurm
@pytest.mark.slow
def test_identify_deployment_on_slurm_equals_direct_run(fe_reference, fe_tiny_direct, tmp_path):
    """A deployment of ``identify`` (the finite-element problem, ca220-small, small budget) on
    the Slurm pool (deploy/slurm/base-job-template.json) with ``ntasks = 2``: the worker submits
    the job, srun starts rank 0 (the flow) and rank 1 (BO evaluations), the run completes and
    its result equals the direct one-process run (``fe_tiny_direct``, the same budget)."""
    import numpy as np
    import xarray as xr

    from tests.conftest import FE_TINY_CONFIG, fe_spec
    from tests.test_prefect_crash import BIN, Server

    _, cache, ref = fe_reference

    wait_for_free_node()
    srv = Server(tmp_path)
    out = tmp_path / "identify-slurm.nc"
    job_vars = {"ntasks": 2, "time_limit": "00:10:00", "job_name": "catenary-test-identify",
                "python": sys.executable, "workdir": str(ROOT)}  # fmt: skip
    params = {"spec": fe_spec(cache, ref), "config": FE_TINY_CONFIG, "out": str(out),
              "batch_timeout": 300, "max_evaluations": 9}  # fmt: skip
    prefect = str(BIN / "prefect")
    try:
        serve_on_slurm_pool(srv, tmp_path, "identify-slurm-test", job_vars, params, limit=1)
        r = srv.run(prefect, "deployment", "run", "identify/identify-slurm-test", "--watch",
                    "--watch-timeout", "400", timeout=420)  # fmt: skip
        assert "Completed" in r.stdout, r.stdout + srv.log("worker")
        # the run is COMPLETED before the job ends (ranks shut down): wait for sbatch --wait
        wait_for(lambda: srv.log("worker"), lambda log: "ended with exit code" in log,
                 timeout=60, what="sbatch --wait to report the job's end")  # fmt: skip
    finally:
        srv.close()
    worker_log = srv.log("worker")
    (job_id,) = re.findall(r"slurm_submit: job (\d+) submitted", worker_log)
    assert f"job {job_id} ended with exit code 0" in worker_log
    job_log = (ROOT / "out" / "slurm" / f"catenary-test-identify-{job_id}.out").read_text()
    assert "on 2 worker(s)" in job_log, job_log  # both ranks evaluated the batches
    _, direct_out = fe_tiny_direct
    with xr.open_dataset(out) as ds, xr.open_dataset(direct_out) as dr:
        assert ds.sizes["evaluation"] == dr.sizes["evaluation"] == 9
        # other processes: equal to 1e-9 (BLAS reductions may round differently)
        np.testing.assert_allclose(ds.estimate.values, dr.estimate.values, atol=1e-9)
        assert float(ds.best_error) == pytest.approx(float(dr.best_error), rel=1e-9)
