"""Pure pieces of the ``identify-line`` flow: the line manifest, input hashes, tiling, the dataset.

A line is a list of consecutive tensioning sections, each identified on its own (its own case,
force records, optional survey, algorithm and config). This module has no Prefect:

- :func:`parse_line_manifest` reads the TOML manifest (``[line]`` and ``[[section]]`` tables);
- :func:`section_inputs_hash` fingerprints what a section's result depends on (file contents);
- :func:`tile_line` places the sections along the line and says which spans stay unidentified
  and why (anchor spans, overlaps, outside every identified sector);
- :func:`line_dataset` assembles per-section parameter results into one ``xarray.Dataset``.

Manifest (paths relative to the manifest's folder)::

    [line]
    name = "demo line"       # optional (default: the manifest's file name)
    overlap_spans = 3        # optional: spans shared by consecutive sections (default 0)

    [[section]]
    name = "s01"                           # unique; letters, digits, '_', '-', '.'
    case = "ca220-small"                   # built-in case name, or a case TOML file
    records = ["s01-192kmh.nc"]            # one or more force records (netCDF)
    survey = "s01-survey.nc"               # optional height survey
    algorithm = "A4"                       # A1..A5 or GN
    config = "a4.toml"                     # optional: TOML/JSON file, or an inline table
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.errors import UserError

__all__ = [
    "ALGORITHMS",
    "LineManifest",
    "LineManifestError",
    "LineSpan",
    "SectionResult",
    "SectionSpec",
    "SectionSpans",
    "identified_spans",
    "line_dataset",
    "parse_line_manifest",
    "section_inputs_hash",
    "section_result_from_dataset",
    "section_span_offsets",
    "sections_to_run",
    "tile_line",
    "tiling_table",
    "unidentified_spans",
]

ALGORITHMS = ("A1", "A2", "A3", "A4", "A5", "GN")
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
_SECTION_KEYS = ("name", "case", "records", "survey", "algorithm", "config")
_LINE_KEYS = ("name", "overlap_spans")


class LineManifestError(UserError):
    """An invalid line manifest: the message names the file, the section and the key."""

    def __init__(self, file: str, where: str, key: str, problem: str):
        self.file, self.where, self.key, self.problem = file, where, key, problem
        super().__init__(f"{file}: {where}: {key}: {problem}")


# --------------------------------------------------------------------------------------------
# Manifest
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SectionSpec:
    """One section of a line manifest; paths are absolute.

    ``case`` is a built-in case name when ``case_path`` is None. ``config`` is the inline table
    (``config_path`` None) or the path of a config file (``config_path`` set, ``config`` empty).
    """

    name: str
    case: str
    case_path: Path | None
    records: tuple[Path, ...]
    survey: Path | None
    algorithm: str
    config_path: Path | None = None
    config: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class LineManifest:
    """A parsed line manifest: the sections in line order."""

    name: str
    source: Path
    overlap_spans: int
    sections: tuple[SectionSpec, ...]


def parse_line_manifest(
    path: str | Path, builtin_cases: Sequence[str] | None = None, check_files: bool = True
) -> LineManifest:
    """Read and validate a line manifest (TOML).

    Parameters
    ----------
    path
        The manifest file.
    builtin_cases
        Case names that need no file (default: ``fem.case.builtin_case_names()``).
    check_files
        Require the case, record, survey and config files to exist.

    Raises
    ------
    LineManifestError
        Naming the file, the section (``section 2 ('s02')``) and the key.
    """
    path = Path(path)
    file = str(path)
    if builtin_cases is None:
        from fem.case import builtin_case_names

        builtin_cases = builtin_case_names()
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise LineManifestError(file, "file", "path", "no such manifest file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise LineManifestError(file, "file", "path", f"cannot be read ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise LineManifestError(file, "file", "syntax", f"not valid TOML ({e})") from None
    base = path.resolve().parent
    unknown = sorted(set(doc) - {"line", "section"})
    if unknown:
        raise LineManifestError(
            file, "top level", unknown[0], "unknown table; allowed: [line], [[section]]"
        )
    line = doc.get("line", {})
    if not isinstance(line, dict):
        raise LineManifestError(file, "[line]", "line", "must be a table")
    _known(file, "[line]", line, _LINE_KEYS)
    name = line.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise LineManifestError(file, "[line]", "name", "must be a non-empty string")
    overlap = line.get("overlap_spans", 0)
    if not isinstance(overlap, int) or isinstance(overlap, bool) or not 0 <= overlap <= 10:
        raise LineManifestError(
            file, "[line]", "overlap_spans", f"must be an integer in 0..10, got {overlap!r}"
        )
    tables = doc.get("section")
    if not isinstance(tables, list) or not tables:
        raise LineManifestError(file, "top level", "section", "at least one [[section]] needed")
    sections: list[SectionSpec] = []
    seen: set[str] = set()
    for i, tab in enumerate(tables, start=1):
        spec = _section(file, base, i, tab, builtin_cases, check_files)
        if spec.name in seen:
            where = f"section {i} ({spec.name!r})"
            raise LineManifestError(file, where, "name", "used by an earlier section")
        seen.add(spec.name)
        sections.append(spec)
    return LineManifest(name, path.resolve(), overlap, tuple(sections))


def _known(file: str, where: str, tab: dict, allowed: Sequence[str]) -> None:
    for key in tab:
        if key not in allowed:
            raise LineManifestError(file, where, key, f"unknown key; allowed: {', '.join(allowed)}")


def _section(
    file: str, base: Path, i: int, tab: Any, builtin: Sequence[str], check: bool
) -> SectionSpec:
    where = f"section {i}"
    if not isinstance(tab, dict):
        raise LineManifestError(file, where, "section", "must be a table")
    name = tab.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise LineManifestError(
            file, where, "name", f"required: letters, digits, '_', '-', '.'; got {name!r}"
        )
    where = f"section {i} ({name!r})"
    _known(file, where, tab, _SECTION_KEYS)

    def fail(key: str, problem: str) -> LineManifestError:
        return LineManifestError(file, where, key, problem)

    def file_path(key: str, value: Any) -> Path:
        if not isinstance(value, str) or not value:
            raise fail(key, f"must be a file path, got {value!r}")
        p = (base / value).resolve()
        if check and not p.is_file():
            raise fail(key, f"no such file: {p}")
        return p

    case = tab.get("case")
    if not isinstance(case, str) or not case:
        raise fail("case", f"required: a built-in case ({', '.join(builtin)}) or a case file")
    case_path = None if case in builtin else file_path("case", case)
    records = tab.get("records")
    if isinstance(records, str):
        records = [records]
    if not isinstance(records, list) or not records:
        raise fail("records", "required: one force record path or a list of them")
    rec = tuple(file_path("records", r) for r in records)
    survey = None if "survey" not in tab else file_path("survey", tab["survey"])
    algorithm = tab.get("algorithm")
    if algorithm not in ALGORITHMS:
        raise fail("algorithm", f"required, one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    config = tab.get("config", {})
    if isinstance(config, dict):
        return SectionSpec(name, case, case_path, rec, survey, algorithm, None, config)
    cfg_path = file_path("config", config)
    if cfg_path.suffix not in (".toml", ".json"):
        raise fail("config", f"must be an inline table or a .toml/.json file, got {config!r}")
    return SectionSpec(name, case, case_path, rec, survey, algorithm, cfg_path, {})


def section_config(spec: SectionSpec) -> dict[str, Any]:
    """The section's identification config as a dict (the inline table, or the file read)."""
    if spec.config_path is None:
        return dict(spec.config)
    text = spec.config_path.read_text()
    return json.loads(text) if spec.config_path.suffix == ".json" else tomllib.loads(text)


