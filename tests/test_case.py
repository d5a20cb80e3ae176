"""Case files: built-in cases match the paper (Tables 1, 2); bad files give one-line errors."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from fem.case import EXTRA_KEYS, Case, CaseError, builtin_case_names, load_case, parse_case
from fem.case_declarations import (
    DIMENSIONLESS,
    Bound,
    KeyProblem,
    NumberSpec,
    Range,
    SchemaError,
    TextSpec,
    spec,
)
from fem.case_schema import check_schema, declared_keys, read_table
from fem.errors import UserError

# Table 1 of the paper.
TABLE1_LENGTH = [53.5, 38, 38, 40, 60, 53, 60, 55, 60, 60, 60]
TABLE1_LENGTH += [60, 58, 60, 60, 60, 60, 60, 50, 38, 38, 49]
TABLE1_PER_WIRE = [0, 5, 5, 6, 8, 7, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 7, 5, 5, 0]


def builtin_text(name: str) -> str:
    return resources.files("fem.cases").joinpath(f"{name}.toml").read_text(encoding="utf-8")


def edited(tmp_path: Path, old: str, new: str, name: str = "ca220") -> Path:
    """Write the built-in case ``name`` with the one occurrence of ``old`` replaced by ``new``."""
    text = builtin_text(name)
    assert text.count(old) == 1, f"edit anchor not unique in {name}.toml: {old!r}"
    path = tmp_path / f"bad-{name}.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
# The built-in cases
# ---------------------------------------------------------------------------------------------


def test_builtin_names():
    assert {"ca220", "ca220-small"} <= set(builtin_case_names())
    assert builtin_case_names() == sorted(builtin_case_names())


def test_ca220_matches_table1():
    case = load_case("ca220")
    assert isinstance(case, Case)
    assert case.name == "ca220"
    assert case.n_spans == 22 and case.n_masts == 23
    assert [s.length for s in case.spans] == pytest.approx(TABLE1_LENGTH, abs=0)
    assert [len(s.dropper_x) for s in case.spans] == TABLE1_PER_WIRE
    # Sum of Table 1 lengths (hand check: 169.5 + 228 + 240 + 58 + 300 + 175).
    assert case.mast_x[-1] == pytest.approx(1170.5, abs=1e-9)
    assert case.mast_x.shape == (23,) and case.mast_x[0] == 0.0
    assert np.all(np.diff(case.mast_x) > 0)
    # Paper: 8 dropper pairs in each of spans 8..18 give 176 dropper-length variables.
    first, last = case.identified_spans
    assert (first, last) == (8, 18)
    assert 2 * sum(len(case.spans[s - 1].dropper_x) for s in range(first, last + 1)) == 176


def test_ca220_tables_and_settings():
    case = load_case("ca220")
    m, c = case.messenger, case.contact
    assert (m.EA, m.EI, m.mass_per_length, m.tension) == (18.8e6, 272.0, 1.33, 18000.0)
    # Table 2's contact-wire row is the twin pair: each wire carries half of it.
    assert (2 * c.EA, 2 * c.EI, 2 * c.mass_per_length, 2 * c.tension) == pytest.approx(
        (19.0e6, 279.0, 1.64, 24000.0)
    )
    assert case.dropper.compression_ratio == 0.003 and case.dropper.clamp_mass == 0.208
    assert case.steady_arm.EA == 45.7e6 and case.steady_arm.mass_per_length == 1.76
    assert case.pantograph.contact_stiffness == 50000.0
    assert case.pantograph.static_force == 142.0
    assert "unverified" in case.pantograph.source.lower()
    assert len(case.pantograph.mass) == 3
    sim = case.simulation
    assert (sim.speed_kmh, sim.contact_start_mast, sim.analysis_masts) == (192.0, 3, (8, 19))
    assert (sim.filter_cutoff_hz, sim.rayleigh_alpha, sim.rayleigh_beta) == (20.0, 0.0125, 1e-4)
    assert case.layout.contact_height == 5.3 and case.gravity == 9.81
    assert case.anchors.axial == "fixed"
    assert case.anchors.messenger_height - case.anchors.contact_height == pytest.approx(1.10)


def test_twin_pair_reading_gives_a_plausible_messenger_sag():
    """The reason for halving Table 2's contact-wire row: parabolic sag w L^2 / (8 T)."""
    case = load_case("ca220")
    g, span, t_m = case.gravity, 60.0, case.messenger.tension
    w_pair = (case.messenger.mass_per_length + 2 * case.contact.mass_per_length) * g
    w_per_wire_reading = (case.messenger.mass_per_length + 2 * 1.64) * g
    sag = w_pair * span**2 / (8 * t_m)
    assert sag == pytest.approx(0.728, abs=0.002)
    assert sag < case.layout.system_height - case.layout.presag_ratio * span
    assert w_per_wire_reading * span**2 / (8 * t_m) > 1.1  # would not fit a 1.4 m system


