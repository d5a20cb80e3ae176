"""Read a TOML table into a frozen dataclass from one declaration per key.

Each dataclass field says once what its TOML key holds:

- its type is the field's annotation: ``float`` (a number), ``int`` (an integer), ``str``,
  ``tuple[float, ...]`` (a list of numbers), ``tuple[float, float, float]`` (exactly three),
  ``tuple[int, int]``, a dataclass (a sub-table) or ``tuple[<dataclass>, ...]`` (an array of
  tables);
- its allowed range and units are the field's default, built by :func:`spec` (numbers and
  integers), :func:`string` (strings), :func:`tables` (arrays of tables) or :func:`given`
  (set by the loader, not read from the file). Sub-table fields need no declaration.

Range texts: ``"> 0"``, ``">= 0"``, ``"<= 1"``, ``"(0, 45)"``, ``"[0, 1)"``, ``"(0, 500]"`` for
numbers and ``"1..n_masts"`` (inclusive) for integers. A bound may be a name instead of a number:
an earlier number of the same table (``"(0, length)"``) or a count that an earlier array of
tables defines (``"1..n_masts"``). A list length may be such a count, too.

:func:`read_table` validates one table against those declarations: unknown keys (with a "did you
mean" hint), missing keys, wrong types, out-of-range values and list lengths; then it runs the
cross-field checks the caller passes for that dataclass. Every problem is raised as a
:class:`KeyProblem` naming the dotted key (``spans[3].dropper_x``, indices from 1) and what is
allowed; the caller adds the file name.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fem.case_declarations import (
    _METADATA_KEY,
    DIMENSIONLESS,
    Check,
    KeyProblem,
    NumberSpec,
    SchemaError,
    TablesSpec,
    TextSpec,
    _Given,
)

__all__ = ["check_schema", "declared_keys", "read_table", "show"]


# --------------------------------------------------------------------------------------------
# Rules: what each field's annotation and declaration mean
# --------------------------------------------------------------------------------------------

_SCALARS = {float: "number", int: "integer"}
_LISTS = {float: "numbers", int: "integers"}


@dataclass(frozen=True)
class _Rule:
    name: str
    kind: str  # number integer numbers integers string table tables given
    declared: Any  # NumberSpec | TextSpec | TablesSpec | _Given | None
    item: type | None = None  # the dataclass of a table or of an array of tables
    size: int | None = None  # the fixed length of a list (from its annotation)


def _rule(name: str, annotation: Any, declared: Any, where: str) -> _Rule:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if isinstance(declared, _Given):
        return _Rule(name, "given", declared)
    if annotation in _SCALARS:
        rule = _Rule(name, _SCALARS[annotation], declared)
    elif annotation is str:
        rule = _Rule(name, "string", declared)
    elif dataclasses.is_dataclass(annotation):
        rule = _Rule(name, "table", declared, item=annotation)
    elif origin is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in _LISTS:
        rule = _Rule(name, _LISTS[args[0]], declared)
    elif origin is tuple and args and all(a is args[0] for a in args) and args[0] in _LISTS:
        rule = _Rule(name, _LISTS[args[0]], declared, size=len(args))
    elif (
        origin is tuple
        and len(args) == 2
        and args[1] is Ellipsis
        and dataclasses.is_dataclass(args[0])
    ):
        rule = _Rule(name, "tables", declared, item=args[0])
    else:
        raise SchemaError(f"{where}: cannot read a TOML value into annotation {annotation!r}")
    wanted = {
        "number": NumberSpec,
        "integer": NumberSpec,
        "numbers": NumberSpec,
        "integers": NumberSpec,
        "string": TextSpec,
        "table": type(None),
        "tables": TablesSpec,
    }[rule.kind]
    if not isinstance(declared, wanted):
        need = "no declaration" if wanted is type(None) else f"a {wanted.__name__}"
        raise SchemaError(f"{where}: a {rule.kind} field needs {need}, has {declared!r}")
    if isinstance(declared, NumberSpec):
        is_list = rule.kind in ("numbers", "integers")
        if declared.range.integer and rule.kind not in ("integer", "integers"):
            raise SchemaError(f"{where}: the range 'a..b' is for integers")
        if (declared.length or declared.each) and not is_list:
            raise SchemaError(f"{where}: length and each are for lists")
        if declared.length and rule.size is not None:
            raise SchemaError(f"{where}: the annotation already fixes the length")
        if declared.labels and len(declared.labels) != rule.size:
            raise SchemaError(f"{where}: {len(declared.labels)} labels for {rule.size} entries")
    return rule


@functools.cache
def _rules(cls: type) -> tuple[_Rule, ...]:
    """The rules of a dataclass's fields, in declaration (and reading) order."""
    if not dataclasses.is_dataclass(cls):
        raise SchemaError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        where = f"{cls.__name__}.{f.name}"
        declared = f.metadata.get(_METADATA_KEY)
        rule = _rule(f.name, hints[f.name], declared, where)
        optional = isinstance(declared, NumberSpec) and declared.optional
        if optional and f.default is dataclasses.MISSING:
            raise SchemaError(f"{where}: an optional key needs a default")
        out.append(rule)
    return tuple(out)


