"""Prefect flow: identify the geometry parameters span by span (rank 0 only imports this).

``identify_flow`` takes an :class:`~problem.spec.IdentificationSpec` (its dict form: the
finite-element forward, the force record, the algorithm). Its task runs, as a Prefect user sees
them:

- ``modal-basis``: the case's modal basis (cached by fingerprint), with an artifact (modes,
  highest frequency, wall time, cache hit or not);
- ``prepare-identification``: the problem (layout, reference on the forward grid), the checks of
  the reference, the algorithm and the config;
- one task run per work unit of the schedule: ``span-08``, ``span-09``, ... (A3-A5: a span
  window), ``pass-1-mast-08``, ``pass-1-span-08``, ... (A1/A2: per pass, mast and span), each
  with its ErrorFc before and after, evaluations, simulations, wall time and the parameters it
  changed, as its result and a markdown artifact. A unit that fails is retried; the retry
  starts from the unit's initial state and replays the journal, so it ends at the same answer.

With ``algorithm = "GN"`` the task runs are ``prepare-gauss-newton``, one per Gauss-Newton
window (``window-03``, ``window-03-04``, ...; ``static-window-03`` when a survey is fitted
first) and ``joint-posterior`` (see :mod:`flows.identify_gn`).

Every BO batch of a unit still goes across the MPI ranks bound by the entry point
(:func:`problem.evaluator_ranks.evaluator_ranks`). The flow's artifact is the Figure 8 table (global
ErrorFc after each unit) with the paths of the result files. Runs without a server (Prefect's
ephemeral mode) or as a deployment.
"""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

from common.errors import UserError
from inverse.bo.identify import IdentifyConfig, UnitRecord
from inverse.bo.schedules import build_schedule
from problem.evaluator_ranks import current_ranks, make_evaluator, run_collective
from problem.identification import Problem, build_problem, identify_problem
from problem.progress import CountingEvaluator, Progress, progress_path, schedule_sizes
from problem.spec import IdentificationSpec

__all__ = ["identify_flow", "modal_basis", "prepare"]

UNIT_RETRIES = 2


def _slug(name: str) -> str:
    return name.replace(" ", "-").replace(".", "-").lower()


@task(name="modal-basis", task_run_name="modal-basis", cache_policy=NO_CACHE, persist_result=False)
def modal_basis(spec: dict) -> dict:
    """The forward's modal basis: solved once per fingerprint and cached (see fem.modal_basis),
    collectively on the flow's MPI ranks under ``flows.run_mpi`` (the SLEPc spectrum slices
    spread over them), else in this process."""
    forward = IdentificationSpec.from_dict(spec).forward.to_dict()
    info = run_collective("problem.basis:collective_basis", {"forward": forward})
    rows = "\n".join(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
                     for k, v in info.items())  # fmt: skip
    create_markdown_artifact(
        markdown=f"## Modal basis\n\n| quantity | value |\n|---|---|\n{rows}\n",
        key="modal-basis",
        description="modes, highest frequency (Hz), wall time (s), cache hit or solve, ranks",
    )
    get_run_logger().info(
        "modal basis of %s: %d modes up to %.1f Hz (%s on %d rank(s), %.1f s)",
        info["case"], info["modes"], info["highest_frequency_hz"], info["source"], info["ranks"],
        info["wall_time_s"],
    )  # fmt: skip
    return info


@task(
    name="prepare-identification",
    task_run_name="prepare-identification",
    cache_policy=NO_CACHE,
    persist_result=False,
)
def prepare(spec: dict, config: dict | None) -> Problem:
    """Build the problem (layout, reference on the forward grid) and check the inputs."""
    prob = build_problem(spec)
    cfg = IdentifyConfig.from_dict(config)
    sched = build_schedule(prob.layout, prob.spec.algorithm, cfg.schedule)
    one, most = schedule_sizes(sched)
    get_run_logger().info(
        "problem %s: %d parameters, %d samples, sector %.1f..%.1f m; %s: %d subproblems "
        "per pass (<= %d)",
        prob.layout.case_name, len(prob.layout), prob.reference.x.size, *prob.reference.sector,
        sched.algorithm, one, most,
    )  # fmt: skip
    return prob


def _unit_markdown(r: UnitRecord) -> str:
    changed = ", ".join(r.changed) if r.changed else "none"
    return (
        f"## {r.name}\n\n| quantity | value |\n|---|---|\n"
        f"| global ErrorFc before (N) | {r.error_before:.4g} |\n"
        f"| global ErrorFc after (N) | {r.error_after:.4g} |\n"
        f"| subproblems | {r.n_subproblems} |\n| evaluations | {r.n_evaluations} |\n"
        f"| simulated | {r.n_simulated} |\n| wall time (s) | {r.wall_time:.1f} |\n"
        f"| stop | {r.stop_reason} |\n\nparameters changed: {changed}\n"
    )


def prefect_unit_runner(name, attempt) -> UnitRecord:
    """Run a work unit as the Prefect task run ``name`` (retried on failure) with an artifact."""

    def body() -> dict:
        record = attempt()
        create_markdown_artifact(
            markdown=_unit_markdown(record), key=_slug(name),
            description=f"work unit {name}: ErrorFc (N), evaluations, wall time (s)",
        )  # fmt: skip
        return record.to_dict()

    unit_task = task(
        body, name=name, task_run_name=name, retries=UNIT_RETRIES, retry_delay_seconds=1,
        cache_policy=NO_CACHE, persist_result=False,
    )  # fmt: skip
    d = unit_task()
    return UnitRecord(**{**d, "changed": tuple(d["changed"])})


