"""Prefect flow ``identify-line``: every section of a line manifest as its own ``identify``
subflow run (``section-<name>``), concurrently up to a limit, skipped when its inputs match a
finished result; the line dataset and a summary artifact (sections, unidentified spans)."""

from __future__ import annotations

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows.identify import identify_flow
from flows.line_run import run_line

__all__ = ["identify_line_flow"]


def _subflow_runner(name: str, spec: dict, config: dict, out: str) -> dict:
    return identify_flow.with_options(flow_run_name=f"section-{name}")(
        spec=spec, config=config, out=out
    )


@flow(name="identify-line")
def identify_line_flow(
    manifest: str,
    out: str = "out/line.nc",
    max_concurrent: int = 1,
    forward_options: dict | None = None,
) -> dict:
    """Identify the sections of ``manifest`` (TOML, see :mod:`flows.line`) -> ``out``.

    max_concurrent : sections run at once. 1: one after the other in the flow's thread, so
        each section's batches and modal basis use the flow's MPI ranks; > 1: threads of this
        flow run, each section serial on rank 0 (on a cluster, give each section its own
        deployment run instead). forward_options : ``n_modes``, ``f_max``,
        ``element_size``, ``cache_dir`` for every section's forward model.
    """
    run = run_line(
        manifest, out, _subflow_runner, max_concurrent=max_concurrent,
        forward_options=forward_options,
    )  # fmt: skip
    create_markdown_artifact(
        markdown=run.summary, key="line-summary",
        description="sections (finished, skipped, failed) and the unidentified spans",
    )  # fmt: skip
    return {"status": run.status, "out": str(run.out), "wall_time": run.wall_time}
