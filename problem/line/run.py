"""A line of many tensioning sections: each section identified on its own, the results tiled.

:func:`run_line` is the orchestration, without Prefect (``catenary line`` runs it directly):
sections run concurrently up to a limit through a *section runner*; a section whose inputs
(case, records, survey, algorithm, config: :func:`problem.line.inputs.section_inputs_hash`)
match a finished result is skipped, not merely one whose output exists; one section's failure
does not stop the others and is reported. :func:`flows.identify_line.identify_line_flow` is the
Prefect flow on top: each section is its own subflow run of ``identify`` (``section-<name>``).
The result is one line dataset (``line.nc``) with a ``parameter`` dimension over all sections,
and a summary (tiling: which spans stay unidentified and why).
"""

from __future__ import annotations

import contextvars
import json
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from common.errors import UserError
from inverse.io import write_dataset_atomic
from problem.evaluator_ranks import evaluator_ranks
from problem.line.dataset import line_dataset, section_result_from_dataset
from problem.line.inputs import section_inputs_hash
from problem.line.manifest import LineManifest, SectionSpec, parse_line_manifest, section_config
from problem.line.tiling import (
    SectionSpans,
    identified_spans,
    section_span_offsets,
    tile_line,
    tiling_table,
)
from problem.spec import ForwardSpec, IdentificationSpec, Observation, default_cache_dir

__all__ = ["LineRun", "direct_runner", "run_line", "section_problem_spec"]

DONE_MARK = "section.done.json"


def section_problem_spec(section: SectionSpec, forward_options: dict | None = None) -> dict:
    """The IdentificationSpec dict of a manifest section (forward options for every section:
    ``n_modes``/``f_max``/``element_size``/``cache_dir``). A survey is an observation of GN
    only (the BO schedules fit the force)."""
    opts = {"cache_dir": default_cache_dir(), **(forward_options or {})}
    case = str(section.case_path) if section.case_path is not None else section.case
    if section.survey is not None and section.algorithm != "GN":
        raise UserError(
            f"section {section.name!r}: survey: only algorithm GN uses a survey, not "
            f'{section.algorithm} (drop the survey or set algorithm = "GN")'
        )
    obs = [Observation("force", str(r)) for r in section.records]
    if section.survey is not None:
        obs.append(Observation("survey", str(section.survey)))
    return IdentificationSpec(ForwardSpec(case, **opts), tuple(obs), section.algorithm).to_dict()


def _done(folder: Path) -> dict | None:
    try:
        return json.loads((folder / DONE_MARK).read_text())
    except (OSError, ValueError):
        return None


def _write_done(folder: Path, record: dict) -> None:
    tmp = folder / f".{DONE_MARK}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(record, sort_keys=True))
    os.replace(tmp, folder / DONE_MARK)


SectionRunner = Callable[[str, dict, dict, str], dict]
"""``runner(name, spec, config, out) -> summary``: identify one section, write ``out``."""


@dataclass
class LineRun:
    """What a line run did: per section 'finished', 'skipped' or 'failed: ...', the line
    dataset's path, and the tiling summary (markdown)."""

    status: dict[str, str]
    out: Path
    summary: str
    wall_time: float