# --------------------------------------------------------------------------------------------
# Input hash
# --------------------------------------------------------------------------------------------


def section_inputs_hash(section: SectionSpec) -> str:
    """sha256 (hex) of what a section's result depends on: contents, not paths.

    The case (file bytes, or the built-in case's bytes), every force record in order, the survey,
    the algorithm and the config (file bytes, or the inline table as canonical JSON). Renaming or
    moving a file keeps the hash; editing one byte changes it.
    """
    h = hashlib.sha256()

    def chunk(label: str, data: bytes) -> None:
        h.update(f"{label}:{len(data)}:".encode())
        h.update(data)

    if section.case_path is None:
        from importlib import resources

        chunk("case", resources.files("fem.cases").joinpath(f"{section.case}.toml").read_bytes())
    else:
        chunk("case", section.case_path.read_bytes())
    for r in section.records:
        chunk("record", r.read_bytes())
    chunk("survey", b"" if section.survey is None else section.survey.read_bytes())
    chunk("algorithm", section.algorithm.encode())
    if section.config_path is None:
        chunk("config", json.dumps(dict(section.config), sort_keys=True).encode())
    else:
        chunk("config", section.config_path.read_bytes())
    return h.hexdigest()


def sections_to_run(
    sections: Sequence[SectionSpec], finished: Mapping[str, str]
) -> tuple[list[SectionSpec], list[SectionSpec]]:
    """Split ``sections`` into (to run, to skip) for a rerun of a line.

    ``finished`` maps a section name to the inputs hash stored with its finished result (e.g.
    the result file's ``inputs_hash`` attribute). A section is skipped only when that hash equals
    :func:`section_inputs_hash` of its current inputs, not merely because a result exists.
    """
    run, skip = [], []
    for s in sections:
        (skip if finished.get(s.name) == section_inputs_hash(s) else run).append(s)
    return run, skip


