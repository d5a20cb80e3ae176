"""The Prefect flow ``identify-line`` (Prefect's test harness, no server): two ca220-small
sections as subflow runs ``section-s1``/``section-s2``, two at once, children of the line's
flow run, with the line summary artifact; the line dataset equals ``catenary line``'s."""

from __future__ import annotations

import os

import numpy as np
import pytest
import xarray as xr


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    home = tmp_path_factory.mktemp("prefect-home")
    old = os.environ.get("PREFECT_HOME")
    os.environ["PREFECT_HOME"] = str(home)
    from prefect.settings import PREFECT_HOME, temporary_settings
    from prefect.testing.utilities import prefect_test_harness

    with (
        temporary_settings({PREFECT_HOME: str(home)}),
        prefect_test_harness(server_startup_timeout=120),
    ):
        yield home
    if old is None:
        os.environ.pop("PREFECT_HOME", None)
    else:
        os.environ["PREFECT_HOME"] = old


@pytest.mark.slow
def test_line_flow_runs_sections_as_concurrent_subflows(harness, two_a4_line, tmp_path):
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey

    from flows.identify_line import identify_line_flow

    manifest, opts, direct = two_a4_line
    out = tmp_path / "line.nc"
    state = identify_line_flow(manifest=str(manifest), out=str(out), max_concurrent=2,
                               forward_options=opts, return_state=True)  # fmt: skip
    assert state.is_completed()
    assert state.result()["status"] == {"s1": "finished", "s2": "finished"}
    line_id = state.state_details.flow_run_id
    with get_client(sync_client=True) as client:
        runs = {r.name: r for r in client.read_flow_runs()}
        assert {"section-s1", "section-s2"} <= set(runs)
        for n in ("section-s1", "section-s2"):
            parent = client.read_task_run(runs[n].parent_task_run_id)
            assert parent.flow_run_id == line_id  # a subflow of the line's run
        (art,) = client.read_artifacts(artifact_filter=ArtifactFilter(key=ArtifactFilterKey(
            any_=["line-summary"])))  # fmt: skip
        assert "| s1 | finished |" in art.data and "| s2 | finished |" in art.data
    with xr.open_dataset(out) as a, xr.open_dataset(direct) as b:
        assert list(a.parameter.values) == list(b.parameter.values)
        # the direct run may be another process's (BLAS reductions may round differently)
        np.testing.assert_allclose(a.estimate.values, b.estimate.values, rtol=0, atol=1e-9)
