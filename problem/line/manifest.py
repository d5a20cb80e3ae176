"""The line manifest: a line of consecutive tensioning sections, each identified on its own (its
own case, force records, optional survey, algorithm and config).

:func:`parse_line_manifest` reads and validates the TOML manifest (``[line]`` and
``[[section]]`` tables); :func:`section_config` reads a section's identification config.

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

import json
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
    "SectionSpec",
    "parse_line_manifest",
    "section_config",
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
