"""Height and lateral surveys of the wires (static data), read from CSV or netCDF.

CSV: optional ``#`` comment lines, then the header ``x,wire,quantity,value,std`` (``std``
optional, as a column or per empty cell: the default std applies). ``x`` in m along the track,
``wire`` one of ``messenger``, ``contact1``, ``contact2``; ``quantity`` ``height`` (z, m) or
``lateral`` (y, m); ``value`` and ``std`` in m. netCDF: variables ``x``, ``wire``, ``quantity``,
``value`` and optionally ``std`` on one dimension (``units`` ``m`` where given). A bad row gives
a :class:`~common.errors.UserError` naming the file, the line and the column.

:class:`SurveyObservation` compares a survey with the forward's static values at the survey
points (``ForwardResult.observables["survey"]``, in the survey's order): no dynamics needed.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from inverse.evaluator import ForwardResult
from inverse.residuals import ResidualBlock

__all__ = [
    "QUANTITIES",
    "WIRES",
    "Survey",
    "SurveyObservation",
    "noisy_survey",
    "read_survey",
    "survey_plan",
    "write_survey_csv",
]

WIRES = ("messenger", "contact1", "contact2")
QUANTITIES = ("height", "lateral")
COLUMNS = ("x", "wire", "quantity", "value", "std")


@dataclass(frozen=True)
class Survey:
    """Survey points: position (m), wire, quantity, measured value (m) and its std (m)."""

    source: str
    x: np.ndarray
    wire: tuple[str, ...]
    quantity: tuple[str, ...]
    value: np.ndarray
    std: np.ndarray

    def __len__(self) -> int:
        return int(self.x.size)

    def points(self) -> list[tuple[float, str, str]]:
        """``(x, wire, quantity)`` of each point, for the forward that predicts them."""
        return [(float(x), w, q) for x, w, q in zip(self.x, self.wire, self.quantity, strict=True)]


def _number(src: str, line: int, col: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"{src}: line {line}: column {col}: not a number: {text!r}") from None
    if not np.isfinite(v):
        raise UserError(f"{src}: line {line}: column {col}: must be finite, got {text!r}")
    return v


def _check_row(src, where, x, wire, quantity, std, x_range) -> None:
    """Validate one row; ``where`` is ``"line N"`` (CSV) or ``"row N"`` (netCDF)."""
    if x_range is not None and not (x_range[0] <= x <= x_range[1]):
        raise UserError(
            f"{src}: {where}: column x: {x:g} m is outside the case "
            f"[{x_range[0]:g}, {x_range[1]:g}] m"
        )
    if wire not in WIRES:
        raise UserError(f"{src}: {where}: column wire: {wire!r} (allowed: {', '.join(WIRES)})")
    if quantity not in QUANTITIES:
        raise UserError(
            f"{src}: {where}: column quantity: {quantity!r} (allowed: {', '.join(QUANTITIES)})"
        )
    if not std > 0:
        raise UserError(f"{src}: {where}: column std: must be > 0 m, got {std:g}")


def _read_csv(path: Path, default_std: float | None, x_range) -> Survey:
    src = str(path)
    with open(path, newline="", encoding="utf-8") as f:
        lines = f.read().splitlines()
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith("#")):
        k += 1
    if k == len(lines):
        raise UserError(f"{src}: no header line (expected x,wire,quantity,value[,std])")
    header = [h.strip() for h in next(csv.reader([lines[k]]))]
    missing = [c for c in COLUMNS[:4] if c not in header]
    unknown = [c for c in header if c not in COLUMNS]
    if missing or unknown:
        raise UserError(
            f"{src}: line {k + 1}: header: needs x,wire,quantity,value[,std]"
            + (f"; missing {','.join(missing)}" if missing else "")
            + (f"; unknown {','.join(unknown)}" if unknown else "")
        )
    col = {c: header.index(c) for c in header}
    xs, wires, quants, values, stds = [], [], [], [], []
    for i, row in enumerate(csv.reader(lines[k + 1 :]), start=k + 2):
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if len(row) != len(header):
            raise UserError(f"{src}: line {i}: has {len(row)} columns, the header {len(header)}")
        cell = {c: row[j].strip() for c, j in col.items()}
        x = _number(src, i, "x", cell["x"])
        value = _number(src, i, "value", cell["value"])
        if cell.get("std", "") == "":
            if default_std is None:
                raise UserError(f"{src}: line {i}: column std: empty and no default (--survey-std)")
            std = float(default_std)
        else:
            std = _number(src, i, "std", cell["std"])
        _check_row(src, f"line {i}", x, cell["wire"], cell["quantity"], std, x_range)
        xs.append(x)
        wires.append(cell["wire"])
        quants.append(cell["quantity"])
        values.append(value)
        stds.append(std)
    if not xs:
        raise UserError(f"{src}: no survey rows after the header")
    return Survey(src, np.array(xs), tuple(wires), tuple(quants), np.array(values), np.array(stds))


def _read_netcdf(path: Path, default_std: float | None, x_range) -> Survey:
    import xarray as xr

    src = str(path)
    try:
        ds = xr.open_dataset(path)
    except (OSError, ValueError) as e:
        raise UserError(f"{src}: cannot read as netCDF: {e}") from None
    with ds:
        for v in COLUMNS[:4]:
            if v not in ds.variables:
                raise UserError(f"{src}: needs a variable {v!r} (x, wire, quantity, value[, std])")
        for v in ("x", "value", "std"):
            if v in ds.variables and ds[v].attrs.get("units", "m") not in ("m", "metre", "meter"):
                raise UserError(f"{src}: {v}: units must be 'm', got {ds[v].attrs['units']!r}")
        x = np.asarray(ds["x"].values, dtype=float).ravel()
        value = np.asarray(ds["value"].values, dtype=float).ravel()
        wire = [w.decode() if isinstance(w, bytes) else str(w) for w in ds["wire"].values.ravel()]
        qty = [
            q.decode() if isinstance(q, bytes) else str(q) for q in ds["quantity"].values.ravel()
        ]
        std = (
            np.asarray(ds["std"].values, dtype=float).ravel()
            if "std" in ds.variables
            else np.full(x.size, np.nan)
        )
    if not (x.size == value.size == len(wire) == len(qty) == std.size):
        raise UserError(f"{src}: x, wire, quantity, value and std must have the same length")
    for i in range(x.size):
        if np.isnan(std[i]):
            if default_std is None:
                raise UserError(
                    f"{src}: row {i}: column std: missing and no default (--survey-std)"
                )
            std[i] = default_std
        for name, v in (("x", x[i]), ("value", value[i])):
            if not np.isfinite(v):
                raise UserError(f"{src}: row {i}: column {name}: must be finite, got {v}")
        _check_row(src, f"row {i}", x[i], wire[i], qty[i], std[i], x_range)
    return Survey(src, x, tuple(wire), tuple(qty), value, std)


def read_survey(
    path: str | os.PathLike,
    default_std: float | None = None,
    x_range: tuple[float, float] | None = None,
) -> Survey:
    """Read a survey file (``.csv`` or netCDF ``.nc``).

    default_std : m, std of rows without one (``--survey-std``); None = every row needs one.
    x_range : (x0, x1) m, the case's extent; rows outside are refused.
    """
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: survey file not found")
    if default_std is not None and not default_std > 0:
        raise UserError(f"--survey-std: must be > 0 m, got {default_std}")
    if p.suffix.lower() in (".nc", ".nc4", ".netcdf"):
        return _read_netcdf(p, default_std, x_range)
    return _read_csv(p, default_std, x_range)


def write_survey_csv(path: str | os.PathLike, survey: Survey) -> None:
    """Write ``survey`` as CSV (header ``x,wire,quantity,value,std``; values in m)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for x, wire, q, v, s in zip(
            survey.x, survey.wire, survey.quantity, survey.value, survey.std, strict=True
        ):
            w.writerow([repr(float(x)), wire, q, repr(float(v)), repr(float(s))])
    os.replace(tmp, p)