# --------------------------------------------------------------------------------------------
# Tiling
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SectionSpans:
    """A section's spans: ``n_spans`` in all, ``identified`` (1-based section span numbers).

    ``anchor`` are the spans where the wires are anchored (no droppers); default the first and
    the last span.
    """

    name: str
    n_spans: int
    identified: tuple[int, ...]
    anchor: tuple[int, ...] | None = None

    def anchors(self) -> tuple[int, ...]:
        return (1, self.n_spans) if self.anchor is None else self.anchor


@dataclass(frozen=True)
class LineSpan:
    """One span of the line (``line_span``, 1-based) and what covers it.

    ``sections`` are the (section, section span) pairs that contain it (two in an overlap);
    ``identified_by`` the sections that identify it; ``reason`` why it is not identified (empty
    when one section identifies it; a note when two do).
    """

    line_span: int
    sections: tuple[tuple[str, int], ...]
    identified_by: tuple[str, ...]
    reason: str

    @property
    def identified(self) -> bool:
        return bool(self.identified_by)


ANCHOR = "anchor span (wires anchored, no droppers)"
OVERLAP = "overlap span outside both sections' identified sectors"
OUTSIDE = "outside the identified sector of {section} (spans {first}-{last})"
DOUBLE = "identified by both sections of an overlap: {sections}"


def identified_spans(names: Sequence[str]) -> tuple[int, ...]:
    """Section spans whose droppers are among the parameter ``names`` (``L_d.sNN...``), sorted."""
    return tuple(sorted({span for kind, span, _ in map(_span_mast, names) if span > 0}))


def section_span_offsets(sections: Sequence[SectionSpans], overlap_spans: int) -> dict[str, int]:
    """Line span = offset + section span: consecutive sections share ``overlap_spans`` spans."""
    offsets, start = {}, 0
    for i, s in enumerate(sections):
        if s.n_spans < 1:
            raise ValueError(f"section {s.name!r}: n_spans must be >= 1, got {s.n_spans}")
        if i and overlap_spans >= min(s.n_spans, sections[i - 1].n_spans):
            raise ValueError(
                f"overlap_spans={overlap_spans} must be smaller than the sections "
                f"{sections[i - 1].name!r} and {s.name!r} ({sections[i - 1].n_spans} and "
                f"{s.n_spans} spans)"
            )
        offsets[s.name] = start
        start += s.n_spans - overlap_spans
    return offsets


def tile_line(sections: Sequence[SectionSpans], overlap_spans: int) -> list[LineSpan]:
    """Place consecutive sections along the line; every line span with what covers it and why.

    Section k's last ``overlap_spans`` spans are section k+1's first ones. A line span is
    unidentified when no containing section identifies it; the reason is, in this order: an
    anchor span of a containing section, an overlap span (in two sections), or the span lies
    outside the containing section's identified sector (lead-in and run-out of the simulation).
    """
    offsets = section_span_offsets(sections, overlap_spans)
    for s in sections:
        bad = [k for k in (*s.identified, *s.anchors()) if not 1 <= k <= s.n_spans]
        if bad:
            raise ValueError(f"section {s.name!r}: spans {bad} outside 1..{s.n_spans}")
    n_line = max(offsets[s.name] + s.n_spans for s in sections)
    out = []
    for line_span in range(1, n_line + 1):
        cover = [
            (s, line_span - offsets[s.name])
            for s in sections
            if 1 <= line_span - offsets[s.name] <= s.n_spans
        ]
        by = tuple(s.name for s, k in cover if k in s.identified)
        if len(by) == 1:
            reason = ""
        elif len(by) > 1:
            reason = DOUBLE.format(sections=", ".join(by))
        elif any(k in s.anchors() for s, k in cover):
            reason = ANCHOR
        elif len(cover) > 1:
            reason = OVERLAP
        else:
            s, _ = cover[0]
            ids = sorted(s.identified)
            reason = (
                OUTSIDE.format(section=s.name, first=ids[0], last=ids[-1])
                if ids
                else f"section {s.name} identifies no span"
            )
        out.append(LineSpan(line_span, tuple((s.name, k) for s, k in cover), by, reason))
    return out


