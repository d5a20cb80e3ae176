"""The catenary case: a complete, validated description of a catenary section (SI units).

A case is physics only (no mesh). ``load_case(name_or_path)`` parses a TOML file into the
frozen dataclasses below; every field is validated and a bad file raises :class:`CaseError`
naming the file, the key and the allowed range.

Each key's type (the annotation), range and units (``spec("> 0", "N")``) are declared once, on
its field (:mod:`fem.case_declarations`); :func:`fem.case_schema.read_table` validates a file
from those declarations. The checks that involve more than one key are the functions in
:data:`CHECKS`.

Conventions: x along the track from mast 1 (m), y lateral (m), z up (m). Masts are numbered
1..n_spans+1; span ``s`` lies between masts ``s`` and ``s+1``.

In error messages keys are dotted paths, and indices count from 1 like the paper's spans, masts
and droppers: ``spans[3].dropper_x`` is the third ``[[spans]]`` table (span 3), and "entry 2" of a
list is its second value.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from fem.case_declarations import (
    DIMENSIONLESS,
    Check,
    Count,
    KeyProblem,
    NumberSpec,
    declare,
    given,
    spec,
    string,
    tables,
)
from fem.case_schema import read_table
from fem.errors import CaseError

__all__ = [
    "Anchors",
    "Case",
    "CaseError",
    "DropperProps",
    "Pantograph",
    "Simulation",
    "Span",
    "SteadyArm",
    "Supports",
    "Layout",
    "WireProps",
    "case_values",
    "load_case",
    "parse_case",
    "builtin_case_names",
    "CHECKS",
    "EXTRA_KEYS",
]


@dataclass(frozen=True)
class WireProps:
    """A tensioned wire (messenger or one contact wire)."""

    EA: float = spec("> 0", "N")  # axial stiffness
    EI: float = spec("> 0", "N m^2")  # bending stiffness, same in both planes
    mass_per_length: float = spec("> 0", "kg/m")
    tension: float = spec("> 0", "N")


@dataclass(frozen=True)
class DropperProps:
    """Droppers: bars that slacken."""

    EA: float = spec("> 0", "N")
    mass_per_length: float = spec("> 0", "kg/m")
    compression_ratio: float = spec("[0, 1)", DIMENSIONLESS)  # compressive / tensile (paper: 0.003)
    clamp_mass: float = spec(">= 0", "kg")  # at each end of each dropper (paper: 0.208)


@dataclass(frozen=True)
class SteadyArm:
    """Steady arm: a bar hinged at the cantilever, holding one contact wire at its registration."""

    EA: float = spec("> 0", "N")
    mass_per_length: float = spec("> 0", "kg/m")
    length: float = spec("> 0", "m")  # hinge to contact wire
    inclination_deg: float = spec("(0, 45)", "deg")  # rise of the hinge above the wire
    clamp_mass: float = spec(">= 0", "kg")  # at the contact wire


@dataclass(frozen=True)
class Supports:
    """Equivalent cantilever supports: springs and dashpots to ground."""

    messenger_stiffness_y: float = spec("> 0", "N/m")
    messenger_stiffness_z: float = spec("> 0", "N/m")
    messenger_damping: float = spec(">= 0", "N s/m")
    steady_arm_stiffness_x: float = spec("> 0", "N/m")
    steady_arm_stiffness_y: float = spec("> 0", "N/m")
    steady_arm_stiffness_z: float = spec("> 0", "N/m")
    steady_arm_damping: float = spec(">= 0", "N s/m")


@dataclass(frozen=True)
class Anchors:
    """How the section ends (masts 1 and n_spans+1) hold the wires."""

    messenger_height: float = spec("> 0", "m")  # messenger height at the end masts
    contact_height: float = spec("> 0", "m")  # contact wire height at the end masts
    axial: str = string("fixed")  # "fixed" (the only supported value): ux = 0 at both ends


@dataclass(frozen=True)
class Span:
    """One span between two masts."""

    length: float = spec("> 0", "m")
    dropper_x: tuple[float, ...] = spec("(0, length)", "m")  # from the span's first mast


@dataclass(frozen=True)
class Layout:
    """Design geometry of the section."""

    contact_height: float = spec("> 0", "m")  # at the steady arms (paper: 5.3)
    system_height: float = spec("> 0", "m")  # messenger above contact wire at the masts
    presag_ratio: float = spec("[0, 0.01]", DIMENSIONLESS)  # mid-span presag / span length
    # lateral position of the wire pair centre at each mast
    stagger: tuple[float, ...] = spec("[-1, 1]", "m", length="n_masts", each="mast")
    twin_spacing: float = spec("(0, 0.5]", "m")  # lateral distance between the two wires


@dataclass(frozen=True)
class Pantograph:
    """Three-mass lumped pantograph; index 0 is the head (contact), 2 the lower frame."""

    mass: tuple[float, float, float] = spec("> 0", "kg")
    # k[i] links mass i to mass i+1 (k[2] to ground); k[0], k[1] > 0 (a check below)
    stiffness: tuple[float, float, float] = spec(">= 0", "N/m")
    damping: tuple[float, float, float] = spec(">= 0", "N s/m")  # topology of stiffness
    static_force: float = spec("> 0", "N")  # static uplift on the lower frame
    contact_stiffness: float = spec("> 0", "N/m")  # penalty per contact wire (paper: 50 000)
    source: str = string()  # citation of the parameter set


@dataclass(frozen=True)
class Simulation:
    """Defaults for the dynamic run and the analysis."""

    speed_kmh: float = spec("(0, 500]", "km/h")  # paper: 192
    contact_start_mast: int = spec("1..n_masts", "mast number")  # pantograph starts (paper: 3)
    # first and last mast of the analysis sector (paper: 8, 19)
    analysis_masts: tuple[int, int] = spec("1..n_masts", "mast number", labels=("first", "last"))
    time_step: float = spec("(0, 0.01]", "s")
    element_size: float = spec("(0, 10]", "m")  # target beam element length
    filter_cutoff_hz: float = spec("> 0", "Hz")  # low-pass of the contact force (paper: 20)
    rayleigh_alpha: float = spec(">= 0", "1/s")  # mass-proportional damping (paper: 0.0125)
    rayleigh_beta: float = spec(">= 0", "s")  # stiffness-proportional damping (paper: 1e-4)


_SPAN_COUNTS = (
    Count("n_spans", 0, "the number of [[spans]]"),
    Count("n_masts", 1, "n_spans + 1"),
)


@dataclass(frozen=True)
class Case:
    """A catenary section, complete and validated."""

    name: str = string()
    source: str = given()  # file the case was read from
    spans: tuple[Span, ...] = tables(at_least=1, counts=_SPAN_COUNTS)
    messenger: WireProps
    contact: WireProps  # each of the two contact wires
    dropper: DropperProps
    steady_arm: SteadyArm
    supports: Supports
    anchors: Anchors
    layout: Layout
    pantograph: Pantograph
    simulation: Simulation
    # first, last span identified
    identified_spans: tuple[int, int] = spec(
        "1..n_spans", "span number", labels=("first", "last"), default=(8, 18)
    )
    gravity: float = spec("(0, 100]", "m/s^2", optional=True, default=9.81)

    @property
    def n_spans(self) -> int:
        return len(self.spans)

    @property
    def n_masts(self) -> int:
        return len(self.spans) + 1

    @property
    def mast_x(self) -> np.ndarray:
        """x of masts 1..n_masts (m)."""
        return np.concatenate([[0.0], np.cumsum([s.length for s in self.spans])])


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

_CASES_PACKAGE = "fem.cases"


def builtin_case_names() -> list[str]:
    """Names of the cases shipped with the package (``fem/cases/*.toml``)."""
    root = resources.files(_CASES_PACKAGE)
    return sorted(
        entry.name[: -len(".toml")] for entry in root.iterdir() if entry.name.endswith(".toml")
    )


def case_values(case: Case) -> dict[str, object]:
    """The case's values by dotted name (``pantograph.mass``, ``spans.3.length``, ...), in SI
    units as in the case file; the file it was read from is left out. A record states them, so
    that a fit can name the values that differ from its own case."""
    out: dict[str, object] = {}

    def walk(prefix: str, value) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        elif isinstance(value, list | tuple) and value and isinstance(value[0], dict):
            for j, v in enumerate(value, start=1):
                walk(f"{prefix}.{j}", v)
        else:
            out[prefix] = list(value) if isinstance(value, tuple) else value

    case_dict = asdict(case)
    case_dict.pop("source", None)
    walk("", case_dict)
    return out


def load_case(name_or_path: str | os.PathLike[str]) -> Case:
    """Load a built-in case by name or a TOML case file by path; raise CaseError if invalid.

    Parameters
    ----------
    name_or_path
        A built-in case name (see :func:`builtin_case_names`, e.g. ``"ca220"``) or the path of
        a TOML case file.

    Returns
    -------
    Case
        The validated case; ``Case.source`` is the file it was read from.
    """
    arg = os.fspath(name_or_path)
    names = builtin_case_names()
    if arg in names:
        resource = resources.files(_CASES_PACKAGE).joinpath(f"{arg}.toml")
        return parse_case(resource.read_bytes(), file=f"{arg}.toml", source=str(resource))
    path = Path(arg)
    builtin = ", ".join(names)
    if not path.is_file():
        what = "is a directory, not a case file" if path.is_dir() else "no such case file"
        raise CaseError(
            arg, "file", f"{what}, and not a built-in case name (built-in cases: {builtin})"
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CaseError(arg, "file", f"cannot be read ({exc.strerror or exc})") from None
    return parse_case(data, file=arg, source=str(path.resolve()))


def parse_case(text: str | bytes, file: str = "<string>", source: str | None = None) -> Case:
    """Parse and validate the TOML text of a case.

    Parameters
    ----------
    text
        TOML document (str, or UTF-8 bytes).
    file
        Name used in error messages.
    source
        Stored in ``Case.source``; defaults to ``file``.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CaseError(file, "file", f"is not UTF-8 text (byte {exc.start})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(file, "syntax", f"invalid TOML: {_one_line(str(exc))}") from None
    try:
        return read_table(
            Case,
            doc,
            checks=CHECKS,
            extra_keys=EXTRA_KEYS,
            given={"source": source if source is not None else file},
        )
    except KeyProblem as problem:
        raise CaseError(file, problem.key, problem.problem) from None


# --------------------------------------------------------------------------------------------
# Validation: the checks that involve more than one key (each key's own rule is declared above)
# --------------------------------------------------------------------------------------------


def _fmt(x: float) -> str:
    return f"{x:g}"


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _dropper_x_increasing(values: Mapping[str, Any], path: str) -> None:
    """Dropper positions strictly increase along the span."""
    xs, length = values["dropper_x"], values["length"]
    for i in range(1, len(xs)):
        if not xs[i] > xs[i - 1]:
            raise KeyProblem(
                f"{path}.dropper_x",
                f"must be strictly increasing, strictly inside (0, {_fmt(length)}) m; "
                f"entry {i + 1} ({_fmt(xs[i])} m) is not above entry {i} ({_fmt(xs[i - 1])} m)",
            )


def _dropper_count_matches(values: Mapping[str, Any], path: str) -> None:
    """The optional ``n_droppers_per_wire`` equals the number of dropper positions."""
    n, xs = values.get("n_droppers_per_wire"), values["dropper_x"]
    if n is not None and n != len(xs):
        raise KeyProblem(
            f"{path}.dropper_x", f"must have n_droppers_per_wire = {n} positions, got {len(xs)}"
        )


def _messenger_above_contact(values: Mapping[str, Any], path: str) -> None:
    mh, ch = values["messenger_height"], values["contact_height"]
    if not mh > ch:
        raise KeyProblem(
            f"{path}.messenger_height",
            f"must be above {path}.contact_height ({_fmt(ch)} m), got {_fmt(mh)} m",
        )


def _frame_springs_positive(values: Mapping[str, Any], path: str) -> None:
    """k[0] and k[1] join the masses and must be > 0; k[2] (to ground) may be 0."""
    stiffness = values["stiffness"]
    for i in (0, 1):
        if stiffness[i] <= 0.0:
            raise KeyProblem(
                f"{path}.stiffness",
                f"entry {i + 1} (between masses {i + 1} and {i + 2}) must be a number > 0 N/m, "
                f"got {_fmt(stiffness[i])}",
            )


def _analysis_masts_ordered(values: Mapping[str, Any], path: str) -> None:
    first, last = values["analysis_masts"]
    if not first < last:
        raise KeyProblem(f"{path}.analysis_masts", f"first must be < last, got [{first}, {last}]")


def _contact_starts_before_sector(values: Mapping[str, Any], path: str) -> None:
    (first, last), start = values["analysis_masts"], values["contact_start_mast"]
    if not start < first:
        raise KeyProblem(
            f"{path}.contact_start_mast",
            f"must be a mast before the analysis sector (< its first mast, "
            f"{path}.analysis_masts = [{first}, {last}]), got {start}",
        )


def _filter_below_nyquist(values: Mapping[str, Any], path: str) -> None:
    nyquist, cutoff = 0.5 / values["time_step"], values["filter_cutoff_hz"]
    if not cutoff < nyquist:
        raise KeyProblem(
            f"{path}.filter_cutoff_hz",
            f"must be below the Nyquist frequency 0.5 / time_step = {_fmt(nyquist)} Hz, "
            f"got {_fmt(cutoff)}",
        )


def _identified_spans_ordered(values: Mapping[str, Any], path: str) -> None:
    first, last = values["identified_spans"]
    if first > last:
        raise KeyProblem("identified_spans", f"first must be <= last, got [{first}, {last}]")


def _identified_spans_in_sector(values: Mapping[str, Any], path: str) -> None:
    first, last = values["identified_spans"]
    a_first, a_last = values["simulation"].analysis_masts
    if first < a_first or last > a_last - 1:
        raise KeyProblem(
            "identified_spans",
            f"must lie inside the analysis sector (simulation.analysis_masts = "
            f"[{a_first}, {a_last}], i.e. spans {a_first}..{a_last - 1}), got [{first}, {last}]",
        )


CHECKS: dict[type, tuple[Check, ...]] = {
    Span: (_dropper_x_increasing, _dropper_count_matches),
    Anchors: (_messenger_above_contact,),
    Pantograph: (_frame_springs_positive,),
    Simulation: (_analysis_masts_ordered, _contact_starts_before_sector, _filter_below_nyquist),
    Case: (_identified_spans_ordered, _identified_spans_in_sector),
}
"""The cross-field checks of each table, run in order after its keys are read."""

EXTRA_KEYS: dict[type, dict[str, tuple[type, NumberSpec]]] = {
    Span: {"n_droppers_per_wire": (int, declare("0..1000", "droppers per contact wire"))},
}
"""Optional keys that are checked but not stored: ``n_droppers_per_wire`` checks ``dropper_x``."""