def survey_plan(spec: str, mast_x, dropper_x, x_range: tuple[float, float] | None = None):
    """Survey points ``[(x, wire, quantity), ...]`` of a ``--survey`` spec.

    spec : ``droppers`` (both contact wires' height at every dropper position), ``masts``
        (at each mast: both contact wires' height and lateral position, messenger height),
        ``masts+midspan`` (masts, plus both contact wires' height at mid-span), ``every:DX``
        (both contact wires' height every DX m), ``none``.
    mast_x, dropper_x : m; x_range : (x0, x1) m, points outside are dropped (default: the
        masts' extent).
    """
    mast_x = np.sort(np.asarray(mast_x, dtype=float))
    lo, hi = x_range if x_range is not None else (float(mast_x[0]), float(mast_x[-1]))
    wires = ("contact1", "contact2")

    def heights(xs):
        return [(float(x), w, "height") for x in xs for w in wires]

    def at_masts():
        out = []
        for x in mast_x:
            out += [(float(x), w, q) for w in wires for q in QUANTITIES]
            out.append((float(x), "messenger", "height"))
        return out

    spec = spec.strip()
    if spec == "none":
        pts = []
    elif spec == "droppers":
        pts = heights(np.unique(np.asarray(dropper_x, dtype=float)))
    elif spec == "masts":
        pts = at_masts()
    elif spec == "masts+midspan":
        pts = at_masts() + heights(0.5 * (mast_x[1:] + mast_x[:-1]))
    elif spec.startswith("every:"):
        try:
            dx = float(spec[6:])
        except ValueError:
            dx = -1.0
        if not dx > 0:
            raise UserError(f"--survey: every:DX needs DX > 0 m, got {spec[6:]!r}")
        pts = heights(np.arange(lo, hi + 1e-9, dx))
    else:
        raise UserError(
            f"--survey: {spec!r} (allowed: droppers, masts, masts+midspan, every:DX, none)"
        )
    return [p for p in pts if lo <= p[0] <= hi]