def unidentified_spans(tiling: Sequence[LineSpan]) -> list[LineSpan]:
    """The line spans that no section identifies."""
    return [t for t in tiling if not t.identified]


def tiling_table(tiling: Sequence[LineSpan]) -> str:
    """Markdown table of the unidentified (and doubly identified) line spans, runs merged."""
    rows: list[tuple[int, int, str, str]] = []
    for t in tiling:
        if t.reason == "":
            continue
        where = ", ".join(f"{name} span {k}" for name, k in t.sections)
        if rows and rows[-1][2] == t.reason and rows[-1][1] == t.line_span - 1:
            first, _, reason, w = rows[-1]
            rows[-1] = (first, t.line_span, reason, f"{w.split(' to ')[0]} to {where}")
        else:
            rows.append((t.line_span, t.line_span, t.reason, where))
    n_id = sum(t.identified for t in tiling)
    lines = [
        f"{n_id} of {len(tiling)} line spans identified.",
        "",
        "| line spans | sections | why |",
        "|---|---|---|",
    ]
    for first, last, reason, where in rows:
        span = f"{first}" if first == last else f"{first}-{last}"
        lines.append(f"| {span} | {where} | {reason} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Line dataset
# --------------------------------------------------------------------------------------------

_PARAM = re.compile(r"^(?P<kind>[A-Za-z_]+?)\.(?:s(?P<span>\d+)\.p\d+\.w\d+|m(?P<mast>\d+))$")


@dataclass(frozen=True)
class SectionResult:
    """Per-parameter results of one section (m). ``error`` (estimate − truth, where a truth is
    known) and ``posterior_std`` are optional; ``attrs`` holds scalars (``algorithm``,
    ``initial_error``, ``best_error`` in N, ``inputs_hash``)."""

    section: str
    names: tuple[str, ...]
    estimate: tuple[float, ...]
    error: tuple[float, ...] | None = None
    posterior_std: tuple[float, ...] | None = None
    attrs: Mapping[str, Any] = field(default_factory=dict)


def _span_mast(name: str) -> tuple[str, int, int]:
    """(kind, span, mast) of a parameter name: ``L_d.s08.p3.w1`` → (L_d, 8, 0), ``H_mw.m08``."""
    m = _PARAM.match(name)
    if m is None:
        raise ValueError(f"parameter name {name!r} is neither L_d.sNN.pP.wW nor KIND.mNN")
    return m["kind"], int(m["span"] or 0), int(m["mast"] or 0)


def section_result_from_dataset(ds, section: str, inputs_hash: str = "") -> SectionResult:
    """A :class:`SectionResult` from an identification result dataset: BO (``best_parameters``,
    optional ``true_parameters`` and ``posterior_std``) or Gauss-Newton (``catenary_kind =
    identify-gn``: ``estimate``, ``posterior_std``, optional ``error``; its chi2/nu per block
    in the attributes, no ErrorFc)."""
    names = tuple(str(n) for n in ds["parameter"].values)
    attrs: dict[str, Any] = {"algorithm": str(ds.attrs.get("algorithm", ""))}
    err = std = None
    if ds.attrs.get("catenary_kind") == "identify-gn":
        est = tuple(float(v) for v in ds["estimate"].values)
        if "error" in ds:
            err = tuple(float(v) for v in ds["error"].values)
        attrs["chi2_per_nu"] = float(ds["chi2"].sum() / ds["nu"].sum())
    else:
        est = tuple(float(v) for v in ds["best_parameters"].values)
        if "true_parameters" in ds:
            err = tuple(float(v) for v in (ds["best_parameters"] - ds["true_parameters"]).values)
        for key in ("initial_error", "best_error"):
            if key in ds:
                attrs[key] = float(ds[key])
    if "posterior_std" in ds:
        std = tuple(float(v) for v in ds["posterior_std"].values)
    attrs["inputs_hash"] = inputs_hash
    return SectionResult(section, names, est, err, std, attrs)


def line_dataset(
    results: Sequence[SectionResult],
    span_offsets: Mapping[str, int] | None = None,
    failures: Mapping[str, str] | None = None,
):
    """One dataset for the line: a ``parameter`` dimension over all sections' parameters.

    Parameters
    ----------
    results
        Per-section results, in line order.
    span_offsets
        Line span = offset + section span (:func:`section_span_offsets`); gives the ``line_span``
        and ``line_mast`` coordinates (0 where the parameter has no span / mast).
    failures
        Sections without a result: name → error message (kept in the ``line_section`` table).

    Returns
    -------
    xarray.Dataset
        ``estimate``, ``error``, ``posterior_std`` (m, NaN where not given) on ``parameter``
        (``section:name``), coordinates ``section``, ``name``, ``kind``, ``span``, ``mast``
        (section numbering) and ``line_span``/``line_mast``; per-section ``section_status``,
        ``section_algorithm``, ``section_initial_error``/``section_best_error`` (N, BO),
        ``section_chi2_per_nu`` (GN), ``section_inputs_hash`` on ``line_section``.
    """
    import numpy as np
    import xarray as xr

    failures = dict(failures or {})
    rows: dict[str, list] = {k: [] for k in ("id", "section", "name", "kind", "span", "mast")}
    values: dict[str, list[float]] = {"estimate": [], "error": [], "posterior_std": []}
    seen = set()
    for r in results:
        if r.section in seen or r.section in failures:
            raise ValueError(f"section {r.section!r} given twice")
        seen.add(r.section)
        n = len(r.names)
        for key, arr in (("estimate", r.estimate), ("error", r.error), ("std", r.posterior_std)):
            if arr is not None and len(arr) != n:
                raise ValueError(f"section {r.section!r}: {key} has {len(arr)} values, not {n}")
        for i, name in enumerate(r.names):
            kind, span, mast = _span_mast(name)
            for key, v in zip(
                ("id", "section", "name", "kind", "span", "mast"),
                (f"{r.section}:{name}", r.section, name, kind, span, mast),
                strict=True,
            ):
                rows[key].append(v)
            values["estimate"].append(float(r.estimate[i]))
            values["error"].append(math.nan if r.error is None else float(r.error[i]))
            values["posterior_std"].append(
                math.nan if r.posterior_std is None else float(r.posterior_std[i])
            )
    span = np.array(rows["span"], dtype=np.int32)
    mast = np.array(rows["mast"], dtype=np.int32)
    offsets = None
    if span_offsets is not None:
        offsets = np.array([span_offsets[s] for s in rows["section"]], dtype=np.int32)
    order = [r.section for r in results] + [s for s in failures]
    done = {r.section: r for r in results}

    def sec(key: str, default):
        return [done[s].attrs.get(key, default) if s in done else default for s in order]

    M = {"units": "m"}
    ds = xr.Dataset(
        {
            "estimate": ("parameter", np.array(values["estimate"]),
                         {**M, "long_name": "identified deviation from the design"}),
            "error": ("parameter", np.array(values["error"]),
                      {**M, "long_name": "estimate minus true deviation (synthetic references)"}),
            "posterior_std": ("parameter", np.array(values["posterior_std"]),
                              {**M, "long_name": "posterior standard deviation"}),
            "section_status": ("line_section", np.array(
                ["finished" if s in done else f"failed: {failures[s]}" for s in order], dtype=str)),
            "section_algorithm": ("line_section", np.array(sec("algorithm", ""), dtype=str)),
            "section_initial_error": ("line_section", np.array(sec("initial_error", np.nan), float),
                                      {"units": "N", "long_name": "ErrorFc at the design"}),
            "section_best_error": ("line_section", np.array(sec("best_error", np.nan), float),
                                   {"units": "N", "long_name": "ErrorFc of the estimate"}),
            "section_chi2_per_nu": ("line_section", np.array(sec("chi2_per_nu", np.nan), float),
                                    {"units": "1", "long_name": "GN: chi2/nu of all data"}),
            "section_inputs_hash": ("line_section", np.array(sec("inputs_hash", ""), dtype=str)),
        },
        coords={
            "parameter": np.array(rows["id"], dtype=str),
            "section": ("parameter", np.array(rows["section"], dtype=str)),
            "name": ("parameter", np.array(rows["name"], dtype=str)),
            "kind": ("parameter", np.array(rows["kind"], dtype=str)),
            "span": ("parameter", span, {"long_name": "span of the section (0: mast parameter)"}),
            "mast": ("parameter", mast, {"long_name": "mast of the section (0: dropper)"}),
            "line_section": np.array(order, dtype=str),
        },
        attrs={"Conventions": "CF-1.8", "catenary_kind": "line",
               "title": "catenary geometry identification of a line of sections"},
    )  # fmt: skip
    if offsets is not None:
        ds = ds.assign_coords(
            line_span=("parameter", np.where(span > 0, span + offsets, 0).astype(np.int32),
                       {"long_name": "span along the line (0: mast parameter)"}),
            line_mast=("parameter", np.where(mast > 0, mast + offsets, 0).astype(np.int32),
                       {"long_name": "mast along the line (0: dropper)"}),
        )  # fmt: skip
    return ds
