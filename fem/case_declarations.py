"""The declarations of a case file's keys: each dataclass field's range, units and
options (:func:`spec`, :func:`string`, :func:`tables`, :func:`given`), the range texts
they parse, and the errors reading raises (:mod:`fem.case_schema` reads a table with them)."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Bound",
    "Check",
    "Count",
    "DIMENSIONLESS",
    "KeyProblem",
    "NumberSpec",
    "Range",
    "SchemaError",
    "TablesSpec",
    "TextSpec",
    "declare",
    "given",
    "spec",
    "string",
    "tables",
]

DIMENSIONLESS = "-"
"""The unit of a dimensionless number; error messages leave it out."""

_METADATA_KEY = "case_schema"


class KeyProblem(Exception):
    """A problem with one key of a document: its dotted path and what is wrong (one line)."""

    def __init__(self, key: str, problem: str):
        self.key, self.problem = key, " ".join(problem.split())
        super().__init__(f"{self.key}: {self.problem}")


class SchemaError(TypeError):
    """A declaration is incomplete or inconsistent (a programming error, not a user error)."""


# --------------------------------------------------------------------------------------------
# Ranges
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Bound:
    """One end of a range: a number, or a name resolved when the document is read."""

    value: float | str
    inclusive: bool

    def resolve(self, names: Mapping[str, float]) -> float:
        if isinstance(self.value, str):
            if self.value not in names:
                raise SchemaError(f"range bound {self.value!r} is not defined where it is used")
            return names[self.value]
        return self.value


_IDENTIFIER = re.compile(r"[A-Za-z_]\w*")
_ONE_SIDED = re.compile(r"(>=|>|<=|<)\s*(\S+)")
_INTERVAL = re.compile(r"([\[(])\s*([^,\s]+)\s*,\s*([^\])\s]+)\s*([\])])")
_INTEGERS = re.compile(r"(\S+?)\s*\.\.\s*(\S+)")


def _parse_bound(text: str, inclusive: bool, integer: bool) -> Bound:
    if _IDENTIFIER.fullmatch(text) and text not in ("inf", "nan"):
        return Bound(text, inclusive)
    try:
        value: float = int(text) if integer else float(text)
    except ValueError:
        raise SchemaError(f"range bound {text!r} is neither a number nor a name") from None
    return Bound(value, inclusive)


@dataclass(frozen=True)
class Range:
    """Allowed values: ``lo``/``hi`` (None: unbounded); ``integer`` for the ``a..b`` form."""

    lo: Bound | None
    hi: Bound | None
    integer: bool = False

    @classmethod
    def parse(cls, text: str) -> Range:
        """Parse ``"> 0"``, ``"[0, 1)"``, ``"1..n_masts"`` and the like."""
        text = text.strip()
        if m := _ONE_SIDED.fullmatch(text):
            op, b = m.groups()
            bound = _parse_bound(b, op.endswith("="), False)
            return cls(bound, None) if op.startswith(">") else cls(None, bound)
        if m := _INTERVAL.fullmatch(text):
            lo_br, lo, hi, hi_br = m.groups()
            return cls(_parse_bound(lo, lo_br == "[", False), _parse_bound(hi, hi_br == "]", False))
        if m := _INTEGERS.fullmatch(text):
            lo, hi = m.groups()
            return cls(_parse_bound(lo, True, True), _parse_bound(hi, True, True), integer=True)
        raise SchemaError(f"cannot read range {text!r}: use '> 0', '[0, 1)' or '1..n'")

    def names(self) -> tuple[str, ...]:
        """The names among the bounds (resolved when reading)."""
        return tuple(b.value for b in (self.lo, self.hi) if b and isinstance(b.value, str))

    def resolve(self, names: Mapping[str, float]) -> Range:
        """This range with every named bound replaced by its value."""

        def fix(b: Bound | None) -> Bound | None:
            return None if b is None else Bound(b.resolve(names), b.inclusive)

        return Range(fix(self.lo), fix(self.hi), self.integer)

    def contains(self, x: float) -> bool:
        lo, hi = self.lo, self.hi
        if lo is not None and (x < lo.value or (x == lo.value and not lo.inclusive)):
            return False
        return not (hi is not None and (x > hi.value or (x == hi.value and not hi.inclusive)))

    def describe(self) -> str:
        """``"> 0"``, ``"in (0, 45)"``, ``"in 1..23"`` (a resolved range)."""
        lo, hi = self.lo, self.hi
        if self.integer and lo is not None and hi is not None:
            return f"in {_fmt(lo.value)}..{_fmt(hi.value)}"
        if hi is None and lo is not None:
            return f"{'>=' if lo.inclusive else '>'} {_fmt(lo.value)}"
        if lo is None and hi is not None:
            return f"{'<=' if hi.inclusive else '<'} {_fmt(hi.value)}"
        if lo is None or hi is None:
            return "any value"
        return (
            f"in {'[' if lo.inclusive else '('}{_fmt(lo.value)}, "
            f"{_fmt(hi.value)}{']' if hi.inclusive else ')'}"
        )


def _fmt(x: float | str) -> str:
    return x if isinstance(x, str) else f"{x:g}"


# --------------------------------------------------------------------------------------------
# Declarations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NumberSpec:
    """Range and units of a number, an integer, or a list of them.

    ``unit`` is written after a number's range (``> 0 N``; :data:`DIMENSIONLESS` is left out)
    and in brackets before an integer's (``an integer (mast number) in 1..23``). ``length`` is
    the name of a list's length when the annotation does not fix it; ``each`` says what one
    entry stands for (``"mast"``: entry 2 is "entry 2 (mast 2)"); ``labels`` name the entries
    of a fixed-length list (``("first", "last")``). ``optional``: the key may be left out of the
    file, and the field's default is used.
    """

    range: Range
    unit: str
    length: str | None = None
    each: str = ""
    labels: tuple[str, ...] = ()
    optional: bool = False

    def names(self) -> tuple[str, ...]:
        return self.range.names() + ((self.length,) if self.length else ())


@dataclass(frozen=True)
class TextSpec:
    """A non-empty string, or one of ``choices``."""

    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class Count:
    """A name an array of tables defines for what follows: its number of tables + ``offset``."""

    name: str
    offset: int
    meaning: str  # how a list length of this name is explained, e.g. "n_spans + 1"


@dataclass(frozen=True)
class TablesSpec:
    """An array of tables: at least ``at_least`` of them; defines the ``counts`` after it."""

    at_least: int = 1
    counts: tuple[Count, ...] = ()


@dataclass(frozen=True)
class _Given:
    """Set by the loader (``read_table(..., given=...)``), never read from the document."""


def declare(
    range: str,
    unit: str,
    *,
    length: str | None = None,
    each: str = "",
    labels: tuple[str, ...] = (),
    optional: bool = False,
) -> NumberSpec:
    """The declaration of a number, an integer or a list of them (see :class:`NumberSpec`)."""
    return NumberSpec(Range.parse(range), unit, length, each, tuple(labels), optional)


def spec(range: str, unit: str, *, default: Any = dataclasses.MISSING, **options: Any) -> Any:
    """A dataclass field holding a number, an integer or a list of them, with its declaration.

    Example: ``EA: float = spec("> 0", "N")``. ``options`` are those of :func:`declare`.
    ``default`` is the dataclass default (for code that builds the dataclass); the file may
    leave the key out only if ``optional=True``.
    """
    declared = declare(range, unit, **options)
    return dataclasses.field(default=default, metadata={_METADATA_KEY: declared})


def string(*choices: str) -> Any:
    """A dataclass field holding a non-empty string, or one of ``choices``."""
    return dataclasses.field(metadata={_METADATA_KEY: TextSpec(tuple(choices))})


def tables(at_least: int = 1, counts: tuple[Count, ...] = ()) -> Any:
    """A dataclass field holding an array of tables (``tuple[<dataclass>, ...]``)."""
    return dataclasses.field(metadata={_METADATA_KEY: TablesSpec(at_least, tuple(counts))})


def given() -> Any:
    """A dataclass field the loader sets (``read_table(..., given={name: value})``)."""
    return dataclasses.field(metadata={_METADATA_KEY: _Given()})


Check = Callable[[Mapping[str, Any], str], None]
"""A cross-field check: (the table's values by key, the table's dotted path); raises KeyProblem."""