@pytest.mark.parametrize("name", ["ca220", "ca220-small"])
def test_dropper_positions_follow_the_rule(name):
    """First/last dropper 4.5 m from the masts (4.0 m below 50 m spans), evenly spaced, mm."""
    for span in load_case(name).spans:
        x = np.asarray(span.dropper_x)
        if x.size == 0:
            continue
        end = 4.5 if span.length >= 50 else 4.0
        assert x[0] == pytest.approx(end, abs=1e-12)
        assert x[-1] == pytest.approx(span.length - end, abs=1e-12)
        np.testing.assert_allclose(x + x[::-1], span.length, atol=1e-3 + 1e-12)
        np.testing.assert_allclose(np.diff(x), (span.length - 2 * end) / (x.size - 1), atol=1e-3)
        np.testing.assert_allclose(x * 1000, np.round(x * 1000), atol=1e-6)  # rounded to mm


def test_ca220_stagger_alternates_and_ends_are_zero():
    stagger = np.asarray(load_case("ca220").layout.stagger)
    assert stagger.shape == (23,)
    assert stagger[0] == 0.0 and stagger[-1] == 0.0
    masts = np.arange(2, 23)
    np.testing.assert_array_equal(stagger[1:-1], np.where(masts % 2 == 1, 0.2, -0.2))
    assert load_case("ca220").layout.twin_spacing == 0.04


def test_ca220_small():
    case = load_case("ca220-small")
    assert [s.length for s in case.spans] == [40.0, 55.0, 60.0, 55.0, 40.0]
    assert [len(s.dropper_x) for s in case.spans] == [0, 8, 8, 8, 0]
    assert case.mast_x[-1] == pytest.approx(250.0)
    assert case.layout.stagger == (0.0, 0.2, -0.2, 0.2, -0.2, 0.0)
    assert case.simulation.contact_start_mast == 2
    assert case.simulation.analysis_masts == (3, 5)
    assert case.identified_spans == (3, 4)
    full = load_case("ca220")
    assert (case.messenger, case.contact, case.dropper) == (
        full.messenger,
        full.contact,
        full.dropper,
    )
    assert (case.anchors, case.pantograph, case.supports) == (
        full.anchors,
        full.pantograph,
        full.supports,
    )


def test_case_is_frozen_and_hashable_tuples():
    case = load_case("ca220-small")
    with pytest.raises(dataclasses.FrozenInstanceError):
        case.name = "x"  # type: ignore[misc]
    assert isinstance(case.spans, tuple) and isinstance(case.spans[1].dropper_x, tuple)
    assert isinstance(case.layout.stagger, tuple)
    hash(case.spans)


