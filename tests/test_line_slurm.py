"""identify-line on the single-node Slurm cluster (deploy/slurm/start-cluster.sh): each of two
ca220-small sections is a run of a deployment on the Slurm pool, so each becomes its own Slurm
job (submitted by the worker through flows.slurm_submit, run by srun); the line dataset equals
``catenary line``'s. Skipped without a running cluster (CATENARY_TEST_SLURM=1 requires it)."""

from __future__ import annotations

import json
import re
import sys

import numpy as np
import pytest
import xarray as xr

from tests.support.waiting import wait_for
from tests.test_slurm_cluster import ROOT, needs_slurm, serve_on_slurm_pool, wait_for_free_node


@needs_slurm
@pytest.mark.slow
def test_line_sections_as_slurm_jobs(two_a4_line, tmp_path):
    from tests.test_prefect_crash import Server

    wait_for_free_node()
    manifest, opts, direct = two_a4_line
    # one rank per job, so that the two section jobs fit the 2-core node at once
    job_vars = {"ntasks": 1, "time_limit": "00:10:00", "job_name": "catenary-test-section",
                "python": sys.executable, "workdir": str(ROOT)}  # fmt: skip
    out = tmp_path / "line.nc"
    params = {
        "manifest": str(manifest),
        "out": str(out),
        "max_concurrent": 2,
        "forward_options": opts,
        "section_deployment": "identify/identify-section-slurm",
    }
    srv = Server(tmp_path)
    try:
        serve_on_slurm_pool(srv, tmp_path, "identify-section-slurm", job_vars, limit=2)
        r = srv.run(sys.executable, "-m", "flows.run_mpi", "identify-line", "--params",
                    json.dumps(params), timeout=900)  # fmt: skip
        assert '"state": "COMPLETED"' in r.stdout, r.stdout + r.stderr + srv.log("worker")
        # the runs complete before their jobs end: wait for both sbatch --wait reports
        wait_for(lambda: srv.log("worker"), lambda log: log.count("ended with exit code") >= 2,
                 timeout=60, what="sbatch --wait to report both jobs' end")  # fmt: skip
    finally:
        srv.close()
    worker_log = srv.log("worker")
    jobs = re.findall(r"slurm_submit: job (\d+) submitted", worker_log)
    assert len(set(jobs)) == 2, worker_log  # one Slurm job per section
    for j in jobs:
        assert f"job {j} ended with exit code 0" in worker_log
    with xr.open_dataset(out) as a, xr.open_dataset(direct) as b:
        assert list(a.section_status.values) == ["finished", "finished"]
        np.testing.assert_allclose(a.estimate.values, b.estimate.values, rtol=0, atol=1e-9)