def _extra_rules(cls: type, extra_keys: Mapping[type, Mapping[str, tuple]]) -> tuple[_Rule, ...]:
    out = []
    for name, (annotation, declared) in extra_keys.get(cls, {}).items():
        rule = _rule(name, annotation, declared, f"{cls.__name__} extra key {name}")
        if rule.kind not in ("number", "integer", "numbers", "integers"):
            raise SchemaError(f"{cls.__name__} extra key {name}: must be numeric")
        out.append(rule)
    return tuple(out)


def check_schema(cls: type, extra_keys: Mapping[type, Mapping[str, tuple]] | None = None) -> None:
    """Raise SchemaError unless every field reachable from ``cls`` is fully declared.

    Also checks that every named bound or length is defined before it is used (an earlier
    number of the same or an enclosing table, or a count of an earlier array of tables).
    """
    _check(cls, extra_keys or {}, frozenset(), cls.__name__)


def _check(cls: type, extra_keys: Mapping, scope: frozenset[str], where: str) -> None:
    names = set(scope)
    for rule in _rules(cls) + _extra_rules(cls, extra_keys):
        here = f"{where}.{rule.name}"
        if isinstance(rule.declared, NumberSpec):
            for name in rule.declared.names():
                if name not in names:
                    raise SchemaError(f"{here}: {name!r} is not defined before this key")
            if rule.kind in ("number", "integer"):
                names.add(rule.name)
        elif rule.kind == "table":
            _check(rule.item, extra_keys, frozenset(names), here)
        elif rule.kind == "tables":
            _check(rule.item, extra_keys, frozenset(names), f"{here}[]")
            names |= {count.name for count in rule.declared.counts}