def test_load_by_path(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(builtin_text("ca220-small").replace("gravity = 9.81", "gravity = 9.80665"))
    for arg in (str(path), path):
        case = load_case(arg)
        assert case.gravity == 9.80665
        assert case.source == str(path.resolve())
        assert case.spans == load_case("ca220-small").spans


def test_gravity_is_optional(tmp_path):
    path = edited(tmp_path, "gravity = 9.81  # m/s^2, standard value (not in the paper)\n", "")
    assert load_case(path).gravity == 9.81


# ---------------------------------------------------------------------------------------------
# Errors: one test per error class; each message names the file, the key and the allowed range
# ---------------------------------------------------------------------------------------------


def test_exact_message_for_negative_tension():
    text = builtin_text("ca220").replace("tension = 12000.0", "tension = -24000")
    with pytest.raises(CaseError) as info:
        parse_case(text, file="ca220.toml")
    assert str(info.value) == "ca220.toml: contact.tension: must be a number > 0 N, got -24000"
    assert (info.value.file, info.value.key) == ("ca220.toml", "contact.tension")
    assert isinstance(info.value, UserError)


SPAN3 = "dropper_x = [4.0, 11.5, 19.0, 26.5, 34.0]\n\n[[spans]]  # span 4"
SPAN3_N = (
    "n_droppers_per_wire = 5\ndropper_x = [4.0, 11.5, 19.0, 26.5, 34.0]\n\n[[spans]]  # span 4"
)
SPAN3_LEN = "# span 3: masts 3-4\nlength = 38.0"
STAGGER_END = "0.2, -0.2, 0.0,  # masts 13-23"

BAD = {
    # id: (old, new, key, fragments that must appear in the message)
    "missing key": (
        "tension = 12000.0  # N (24 kN / 2)\n",
        "",
        "contact.tension",
        ["missing", "> 0 N"],
    ),
    "missing table": (
        "[dropper]  # paper",
        "[dropper_props]  # paper",
        "dropper_props",
        ["unknown key", "dropper"],
    ),
    "string for number": (
        "tension = 12000.0",
        'tension = "12 kN"',
        "contact.tension",
        ["must be a number > 0 N", "string '12 kN'"],
    ),
    "boolean for number": (
        "EA = 45.7e6",
        "EA = true",
        "steady_arm.EA",
        ["must be a number > 0 N", "boolean"],
    ),
    "nan": ("EI = 272.0", "EI = nan", "messenger.EI", ["> 0 N m^2", "nan"]),
    "float for integer": (
        "contact_start_mast = 3 ",
        "contact_start_mast = 3.0 ",
        "simulation.contact_start_mast",
        ["integer", "1..23", "got 3.0"],
    ),
    "zero span length": (
        SPAN3_LEN,
        "# span 3: masts 3-4\nlength = 0.0",
        "spans[3].length",
        ["> 0 m", "got 0"],
    ),
    "zero EA": ("EA = 18.8e6", "EA = 0", "messenger.EA", ["> 0 N", "got 0"]),
    "negative mass": (
        "mass_per_length = 0.224",
        "mass_per_length = -0.224",
        "dropper.mass_per_length",
        ["> 0 kg/m", "-0.224"],
    ),
    "negative pantograph mass": (
        "mass = [7.12, 6.0, 5.8]",
        "mass = [7.12, -6.0, 5.8]",
        "pantograph.mass",
        ["entry 2", "> 0 kg", "-6"],
    ),
    "pantograph list length": (
        "damping = [0.0, 0.0, 70.0]",
        "damping = [0.0, 70.0]",
        "pantograph.damping",
        ["3 numbers", ">= 0 N s/m", "got 2"],
    ),
    "dropper_x not increasing": (
        SPAN3,
        SPAN3.replace("11.5, 19.0", "19.0, 11.5"),
        "spans[3].dropper_x",
        ["strictly increasing", "(0, 38) m", "entry 3"],
    ),
    "dropper_x repeated": (
        SPAN3,
        SPAN3.replace("11.5, 19.0", "11.5, 11.5"),
        "spans[3].dropper_x",
        ["strictly increasing"],
    ),
    "dropper_x at the mast": (
        SPAN3,
        SPAN3.replace("26.5, 34.0", "26.5, 38.0"),
        "spans[3].dropper_x",
        ["entry 5", "in (0, 38) m", "got 38"],
    ),
    "dropper_x negative": (
        SPAN3,
        SPAN3.replace("[4.0,", "[-4.0,"),
        "spans[3].dropper_x",
        ["entry 1", "in (0, 38) m"],
    ),
    "dropper count": (
        SPAN3_N,
        SPAN3_N.replace("n_droppers_per_wire = 5", "n_droppers_per_wire = 6"),
        "spans[3].dropper_x",
        ["n_droppers_per_wire = 6", "got 5"],
    ),
    "stagger length": (
        STAGGER_END,
        "0.2, -0.2,  # masts 13-22",
        "layout.stagger",
        ["23 numbers", "n_spans + 1", "got 22"],
    ),
    "stagger magnitude (mm typo)": (
        STAGGER_END,
        "0.2, -200, 0.0,  # masts 13-23",
        "layout.stagger",
        ["entry 22 (mast 22)", "in [-1, 1] m", "-200"],
    ),
    "analysis mast out of range": (
        "analysis_masts = [8, 19]",
        "analysis_masts = [8, 24]",
        "simulation.analysis_masts",
        ["entry 2", "1..23", "got 24"],
    ),
    "analysis masts order": (
        "analysis_masts = [8, 19]",
        "analysis_masts = [19, 8]",
        "simulation.analysis_masts",
        ["first must be < last"],
    ),
    "contact start inside sector": (
        "contact_start_mast = 3 ",
        "contact_start_mast = 8 ",
        "simulation.contact_start_mast",
        ["before the analysis sector", "[8, 19]", "got 8"],
    ),
    "identified spans beyond the spans": (
        "identified_spans = [8, 18]",
        "identified_spans = [8, 23]",
        "identified_spans",
        ["1..22", "got 23"],
    ),
    "identified spans outside the sector": (
        "identified_spans = [8, 18]",
        "identified_spans = [7, 18]",
        "identified_spans",
        ["inside the analysis sector", "spans 8..18"],
    ),
    "identified span past the sector end": (
        "identified_spans = [8, 18]",
        "identified_spans = [8, 19]",  # span 19 lies between masts 19 and 20
        "identified_spans",
        ["inside the analysis sector", "spans 8..18", "got [8, 19]"],
    ),
    "identified spans order": (
        "identified_spans = [8, 18]",
        "identified_spans = [12, 10]",
        "identified_spans",
        ["first must be <= last"],
    ),
    "compression ratio": (
        "compression_ratio = 0.003",
        "compression_ratio = 1.0",
        "dropper.compression_ratio",
        ["in [0, 1)", "got 1"],
    ),
    "presag ratio": (
        "presag_ratio = 0.001",
        "presag_ratio = 0.02",
        "layout.presag_ratio",
        ["in [0, 0.01]", "0.02"],
    ),
    "twin spacing": (
        "twin_spacing = 0.04",
        "twin_spacing = 0.0",
        "layout.twin_spacing",
        ["in (0, 0.5] m"],
    ),
    "steady arm inclination": (
        "inclination_deg = 10.0",
        "inclination_deg = 45.0",
        "steady_arm.inclination_deg",
        ["in (0, 45) deg", "got 45"],
    ),
    "speed": (
        "speed_kmh = 192.0",
        "speed_kmh = 600.0",
        "simulation.speed_kmh",
        ["in (0, 500] km/h", "600"],
    ),
    "time step": (
        "time_step = 5.0e-4",
        "time_step = 0.02",
        "simulation.time_step",
        ["in (0, 0.01] s", "0.02"],
    ),
    "element size": (
        "element_size = 0.5",
        "element_size = 12",
        "simulation.element_size",
        ["in (0, 10] m", "got 12"],
    ),
    "filter above Nyquist": (
        "filter_cutoff_hz = 20.0",
        "filter_cutoff_hz = 2000.0",
        "simulation.filter_cutoff_hz",
        ["Nyquist", "1000 Hz"],
    ),
    "unknown key (typo)": (
        "tension = 12000.0",
        "tenison = 12000.0",
        "contact.tenison",
        ["unknown key", "did you mean 'tension'", "allowed keys"],
    ),
    "unknown span key": (
        SPAN3_N,
        SPAN3_N.replace("n_droppers_per_wire", "n_droppers"),
        "spans[3].n_droppers",
        ["unknown key", "did you mean 'n_droppers_per_wire'"],
    ),
    "anchor heights": (
        "messenger_height = 6.70",
        "messenger_height = 5.0",
        "anchors.messenger_height",
        ["above anchors.contact_height (5.6 m)"],
    ),
    "anchor axial": (
        'axial = "fixed"',
        'axial = "free"',
        "anchors.axial",
        ['"fixed"', "'free'"],
    ),
    "toml syntax": (
        "tension = 12000.0",
        "tension = = 12000.0",
        "syntax",
        ["invalid TOML", "line"],
    ),
}


@pytest.mark.parametrize("old, new, key, fragments", list(BAD.values()), ids=list(BAD))
def test_bad_case_file(tmp_path, old, new, key, fragments):
    path = edited(tmp_path, old, new)
    with pytest.raises(CaseError) as info:
        load_case(path)
    err = info.value
    message = str(err)
    assert err.file == str(path) and err.key == key
    assert message.startswith(f"{path}: {key}: ")
    assert path.name in message
    for fragment in fragments:
        assert fragment in message, message
    assert "\n" not in message and "Traceback" not in message  # one line for the CLI


def test_missing_table(tmp_path):
    text = builtin_text("ca220")
    start = text.index("[supports]")
    end = text.index("\n\n", start)
    path = tmp_path / "no-supports.toml"
    path.write_text(text[:start] + text[end:], encoding="utf-8")
    with pytest.raises(CaseError) as info:
        load_case(path)
    assert str(info.value) == f"{path}: supports: missing table [supports]"


def test_spans_must_be_an_array_of_tables():
    text = builtin_text("ca220-small")
    text = "spans = [1, 2]\n" + text[: text.index("[[spans]]")]
    with pytest.raises(CaseError, match=r"^x\.toml: spans: must be an array of \[\[spans\]\]"):
        parse_case(text, file="x.toml")


def test_bad_small_case_uses_its_own_mast_count(tmp_path):
    path = edited(
        tmp_path, "stagger = [0.0, 0.2, -0.2, 0.2, -0.2, 0.0]", "stagger = [0.0]", "ca220-small"
    )
    with pytest.raises(CaseError, match=r"layout\.stagger: must be 6 numbers"):
        load_case(path)


def test_unknown_name_lists_builtins():
    with pytest.raises(CaseError) as info:
        load_case("ca221")
    message = str(info.value)
    assert message.startswith("ca221: ")
    assert "ca220, ca220-per-wire, ca220-small" in message and "\n" not in message


def test_missing_file_and_directory(tmp_path):
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(CaseError, match="no such case file.*ca220") as info:
        load_case(missing)
    assert str(missing) in str(info.value)
    with pytest.raises(CaseError, match="is a directory"):
        load_case(tmp_path)


def test_not_utf8(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b'name = "\xff"\n')
    with pytest.raises(CaseError, match="not UTF-8"):
        load_case(path)


# ---------------------------------------------------------------------------------------------
# The declarations: each key's type, range and units are declared once, on its field
# ---------------------------------------------------------------------------------------------

NUMERIC_KINDS = ("number", "integer", "numbers", "integers")


def toml_keys(table: dict, path: str = "") -> set[str]:
    """Dotted keys of a parsed TOML document, arrays of tables as ``spans[]``."""
    out = set()
    for k, v in table.items():
        key = f"{path}.{k}" if path else k
        out.add(key)
        if isinstance(v, dict):
            out |= toml_keys(v, key)
        elif isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
            for t in v:
                out |= toml_keys(t, f"{key}[]")
    return out


def test_every_declared_key_has_units_and_a_range():
    keys = declared_keys(Case, EXTRA_KEYS)
    numeric = [(key, d) for key, kind, d in keys if kind in NUMERIC_KINDS]
    # spans 3, messenger 4, contact 4, dropper 4, steady_arm 5, supports 7, anchors 2, layout 5,
    # pantograph 5, simulation 8, top level 2 (identified_spans, gravity)
    assert len(numeric) == 49
    for key, d in numeric:
        assert isinstance(d, NumberSpec), key
        assert d.unit.strip(), f"{key} declares no unit"
        assert d.range.lo is not None or d.range.hi is not None, f"{key} declares no range"
    strings = {key: d for key, kind, d in keys if kind == "string"}
    assert set(strings) == {"name", "anchors.axial", "pantograph.source"}
    assert all(isinstance(d, TextSpec) for d in strings.values())
    assert strings["anchors.axial"].choices == ("fixed",)
    check_schema(Case, EXTRA_KEYS)


def test_declarations_cover_exactly_the_keys_of_the_builtin_case():
    declared = {key for key, _, _ in declared_keys(Case, EXTRA_KEYS)}
    in_file = toml_keys(tomllib.loads(builtin_text("ca220")))
    assert in_file == declared


def test_units_and_ranges_come_from_the_declaration():
    declared = {key: d for key, _, d in declared_keys(Case, EXTRA_KEYS)}
    assert (declared["messenger.EI"].unit, declared["messenger.EI"].range) == (
        "N m^2",
        Range(Bound(0.0, False), None),
    )
    assert declared["spans[].dropper_x"].range == Range(Bound(0.0, False), Bound("length", False))
    assert declared["simulation.analysis_masts"].range == Range(
        Bound(1, True), Bound("n_masts", True), integer=True
    )
    assert declared["dropper.compression_ratio"].unit == DIMENSIONLESS


@dataclasses.dataclass(frozen=True)
class Undeclared:
    length: float


@dataclasses.dataclass(frozen=True)
class BoundBeforeItsName:
    x: tuple[float, ...] = spec("(0, length)", "m")
    length: float = spec("> 0", "m")


@dataclasses.dataclass(frozen=True)
class OptionalWithoutDefault:
    g: float = spec("> 0", "m/s^2", optional=True)


@dataclasses.dataclass(frozen=True)
class IntegerRangeOnFloat:
    mast: float = spec("1..5", "mast number")


@pytest.mark.parametrize(
    "cls, fragment",
    [
        (Undeclared, "Undeclared.length: a number field needs a NumberSpec"),
        (BoundBeforeItsName, "'length' is not defined before this key"),
        (OptionalWithoutDefault, "an optional key needs a default"),
        (IntegerRangeOnFloat, "'a..b' is for integers"),
    ],
)
def test_check_schema_refuses_an_incomplete_declaration(cls, fragment):
    with pytest.raises(SchemaError, match=re.escape(fragment)):
        check_schema(cls)


@dataclasses.dataclass(frozen=True)
class Bay:
    width: float = spec("> 0", "m")
    posts: tuple[float, ...] = spec("[0, width]", "m")
    ends: tuple[int, int] = spec("0..9", "post number", labels=("first", "last"))
    spacing: float = spec("[1, 10]", "m", optional=True, default=2.5)


def test_read_table_on_a_small_declaration():
    bay = read_table(Bay, {"width": 4, "posts": [0, 4], "ends": [1, 2]}, "bay")
    assert bay == Bay(4.0, (0.0, 4.0), (1, 2), 2.5)
    assert isinstance(bay.width, float) and isinstance(bay.ends[0], int)
    with pytest.raises(KeyProblem) as info:
        read_table(Bay, {"width": 4, "posts": [0, 4.5], "ends": [1, 2]}, "bay")
    assert str(info.value) == "bay.posts: entry 2 must be a number in [0, 4] m, got 4.5"
    with pytest.raises(KeyProblem) as info:
        read_table(Bay, {"width": 4, "posts": [], "ends": [1]}, "bay")
    assert str(info.value) == (
        "bay.ends: must be 2 integers [first, last], each (post number) in 0..9, got 1 values"
    )
    with pytest.raises(KeyProblem, match=r"^bay\.spacing: must be a number in \[1, 10\] m, got 0$"):
        read_table(Bay, {"width": 4, "posts": [], "ends": [1, 2], "spacing": 0}, "bay")


def table_headers() -> list[tuple[str, str]]:
    """(dotted path of the new key's table, TOML line after which to insert it) per table."""
    out = [("", "")]
    for key, kind, _ in declared_keys(Case, EXTRA_KEYS):
        if kind == "table":
            out.append((key, f"[{key}]"))
        elif kind == "tables":
            out.append((f"{key}[1]", f"[[{key}]]"))
    return out


@pytest.mark.parametrize("path, header", table_headers(), ids=lambda v: v or "top")
def test_unknown_key_in_each_table_is_refused(tmp_path, path, header):
    text = builtin_text("ca220")
    if header:
        start = text.index(f"\n{header}") + 1
        end = text.index("\n", start) + 1
        text = text[:end] + "cross_section = 1.0\n" + text[end:]
    else:
        text = "cross_section = 1.0\n" + text
    file = tmp_path / "unknown.toml"
    file.write_text(text, encoding="utf-8")
    key = f"{path}.cross_section" if path else "cross_section"
    with pytest.raises(CaseError) as info:
        load_case(file)
    assert info.value.key == key
    assert str(info.value).startswith(f"{file}: {key}: unknown key; ")
    assert "allowed keys: " in str(info.value)


def test_table_list_is_complete():
    paths = [path for path, _ in table_headers()]
    assert paths == [
        "",
        "spans[1]",
        "messenger",
        "contact",
        "dropper",
        "steady_arm",
        "supports",
        "anchors",
        "layout",
        "pantograph",
        "simulation",
    ]


def test_fingerprint_ignores_where_the_case_file_lives(tmp_path):
    """A copy of a case file elsewhere (another checkout) keys the same cached basis; a changed
    value does not."""
    from fem.model import discretize

    text = resources.files("fem.cases").joinpath("ca220-small.toml").read_bytes()
    here = parse_case(text, file="a.toml", source=str(tmp_path / "a" / "ca220-small.toml"))
    there = parse_case(text, file="b.toml", source="/elsewhere/ca220-small.toml")
    assert here.source != there.source
    assert discretize(here).fingerprint() == discretize(there).fingerprint()
    m = here.pantograph.mass
    heavier = dataclasses.replace(
        here, pantograph=dataclasses.replace(here.pantograph, mass=(m[0] * 1.1, *m[1:]))
    )
    assert discretize(heavier).fingerprint() != discretize(here).fingerprint()
