"""The reference (measured or synthetic) contact force record, read and put on the model grid.

Accepted files:

- netCDF: a variable ``contact_force_filtered`` (preferred) or ``contact_force`` with a ``units``
  attribute ``N`` (``newton`` accepted), on a coordinate ``x`` (m along the track) or ``time``
  (s, converted with ``x = x_at_t0 + v t``). Speed: attribute ``speed_kmh`` (km/h) or ``speed``
  (m/s), or a variable ``speed`` with units ``m/s`` or ``km/h``.
- CSV: a header row with ``x`` or ``time`` and ``contact_force`` (N); comment lines before it may
  state ``# speed_kmh = 192``, ``# speed = 53.33`` (m/s) and ``# units = N``.

A force in kN is refused (convert it to N, i.e. multiply by 1000, and set units to 'N').
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError

__all__ = ["Reference", "RawRecord", "load_reference", "read_record", "SPEED_TOLERANCE_KMH"]

SPEED_TOLERANCE_KMH = 0.5
_N_UNITS = {"n", "newton", "newtons"}


@dataclass(frozen=True)
class RawRecord:
    """A record as read: samples by position (m) or time (s), force (N), speed (m/s or None)."""

    source: str
    coord: str  # "x" or "time"
    values: np.ndarray  # (n,) m or s, increasing
    force: np.ndarray  # (n,) N
    speed: float | None  # m/s


@dataclass(frozen=True)
class Reference:
    """The reference contact force on the simulation grid.

    Attributes
    ----------
    x : (n_samples,) sample positions along the track (m), the forward's grid.
    force : (n_samples,) reference filtered contact force (N); NaN outside the record.
    sector : (x0, x1) analysis sector (m); the global ErrorFc window.
    speed : pantograph speed (m/s).
    source : file name (or a label).
    """

    x: np.ndarray
    force: np.ndarray
    sector: tuple[float, float]
    speed: float
    source: str = "<array>"

    @property
    def fingerprint(self) -> str:
        """sha256 of the grid, force, sector and speed (identifies the run for resume)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.x, dtype=float).tobytes())
        h.update(np.nan_to_num(np.ascontiguousarray(self.force, dtype=float), nan=-1e300).tobytes())
        h.update(np.array([*self.sector, self.speed], dtype=float).tobytes())
        return h.hexdigest()


def _speed_from_attr(src: str, name: str, value, units: str | None) -> float:
    try:
        v = float(np.asarray(value).ravel()[0])
    except (TypeError, ValueError, IndexError):
        raise UserError(f"{src}: {name}: speed must be a number, got {value!r}") from None
    u = (units or "").strip().lower().replace(" ", "")
    if name.endswith("_kmh") or u in ("km/h", "kmh", "km h-1", "kmh-1", "km.h-1"):
        return v / 3.6
    if u in ("", "m/s", "ms-1", "m.s-1", "ms^-1"):
        return v
    raise UserError(f"{src}: {name}: units must be 'm/s' or 'km/h', got {units!r}")


def _check_units(src: str, field: str, units: str | None) -> None:
    if units is None:
        return
    u = str(units).strip().lower()
    if u in _N_UNITS:
        return
    if u in ("kn", "kilonewton", "kilonewtons"):
        raise UserError(
            f"{src}: {field}: units are {units!r}; the contact force must be in N "
            "(multiply by 1000 and set units to 'N')"
        )
    raise UserError(f"{src}: {field}: units must be 'N' (or 'newton'), got {units!r}")


