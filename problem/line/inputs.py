"""What a section's result depends on: the inputs hash, and which sections a rerun skips."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence

from problem.line.manifest import SectionSpec

__all__ = ["section_inputs_hash", "sections_to_run"]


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