def run_line(
    manifest: str | Path | LineManifest,
    out: str | Path,
    runner: SectionRunner,
    *,
    max_concurrent: int = 1,
    forward_options: dict | None = None,
) -> LineRun:
    """Identify every section of ``manifest`` (skipping those already done with the same
    inputs) and write the line dataset to ``out``; section results go to
    ``<out stem>.sections/<name>/identify.nc``."""
    t0 = time.perf_counter()
    line = manifest if isinstance(manifest, LineManifest) else parse_line_manifest(manifest)
    out = Path(out)
    root = out.with_name(f"{out.stem}.sections")
    if max_concurrent < 1:
        raise UserError(f"--max-concurrent: must be >= 1, got {max_concurrent}")
    status: dict[str, str] = {}
    todo = []
    for s in line.sections:
        folder = root / s.name
        done = _done(folder)
        if done is not None and done.get("inputs_hash") == section_inputs_hash(s):
            status[s.name] = "skipped"
        else:
            todo.append(s)

    def one(s: SectionSpec) -> tuple[str, str]:
        folder = root / s.name
        folder.mkdir(parents=True, exist_ok=True)
        try:
            h = section_inputs_hash(s)
            spec = section_problem_spec(s, forward_options)
            summary = runner(s.name, spec, section_config(s), str(folder / "identify.nc"))
            _write_done(folder, {"inputs_hash": h, "summary": _jsonable(summary)})
            return s.name, "finished"
        except Exception as e:  # noqa: BLE001 - a section's failure is reported, not raised
            return s.name, f"failed: {type(e).__name__}: {e}".splitlines()[0]

    if max_concurrent == 1:  # in this thread: the sections use the bound MPI ranks
        status.update(one(s) for s in todo)
    else:  # threads see the caller's context (a Prefect flow run) but not the MPI ranks
        # (problem.evaluator_ranks): concurrent sections must not share them; each runs serially

        def unbound(s: SectionSpec) -> tuple[str, str]:
            with evaluator_ranks(None):
                return one(s)

        with ThreadPoolExecutor(max_workers=max_concurrent) as pool:
            futures = [pool.submit(contextvars.copy_context().run, unbound, s) for s in todo]
            status.update(f.result() for f in futures)
    ds, summary = _assemble(line, root, status)
    write_dataset_atomic(ds, out)
    return LineRun(status, out, summary, time.perf_counter() - t0)


def _jsonable(d: dict) -> dict:
    return json.loads(json.dumps(d, default=str))


def _assemble(line: LineManifest, root: Path, status: dict[str, str]):
    import xarray as xr

    from fem.case import load_case

    results, failures, spans = [], {}, []
    for s in line.sections:
        case = load_case(str(s.case_path) if s.case_path is not None else s.case)
        ident: tuple[int, ...] = ()
        st = status[s.name]
        path = root / s.name / "identify.nc"
        if st.startswith("failed"):
            failures[s.name] = st[len("failed: ") :]
        else:
            done = _done(root / s.name) or {}
            with xr.open_dataset(path) as ds:
                r = section_result_from_dataset(ds, s.name, done.get("inputs_hash", ""))
            results.append(r)
            ident = identified_spans(r.names)
        anchors = tuple(k for k, sp in enumerate(case.spans, start=1) if not sp.dropper_x)
        spans.append(SectionSpans(s.name, case.n_spans, ident, anchors or None))
    offsets = section_span_offsets(spans, line.overlap_spans)
    tiling = tile_line(spans, line.overlap_spans)
    ds = line_dataset(results, offsets, failures)
    ds.attrs.update(
        Conventions="CF-1.8", catenary_kind="line", title=f"identified line {line.name}",
        manifest=str(line.source), overlap_spans=line.overlap_spans,
    )  # fmt: skip
    rows = "\n".join(f"| {n} | {status[n]} |" for n in (s.name for s in line.sections))
    summary = (
        f"## Line {line.name}\n\n| section | status |\n|---|---|\n{rows}\n\n"
        + tiling_table(tiling)
        + "\n"
    )
    return ds, summary


# PETSc, SLEPc and the numba kernels' caches are not thread-safe: sections computed in this
# process (the direct and the subflow runners) take this lock, so threads of one process
# overlap only in waiting and bookkeeping; concurrency comes from processes or jobs
# (section deployments). A segmentation fault of two concurrent in-process sections was seen.
IN_PROCESS_COMPUTE = threading.Lock()


def direct_runner(name: str, spec: dict, config: dict, out: str) -> dict:
    """Identify one section in this process (no Prefect): the ``catenary line`` runner."""
    with IN_PROCESS_COMPUTE:
        return _direct_section(spec, config, out)


def _direct_section(spec: dict, config: dict, out: str) -> dict:
    from inverse.evaluator import SerialEvaluator
    from problem.identification import build_problem, identify_problem

    if IdentificationSpec.from_dict(spec).algorithm == "GN":
        from problem.gn import build_gn, run_gn

        gn = build_gn(spec)
        res = run_gn(gn, SerialEvaluator(gn.forward_factory.build()), config, out)
        return {"chi2_per_nu": [float(v) for v in res.fit.chi2_per_nu], **res.counts.to_dict()}
    problem = build_problem(spec)
    res = identify_problem(problem, SerialEvaluator(problem.forward_factory.build()), config, out)
    return {"best_error": res.best_error, "n_evaluations": res.n_evaluations}