def _read_netcdf(path: Path) -> RawRecord:
    import xarray as xr

    src = str(path)
    try:
        ds = xr.open_dataset(path, decode_times=False)
    except (OSError, ValueError) as e:
        raise UserError(f"{src}: cannot read as netCDF: {e}") from None
    with ds:
        for var in ("contact_force_filtered", "contact_force"):
            if var in ds:
                break
        else:
            raise UserError(f"{src}: needs a variable 'contact_force_filtered' or 'contact_force'")
        da = ds[var]
        if "units" not in da.attrs:
            raise UserError(f"{src}: {var}: missing 'units' attribute (must be 'N')")
        _check_units(src, var, da.attrs["units"])
        if da.ndim != 1:
            raise UserError(f"{src}: {var}: must be one-dimensional, has dims {da.dims}")
        dim = da.dims[0]
        coord = None
        for c in ("x", "time"):
            if c in ds.variables and ds[c].dims == (dim,):
                coord = c
                break
        if coord is None:
            raise UserError(f"{src}: {var}: needs a coordinate 'x' (m) or 'time' (s) along {dim}")
        values = np.asarray(ds[coord].values, dtype=float)
        cu = ds[coord].attrs.get("units")
        if coord == "x" and cu not in (None, "m", "meter", "metre"):
            raise UserError(f"{src}: x: units must be 'm', got {cu!r}")
        if coord == "time" and cu not in (None, "s", "second", "seconds"):
            raise UserError(f"{src}: time: units must be 's', got {cu!r}")
        speed = None
        if "speed_kmh" in ds.attrs:
            speed = _speed_from_attr(src, "speed_kmh", ds.attrs["speed_kmh"], "km/h")
        elif "speed" in ds.attrs:
            speed = _speed_from_attr(src, "speed", ds.attrs["speed"], "m/s")
        elif "speed" in ds.variables:
            speed = _speed_from_attr(
                src, "speed", ds["speed"].values, ds["speed"].attrs.get("units")
            )
        return RawRecord(src, coord, values, np.asarray(da.values, dtype=float), speed)


def _csv_numbers(src: str, line: int, row: str, header: list[str]) -> list[float]:
    """The numbers of one CSV row; a bad cell is an error naming its line and column."""
    cells = [c.strip() for c in row.split(",")]
    if len(cells) != len(header):
        raise UserError(
            f"{src}: line {line}: {len(cells)} cells, the header has {len(header)} ({header})"
        )
    out = []
    for name, cell in zip(header, cells, strict=True):
        try:
            out.append(float(cell))
        except ValueError:
            what = "empty cell" if not cell else f"{cell!r} is not a number"
            raise UserError(f"{src}: line {line}, column {name}: {what}") from None
    return out


