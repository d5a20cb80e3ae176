"""The Gauss-Newton identification as Prefect task runs (rank 0 only imports this).

:func:`run_gn_identification` (called by :func:`flows.identify.identify_flow` for algorithm
``GN``) runs ``prepare-gauss-newton`` (the problem: records, survey, parameters), then
:func:`problem.gn.run_gn` with a step hook that makes each step of
:func:`inverse.gn.plan.gn_steps` a task run: ``static-window-03`` (surveys fitted first),
``window-03``, ``window-03-04``, ... and ``joint-posterior`` (one Jacobian over all parameters
after several windows). Each window task returns, and shows in a markdown artifact, chi2/nu
and the residual RMS per block before and after, simulations (full, restarted, static solves,
replayed), wall time and the parameters it changed. A failed window task is retried and
replays its window journal (the journals of ``catenary identify --algorithm GN``: a flow run
and a direct run continue each other). Jacobian batches go across the flow's MPI ranks.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from prefect import get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

from inverse.gn.plan import GNStep
from problem.evaluator_ranks import make_evaluator
from problem.gn import GNSetup, build_gn, run_gn

__all__ = ["prepare_gn", "run_gn_identification", "step_markdown"]

STEP_RETRIES = 2


@task(
    name="prepare-gauss-newton",
    task_run_name="prepare-gauss-newton",
    cache_policy=NO_CACHE,
    persist_result=False,
)
def prepare_gn(spec: dict, gn_options: dict | None = None) -> GNSetup:
    """The GN problem of ``spec`` (``gn_options``: ``force_std`` N, ``survey_std`` m,
    ``bias``)."""
    gn = build_gn(spec, **(gn_options or {}))
    obs = gn.problem.observations
    get_run_logger().info(
        "Gauss-Newton on %s: %d parameters, %d data points in %d blocks (%s), %d nuisances",
        gn.layout.case_name, len(gn.layout), obs.n_data, len(obs.blocks),
        ", ".join(b.name for b in obs.blocks), obs.n_nuisance,
    )  # fmt: skip
    return gn


def step_markdown(r: dict) -> str:
    """The markdown table of a step record (:meth:`inverse.gn.run.GNRun.run_step`)."""
    rows = [
        f"| {name} | {b:.4g} | {a:.4g} | {rb:.4g} | {ra:.4g} |"
        for name, b, a, rb, ra in zip(
            r["block_names"],
            r["before"]["block_chi2_per_nu"],
            r["after"]["block_chi2_per_nu"],
            r["before"]["block_residual_rms"],
            r["after"]["block_residual_rms"],
            strict=True,
        )  # fmt: skip
    ]
    c = r["counts"]
    changed = ", ".join(r["changed"]) if r["changed"] else "none"
    return (
        f"## {r['name']} (spans {r['spans'][0]}..{r['spans'][-1]}, {r['stage']})\n\n"
        "| block | chi2/nu before | chi2/nu after | RMS before | RMS after |\n"
        "|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
        f"total chi2/nu {r['before']['chi2_per_nu']:.4g} -> {r['after']['chi2_per_nu']:.4g} "
        "(nu of the window's fit; RMS in the block's units: N, m)\n\n"
        "| quantity | value |\n|---|---|\n"
        f"| full runs | {c['full_runs']} |\n| restarted runs | {c['restarted_runs']} |\n"
        f"| static solves | {c['static_solves']} |\n| replayed | {c['replayed']} |\n"
        f"| wall time (s) | {r['wall_time']:.1f} |\n| stop | {r['stop_reason']} |\n"
        f"| largest change (mm) | {1e3 * r['max_change_m']:.3g} |\n\n"
        f"parameters changed ({len(r['changed'])}): {changed}\n"
    )


def _slug(name: str) -> str:
    return name.replace(" ", "-").replace(".", "-").lower()


def _step_task(step: GNStep, attempt) -> dict:
    """Run a step as a task run (retried: each attempt replays the step's journal)."""

    def body() -> dict:
        record = attempt()
        create_markdown_artifact(
            markdown=step_markdown(record), key=_slug(step.task_name),
            description=f"{step.task_name}: chi2/nu and residual RMS before/after, simulations",
        )  # fmt: skip
        return record

    return task(
        body, name=step.task_name, task_run_name=step.task_name, retries=STEP_RETRIES,
        retry_delay_seconds=1, cache_policy=NO_CACHE, persist_result=False,
    )()  # fmt: skip


def _summary_markdown(gn: GNSetup, records: list[dict], result, out: str) -> str:
    rows = [
        f"| {r['name']} | {r['before']['chi2_per_nu']:.4g} | {r['after']['chi2_per_nu']:.4g} | "
        f"{r['counts']['simulations']} | {r['counts']['static_solves']} | {r['wall_time']:.1f} |"
        for r in records
    ]
    n = len(gn.layout)
    std = result.std[:n]
    fit = "\n".join(
        f"| {b} | {c:.4g} | {rms:.4g} |"
        for b, c, rms in zip(
            result.block_names, result.fit.chi2_per_nu, result.fit.rms, strict=True
        )  # fmt: skip
    )
    return (
        "## Identification (GN)\n\n| step | chi2/nu before | chi2/nu after | simulations | "
        "static solves | wall (s) |\n|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
        "| block | chi2/nu | RMS |\n|---|---|---|\n" + fit + "\n\n"
        f"{n} parameters, posterior std {1e3 * std.min():.3g}..{1e3 * std.max():.3g} mm "
        f"(median {1e3 * float(np.median(std)):.3g} mm); result `{Path(out).resolve()}`; "
        f"figure: `catenary plot {out} --out {Path(out).with_suffix('.png')}`\n"
    )


def run_gn_identification(
    spec: dict,
    config: dict | None,
    out: str,
    batch_timeout: float | None = None,
    gn_options: dict | None = None,
) -> dict:
    """Prepare, run every GN step as its own task run, write ``out``; JSON-able summary."""
    logger = get_run_logger()
    t0 = time.perf_counter()
    gn = prepare_gn(spec, gn_options)
    ev = make_evaluator(gn.forward_factory, batch_timeout)
    records = []

    def step_runner(step: GNStep, attempt) -> dict:
        r = _step_task(step, attempt)
        records.append(r)
        logger.info(
            "%s: chi2/nu %.4g -> %.4g, %d simulations, %d static solves, %.1f s",
            r["name"], r["before"]["chi2_per_nu"], r["after"]["chi2_per_nu"],
            r["counts"]["simulations"], r["counts"]["static_solves"], r["wall_time"],
        )  # fmt: skip
        return r

    result = run_gn(gn, ev, config, out, step_runner)
    n = len(gn.layout)
    counts = result.counts.to_dict()
    summary = {
        "store_path": str(Path(out).resolve()),
        "algorithm": "GN",
        "stop_reason": result.stop_reason,
        "steps": [r["name"] for r in records],
        "n_units": len(records),
        "chi2_per_nu": [float(v) for v in result.fit.chi2_per_nu],
        "block_names": list(result.block_names),
        # evaluations = time simulations + static solves; computed = not replayed from journals
        "n_evaluations": counts["simulations"] + counts["static_solves"],
        "n_computed": counts["simulations"] + counts["static_solves"] - counts["replayed"],
        "n_replayed": counts["replayed"],
        "counts": counts,
        "n_workers": int(ev.n_workers),
        "wall_time": time.perf_counter() - t0,
        "best_theta": [float(v) for v in result.theta],
        "posterior_std": [float(v) for v in result.std[:n]],
    }
    create_markdown_artifact(
        markdown=_summary_markdown(gn, records, result, out), key="identification-summary",
        description="chi2/nu per GN step and block, posterior std, the result file",
    )  # fmt: skip
    logger.info(
        "done: chi2/nu %s in %d simulations (%d replayed) on %d worker(s), %.1f s; result %s",
        ", ".join(f"{v:.3g}" for v in summary["chi2_per_nu"]), counts["simulations"],
        counts["replayed"], ev.n_workers, summary["wall_time"], summary["store_path"],
    )  # fmt: skip
    return summary
