"""identify-line with each section as its own deployment run (the way each section becomes its
own Slurm job), on a real Prefect server and a process worker started by the test (loopback):
two ca220-small sections run concurrently as runs of the ``identify-section`` deployment, are
children of the line's flow run, and give the same line dataset as ``catenary line``."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import xarray as xr

from tests.test_prefect_crash import BIN, Server


@pytest.mark.slow
def test_sections_as_deployment_runs_equal_the_direct_line(two_a4_line, tmp_path):
    manifest, opts, direct = two_a4_line
    srv = Server(tmp_path)
    try:
        srv.start_server()
        prefect = str(BIN / "prefect")
        srv.run(prefect, "work-pool", "create", "catenary-local", "--type", "process")
        srv.run(prefect, "--no-prompt", "deploy", "--prefect-file", "deploy/prefect.yaml",
                "-n", "identify-section", timeout=120)  # fmt: skip
        srv.start("worker", prefect, "worker", "start", "--pool", "catenary-local", "--limit", "2")
        out = tmp_path / "line.nc"
        params = {
            "manifest": str(manifest),
            "out": str(out),
            "max_concurrent": 2,
            "forward_options": opts,
            "section_deployment": "identify/identify-section",
        }
        r = srv.run(sys.executable, "-m", "flows.run_mpi", "identify-line", "--params",
                    json.dumps(params), timeout=900)  # fmt: skip
        assert '"state": "COMPLETED"' in r.stdout, r.stdout + r.stderr + srv.log("worker")
        runs = srv.rest("POST", "/flow_runs/filter", {"sort": "START_TIME_ASC"})
        line = [x for x in runs if x["name"] and not x["name"].startswith("section-")]
        sections = {x["name"]: x for x in runs if x["name"].startswith("section-")}
        assert sorted(sections) == ["section-s1", "section-s2"]
        dep = srv.rest("GET", "/deployments/name/identify/identify-section")
        for x in sections.values():
            assert x["deployment_id"] == dep["id"] and x["state_type"] == "COMPLETED"
            assert x["parent_task_run_id"] is not None  # linked under the line's flow run
        assert len(line) == 1 and line[0]["state_type"] == "COMPLETED"
        # both sections ran at once (worker limit 2): their run intervals overlap
        (a, b) = sorted(sections.values(), key=lambda x: x["start_time"])
        assert b["start_time"] < a["end_time"]
    finally:
        srv.close()
    with xr.open_dataset(out) as a, xr.open_dataset(direct) as b:
        assert list(a.section_status.values) == ["finished", "finished"]
        assert list(a.parameter.values) == list(b.parameter.values)
        # other processes (the worker's flow runs): equal to 1e-9 m
        np.testing.assert_allclose(a.estimate.values, b.estimate.values, rtol=0, atol=1e-9)