def _read_csv(path: Path, speed_kmh_cli: float | None) -> RawRecord:
    src = str(path)
    text = path.read_text().splitlines()
    meta: dict[str, str] = {}
    body: list[tuple[int, str]] = []  # (line number from 1, text)
    for number, line in enumerate(text, start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            m = re.match(r"#\s*([A-Za-z_]+)\s*[=:]\s*(.+)$", s)
            if m:
                meta[m.group(1).lower()] = m.group(2).strip().strip("'\"")
            continue
        body.append((number, s))
    if not body:
        raise UserError(f"{src}: empty CSV (needs a header with x or time, and contact_force)")
    header = [h.strip() for h in body[0][1].split(",")]
    lower = [h.lower() for h in header]
    for h in lower:
        if h.startswith("contact_force") and h.endswith("kn"):
            raise UserError(
                f"{src}: {h}: force in kN; the contact force must be in N "
                "(multiply by 1000 and name the column contact_force)"
            )
    if "contact_force" not in lower:
        raise UserError(f"{src}: header: needs a column 'contact_force' (N), got {header}")
    coord = "x" if "x" in lower else "time" if "time" in lower else None
    if coord is None:
        raise UserError(f"{src}: header: needs a column 'x' (m) or 'time' (s), got {header}")
    _check_units(src, "units", meta.get("units"))
    data = np.array([_csv_numbers(src, n, row, header) for n, row in body[1:]], dtype=float)
    if data.ndim != 2 or data.shape[0] < 2:
        raise UserError(f"{src}: needs at least two rows of {len(header)} numbers")
    speed = None
    if "speed_kmh" in meta:
        speed = _speed_from_attr(src, "speed_kmh", meta["speed_kmh"], "km/h")
    elif "speed" in meta:
        speed = _speed_from_attr(src, "speed", meta["speed"], "m/s")
    elif speed_kmh_cli is not None:
        speed = speed_kmh_cli / 3.6
    return RawRecord(
        src, coord, data[:, lower.index(coord)], data[:, lower.index("contact_force")], speed
    )


def read_record(path: str | os.PathLike, speed_kmh: float | None = None) -> RawRecord:
    """Read a reference record (netCDF ``.nc`` or ``.csv``); ``speed_kmh`` if the file has none."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: reference file not found")
    rec = _read_csv(path, speed_kmh) if path.suffix.lower() == ".csv" else _read_netcdf(path)
    if rec.speed is None and speed_kmh is not None:
        rec = RawRecord(rec.source, rec.coord, rec.values, rec.force, speed_kmh / 3.6)
    if rec.values.size < 2 or np.any(np.diff(rec.values) <= 0):
        raise UserError(f"{rec.source}: {rec.coord}: must be strictly increasing (>= 2 samples)")
    if not np.all(np.isfinite(rec.force)):
        raise UserError(f"{rec.source}: contact_force: contains NaN or infinite values")
    return rec


def load_reference(
    path: str | os.PathLike,
    grid_x: np.ndarray,
    sector: tuple[float, float],
    case_speed_kmh: float,
    speed_kmh: float | None = None,
    x_at_t0: float = 0.0,
    record: RawRecord | None = None,
) -> Reference:
    """Read a reference record and resample it (linearly) onto the simulation grid.

    Parameters
    ----------
    path : netCDF or CSV file (see module docstring).
    grid_x : (n,) positions of the simulation's samples (m).
    sector : (x0, x1) analysis sector (m); the record must cover it.
    case_speed_kmh : speed of the case (km/h); the record's speed must agree within 0.5 km/h.
    speed_kmh : speed (km/h) given on the command line, used if the file states none; if both
        are given they must agree.
    x_at_t0 : position of the pantograph at time 0 of a time-based record (m).
    record : the file's :func:`read_record` with ``speed_kmh``, when the caller has read it.
    """
    rec = read_record(path, speed_kmh) if record is None else record
    src = rec.source
    if speed_kmh is not None and rec.speed is not None:
        if abs(rec.speed * 3.6 - speed_kmh) > SPEED_TOLERANCE_KMH:
            raise UserError(
                f"{src}: speed: file says {rec.speed * 3.6:.2f} km/h, command line {speed_kmh} km/h"
            )
    if rec.speed is None:
        if rec.coord == "time":
            raise UserError(
                f"{src}: speed: a time-based record needs a speed (file attribute speed_kmh, "
                "or --speed on the command line)"
            )
        speed = case_speed_kmh / 3.6
    else:
        speed = rec.speed
    if abs(speed * 3.6 - case_speed_kmh) > SPEED_TOLERANCE_KMH:
        raise UserError(
            f"{src}: speed: {speed * 3.6:.2f} km/h differs from the case speed "
            f"{case_speed_kmh:.2f} km/h by more than {SPEED_TOLERANCE_KMH} km/h"
        )
    xr_ = rec.values if rec.coord == "x" else x_at_t0 + speed * rec.values
    grid_x = np.asarray(grid_x, dtype=float)
    x0, x1 = float(sector[0]), float(sector[1])
    spacing = float(np.median(np.diff(xr_)))
    if xr_[0] > x0 + 0.5 * spacing or xr_[-1] < x1 - 1.5 * spacing:
        what = (
            f"x {xr_[0]:.2f}..{xr_[-1]:.2f} m"
            if rec.coord == "x"
            else f"time {rec.values[0]:.3f}..{rec.values[-1]:.3f} s "
            f"(x {xr_[0]:.2f}..{xr_[-1]:.2f} m)"
        )
        raise UserError(
            f"{src}: {rec.coord}: record covers {what}, shorter than the analysis sector "
            f"x {x0:.2f}..{x1:.2f} m"
        )
    force = np.interp(grid_x, xr_, rec.force, left=np.nan, right=np.nan)
    return Reference(grid_x.copy(), force, (x0, x1), float(speed), src)
