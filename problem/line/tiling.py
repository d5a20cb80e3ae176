"""The tiling of a line: where each section's spans lie along the line, and which line spans stay
unidentified and why (anchor spans, overlaps, outside every identified sector)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "LineSpan",
    "SectionSpans",
    "identified_spans",
    "section_span_offsets",
    "span_mast",
    "tile_line",
    "tiling_table",
    "unidentified_spans",
]

_PARAM = re.compile(r"^(?P<kind>[A-Za-z_]+?)\.(?:s(?P<span>\d+)\.p\d+\.w\d+|m(?P<mast>\d+))$")


def span_mast(name: str) -> tuple[str, int, int]:
    """(kind, span, mast) of a parameter name: ``L_d.s08.p3.w1`` → (L_d, 8, 0), ``H_mw.m08``."""
    m = _PARAM.match(name)
    if m is None:
        raise ValueError(f"parameter name {name!r} is neither L_d.sNN.pP.wW nor KIND.mNN")
    return m["kind"], int(m["span"] or 0), int(m["mast"] or 0)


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
    return tuple(sorted({span for kind, span, _ in map(span_mast, names) if span > 0}))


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