def declared_keys(
    cls: type, extra_keys: Mapping[type, Mapping[str, tuple]] | None = None, path: str = ""
) -> list[tuple[str, str, Any]]:
    """Every key a document may hold: (dotted path, kind, declaration), arrays as ``spans[]``."""
    out: list[tuple[str, str, Any]] = []
    for rule in _rules(cls) + _extra_rules(cls, extra_keys or {}):
        key = _dotted(path, rule.name)
        if rule.kind == "given":
            continue
        out.append((key, rule.kind, rule.declared))
        if rule.kind == "table":
            out += declared_keys(rule.item, extra_keys, key)
        elif rule.kind == "tables":
            out += declared_keys(rule.item, extra_keys, f"{key}[]")
    return out


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def show(value: Any) -> str:
    """A short one-line description of a TOML value for error messages."""
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        shown = f"{value:.10g}"
        return shown + ".0" if shown.lstrip("-").isdigit() else shown
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"string {shown!r}"
    if isinstance(value, list):
        return f"a list of {len(value)} values"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _dotted(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def read_table(
    cls: type,
    table: Mapping[str, Any],
    path: str = "",
    *,
    checks: Mapping[type, tuple[Check, ...]] | None = None,
    extra_keys: Mapping[type, Mapping[str, tuple[Any, NumberSpec]]] | None = None,
    given: Mapping[str, Any] | None = None,
) -> Any:
    """Validate the TOML ``table`` (at dotted ``path``; ``""`` for a document) into ``cls``.

    Parameters
    ----------
    cls
        A dataclass whose fields are declared with :func:`spec`, :func:`string`, :func:`tables`,
        :func:`given`, or are sub-table dataclasses.
    table
        The parsed TOML table.
    checks
        Cross-field checks per dataclass, run in order after the table's keys are read.
    extra_keys
        Keys a table may hold that are no field, per dataclass: ``{name: (annotation,
        declare(...))}``; they are validated, optional, and passed to the checks only.
    given
        Values of the :func:`given` fields of ``cls``.

    Raises
    ------
    KeyProblem
        At the first problem, naming the dotted key and what is allowed.
    """
    reader = _Reader(checks or {}, extra_keys or {})
    return reader.table_into(cls, table, path, _Scope({}, {}), given or {})


@dataclass(frozen=True)
class _Scope:
    """The names a range or a list length may use: values, and how counts are explained."""

    values: dict[str, float]
    meanings: dict[str, str]

    def child(self) -> _Scope:
        return _Scope(dict(self.values), dict(self.meanings))


class _Reader:
    def __init__(self, checks: Mapping, extra_keys: Mapping):
        self.checks, self.extra_keys = checks, extra_keys

    def table_into(
        self, cls: type, tab: Mapping, path: str, scope: _Scope, given: Mapping[str, Any]
    ) -> Any:
        rules = _rules(cls)
        extras = _extra_rules(cls, self.extra_keys)
        self.known(tab, path, tuple(r.name for r in rules + extras if r.kind != "given"))
        scope = scope.child()
        values: dict[str, Any] = {}
        for rule in rules + extras:
            if rule.kind == "given":
                values[rule.name] = given[rule.name]
                continue
            key = _dotted(path, rule.name)
            if rule.name not in tab:
                optional = isinstance(rule.declared, NumberSpec) and rule.declared.optional
                if optional or rule in extras:
                    continue
                if rule.kind == "table":
                    raise KeyProblem(key, f"missing table [{key}]")
                raise KeyProblem(key, f"missing key; must be {self.expected(rule, key, scope)}")
            value = self.value(rule, tab[rule.name], key, scope)
            values[rule.name] = value
            if rule.kind in ("number", "integer"):
                scope.values[rule.name] = value
            elif rule.kind == "tables":
                for count in rule.declared.counts:
                    scope.values[count.name] = len(value) + count.offset
                    scope.meanings[count.name] = count.meaning
        for check in self.checks.get(cls, ()):
            check(values, path)
        return cls(**{r.name: values[r.name] for r in rules if r.name in values})

    def known(self, tab: Mapping, path: str, allowed: tuple[str, ...]) -> None:
        for k in tab:
            if k not in allowed:
                close = [a for a in allowed if a.startswith(k) or k.startswith(a)]
                close = close or difflib.get_close_matches(k, allowed, n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                raise KeyProblem(
                    _dotted(path, k), f"unknown key; {hint}allowed keys: {', '.join(allowed)}"
                )

    # -- what a key must hold ----------------------------------------------------------------

    def expected(self, rule: _Rule, key: str, scope: _Scope) -> str:
        """What the key must hold, e.g. "a number > 0 N" or "3 numbers >= 0 N s/m"."""
        d = rule.declared
        if rule.kind == "string":
            return f'the string "{d.choices[0]}"' if len(d.choices) == 1 else _text_rule(d)
        if rule.kind == "tables":
            least = "one" if d.at_least == 1 else str(d.at_least)
            return f"an array of [[{key}]] tables (at least {least})"
        if rule.kind == "number":
            return f"a number {self.allowed(rule, scope)}"
        if rule.kind == "integer":
            return f"an integer {self.allowed(rule, scope)}"
        word = "numbers" if rule.kind == "numbers" else "integers"
        n = self.length(rule, scope)
        if n is None:
            count = f"a list of {word}"
        elif d.length:
            per = f"one per {d.each}, " if d.each else ""
            count = f"{n} {word} ({per}{scope.meanings.get(d.length, d.length)})"
        else:
            count = f"{n} {word}"
        labels = f" [{', '.join(d.labels)}], each" if d.labels else ""
        return f"{count}{labels} {self.allowed(rule, scope)}"

    def allowed(self, rule: _Rule, scope: _Scope) -> str:
        """One value's range and unit: "> 0 N", "in [0, 1)", "(mast number) in 1..23"."""
        d = rule.declared
        rng = d.range.resolve(scope.values).describe()
        if rule.kind in ("number", "numbers"):
            return rng if d.unit == DIMENSIONLESS else f"{rng} {d.unit}"
        return f"({d.unit}) {rng}"

    def length(self, rule: _Rule, scope: _Scope) -> int | None:
        if rule.declared.length:
            return scope.values[rule.declared.length]
        return rule.size

    # -- values ------------------------------------------------------------------------------

    def value(self, rule: _Rule, v: Any, key: str, scope: _Scope) -> Any:
        kind = rule.kind
        if kind == "table":
            if not isinstance(v, dict):
                raise KeyProblem(key, f"must be a table [{key}], got {show(v)}")
            return self.table_into(rule.item, v, key, scope, {})
        if kind == "tables":
            ok = isinstance(v, list) and len(v) >= rule.declared.at_least
            if not ok or not all(isinstance(t, dict) for t in v):
                raise KeyProblem(key, f"must be {self.expected(rule, key, scope)}, got {show(v)}")
            return tuple(
                self.table_into(rule.item, t, f"{key}[{i}]", scope, {}) for i, t in enumerate(v, 1)
            )
        if kind == "string":
            return _string(rule.declared, v, key)
        if kind in ("number", "integer"):
            return self.scalar(rule, v, key, scope, "")
        expected = self.expected(rule, key, scope)
        if not isinstance(v, list):
            raise KeyProblem(key, f"must be {expected}, got {show(v)}")
        n = self.length(rule, scope)
        if n is not None and len(v) != n:
            raise KeyProblem(key, f"must be {expected}, got {len(v)} values")
        each = rule.declared.each
        return tuple(
            self.scalar(rule, x, key, scope, f"entry {i}{f' ({each} {i})' if each else ''} ")
            for i, x in enumerate(v, 1)
        )

    def scalar(self, rule: _Rule, v: Any, key: str, scope: _Scope, entry: str) -> float | int:
        rng = rule.declared.range.resolve(scope.values)
        integer = rule.kind in ("integer", "integers")
        must = f"{entry}must be {'an integer' if integer else 'a number'} "
        must += f"{self.allowed(rule, scope)}, got {show(v)}"
        if integer:
            if isinstance(v, bool) or not isinstance(v, int) or not rng.contains(v):
                raise KeyProblem(key, must)
            return v
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise KeyProblem(key, must)
        x = float(v)
        if not math.isfinite(x) or not rng.contains(x):
            raise KeyProblem(key, must)
        return x


def _text_rule(d: TextSpec) -> str:
    if not d.choices:
        return "a non-empty string"
    return "one of " + ", ".join(f'"{c}"' for c in d.choices)


def _string(d: TextSpec, v: Any, key: str) -> str:
    if d.choices:
        if v not in d.choices:
            if len(d.choices) == 1:
                allowed = f'"{d.choices[0]}" (the only supported value)'
            else:
                allowed = _text_rule(d)
            raise KeyProblem(key, f"must be {allowed}, got {show(v)}")
        return v
    if not isinstance(v, str) or not v.strip():
        raise KeyProblem(key, f"must be a non-empty string, got {show(v)}")
    return v