def _figure8(res, out: str) -> str:
    rows = [f"| initial | {res.initial_error:.4g} | | |"]
    rows += [f"| {u.name} | {u.error_after:.4g} | {u.n_evaluations} | {u.wall_time:.1f} |"
             for u in res.units]  # fmt: skip
    png = Path(out).with_suffix(".png")
    return (
        f"## Identification ({res.algorithm})\n\nGlobal ErrorFc after each work unit "
        "(the paper's Figure 8).\n\n| unit | ErrorFc (N) | evaluations | wall (s) |\n"
        "|---|---|---|---|\n" + "\n".join(rows) + f"\n\nstop: {res.stop_reason}; result "
        f"`{Path(out).resolve()}`; figure: `catenary plot {out} --out {png}`\n"
    )


def run_identification(
    prob: Problem,
    config: dict | None,
    out: str,
    batch_timeout: float | None = None,
    max_evaluations: int | None = None,
) -> dict:
    """Run the identification of ``prob`` with one task run per work unit; returns a
    JSON-able summary (N, m, s)."""
    logger = get_run_logger()
    cfg = IdentifyConfig.from_dict(config)
    one, most = schedule_sizes(build_schedule(prob.layout, prob.spec.algorithm, cfg.schedule))
    ev = CountingEvaluator(make_evaluator(prob.forward_factory, batch_timeout))
    progress = Progress(one, logger.info, most, store=progress_path(out))
    t0 = time.perf_counter()
    res = identify_problem(
        prob, ev, config, out, max_evaluations=max_evaluations, on_subproblem=progress,
        unit_runner=prefect_unit_runner,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    summary = {
        "store_path": str(Path(out).resolve()),
        "progress_path": str(progress_path(out).resolve()),
        "algorithm": res.algorithm,
        "stop_reason": res.stop_reason,
        "initial_error": float(res.initial_error),
        "best_error": float(res.best_error),
        "n_subproblems": len(res.subproblems),
        "n_units": len(res.units),
        "n_evaluations": int(res.n_evaluations),
        "n_simulated": int(res.n_simulated),
        "n_replayed": int(res.n_replayed),
        "n_workers": int(ev.n_workers),
        "time_ask_tell": float(res.time_ask_tell),
        "time_simulation": float(res.time_simulation),
        "wall_time": wall,
        "best_theta": [float(v) for v in res.best_theta],
    }
    if res.max_abs_error_m is not None:
        summary["max_abs_error_theta"] = res.max_abs_error_m
    create_markdown_artifact(
        markdown=_figure8(res, out), key="identification-summary",
        description="global ErrorFc (N) after each work unit, and the result files",
    )  # fmt: skip
    logger.info(
        "done: ErrorFc %.4g -> %.4g N in %d evaluations (%d simulated, %d replayed) on %d "
        "worker(s), %.1f s; result %s",
        res.initial_error, res.best_error, res.n_evaluations, res.n_simulated, res.n_replayed,
        ev.n_workers, wall, summary["store_path"],
    )  # fmt: skip
    return summary


@flow(name="identify", log_prints=False)
def identify_flow(
    spec: dict,
    config: dict | None = None,
    out: str = "out/identify.nc",
    batch_timeout: float | None = None,
    max_evaluations: int | None = None,
    gn_options: dict | None = None,
) -> dict:
    """Identify the parameters of the problem ``spec`` (an IdentificationSpec dict).

    Parameters
    ----------
    spec : ``{"forward": {"case": ..., ...}, "observations": [{"kind": "force", "path": ...}],
        "algorithm": "A4", "spans": null}`` (:class:`problem.spec.IdentificationSpec`).
    config : :class:`inverse.bo.identify.IdentifyConfig` dict form.
    out : result netCDF (the resume journal is written beside it).
    batch_timeout : s a BO batch may take on the MPI ranks before it fails (None = no limit).
    max_evaluations : stop cleanly after this many evaluations (replayed ones included; BO).
    gn_options : GN only: ``force_std`` (N, raw force noise of records that do not say),
        ``survey_std`` (m, default std of survey points) and ``bias`` (the linearised bias of
        every uncalibrated global parameter, :mod:`problem.global_bias`).
    """
    if batch_timeout is not None and not batch_timeout > 0:
        raise UserError(f"identify_flow: batch_timeout: must be > 0 s or null, got {batch_timeout}")
    algorithm = str(IdentificationSpec.from_dict(spec).algorithm)
    if algorithm != "GN" and gn_options:
        raise UserError(f"identify_flow: gn_options: only for algorithm GN, not {algorithm}")
    modal_basis(spec)
    if algorithm == "GN":
        if max_evaluations is not None:
            raise UserError("identify_flow: max_evaluations: not for GN (set gn.max_iterations)")
        from flows.identify_gn import run_gn_identification

        summary = run_gn_identification(spec, config, out, batch_timeout, gn_options)
    else:
        prob = prepare(spec, config)
        summary = run_identification(prob, config, out, batch_timeout, max_evaluations)
    ranks = current_ranks()
    summary["n_ranks"] = 1 if ranks is None else ranks.size
    return summary
