"""Prefect flow ``identify-line``: every section of a line manifest as its own ``identify``
flow run (``section-<name>``), concurrently up to a limit, skipped when its inputs match a
finished result; the line dataset and a summary artifact (sections, unidentified spans).

A section's flow run is a subflow of the line's flow run (same process, same allocation), or,
with ``section_deployment``, a run of that deployment (``run_deployment``): each section then
runs where its work pool puts it, e.g. as its own Slurm job (a deployment on the Slurm pool),
and the line flow waits for it. The section results go through the shared file system.
"""

from __future__ import annotations

from prefect import flow
from prefect.artifacts import create_markdown_artifact

from flows.identify import identify_flow
from problem.line.run import IN_PROCESS_COMPUTE, run_line

__all__ = ["deployment_runner", "identify_line_flow"]


def _subflow_runner(name: str, spec: dict, config: dict, out: str) -> dict:
    with IN_PROCESS_COMPUTE:  # sections of one process compute one at a time (thread safety)
        return identify_flow.with_options(flow_run_name=f"section-{name}")(
            spec=spec, config=config, out=out
        )


def deployment_runner(deployment: str, job_variables: dict | None = None):
    """A section runner that runs each section as a flow run of ``deployment``
    (``"identify/<name>"``) and waits for it; a run that does not complete fails the section."""
    from prefect.deployments import run_deployment

    def runner(name: str, spec: dict, config: dict, out: str) -> dict:
        fr = run_deployment(
            deployment, parameters={"spec": spec, "config": config, "out": out},
            flow_run_name=f"section-{name}", timeout=None, poll_interval=2,
            job_variables=job_variables,
        )  # fmt: skip
        if not fr.state.is_completed():
            msg = (fr.state.message or "").strip().splitlines()
            raise RuntimeError(
                f"deployment run {fr.name} ({deployment}): {fr.state.type.value}"
                + (f": {msg[0]}" if msg else "")
            )
        return {"flow_run_id": str(fr.id), "deployment": deployment}

    return runner


@flow(name="identify-line")
def identify_line_flow(
    manifest: str,
    out: str = "out/line.nc",
    max_concurrent: int = 1,
    forward_options: dict | None = None,
    section_deployment: str | None = None,
    section_job_variables: dict | None = None,
) -> dict:
    """Identify the sections of ``manifest`` (TOML, see :mod:`problem.line.manifest`) -> ``out``.

    max_concurrent : sections run at once. 1: one after the other in the flow's thread, so
        each section's batches and modal basis use the flow's MPI ranks; > 1: threads of this
        flow run, each section serial on rank 0 (on a cluster, give each section its own
        deployment run instead: in one process the sections' computations take turns, as
        PETSc and SLEPc are not thread-safe). forward_options : ``n_modes``, ``f_max``,
        ``element_size``, ``cache_dir`` for every section's forward model.
    section_deployment : ``"identify/<deployment>"``: run each section as a run of this
        deployment (e.g. on the Slurm pool: one job per section) instead of a subflow;
        ``section_job_variables`` go with every such run (e.g. ``{"ntasks": 8}``).
    """
    runner = _subflow_runner
    if section_deployment is not None:
        runner = deployment_runner(section_deployment, section_job_variables)
    run = run_line(
        manifest, out, runner, max_concurrent=max_concurrent, forward_options=forward_options
    )
    create_markdown_artifact(
        markdown=run.summary, key="line-summary",
        description="sections (finished, skipped, failed) and the unidentified spans",
    )  # fmt: skip
    return {"status": run.status, "out": str(run.out), "wall_time": run.wall_time}