def noisy_survey(source: str, points, values, std: float, seed: int) -> Survey:
    """A survey of ``values`` (m) at ``points`` with seeded Gaussian noise of ``std`` (m)."""
    if not std > 0:
        raise UserError(f"--survey-std: must be > 0 m, got {std}")
    v = np.asarray(values, dtype=float)
    noise = np.random.default_rng(seed).normal(0.0, std, v.size)
    return Survey(
        source,
        np.array([p[0] for p in points], dtype=float),
        tuple(p[1] for p in points),
        tuple(p[2] for p in points),
        v + noise,
        np.full(v.size, float(std)),
    )


class SurveyObservation:
    """A survey as an observation: static values at the survey points, no nuisance.

    The forward returns ``observables[key]`` (m), one value per survey point in order.
    """

    dynamic = False
    nuisances = ()

    def __init__(self, survey: Survey, key: str = "survey"):
        self.survey = survey
        self.name = f"survey:{Path(survey.source).name}"
        self.key = key
        self.blocks = (ResidualBlock(self.name, "m", survey.x, survey.value, survey.std),)

    def predict(self, result: ForwardResult, nuisance: np.ndarray) -> np.ndarray:
        v = result.observables.get(self.key)
        if v is None:
            raise ValueError(f"{self.name}: the forward returned no observable {self.key!r}")
        v = np.asarray(v, dtype=float)
        if v.shape != (len(self.survey),):
            raise ValueError(
                f"{self.name}: forward gave {v.shape} values for {len(self.survey)} points"
            )
        return v

    def nuisance_jacobian(self, result: ForwardResult, nuisance: np.ndarray) -> np.ndarray:
        return np.zeros((len(self.survey), 0))
