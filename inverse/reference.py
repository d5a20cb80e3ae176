"""The reference (measured or synthetic) contact force record, read and put on the model grid.

A record says what its force is (:mod:`inverse.record_filter`): the raw force (the default), or
the force after a stated low-pass. The raw force is filtered here exactly as the simulated force
is (the case's zero-phase Butterworth), at the record's own sampling rate and before it is put on
the model grid (no interpolation of the raw signal, no down-sampling without the low-pass
first); a record at another rate than the model's time step is then interpolated by a cubic
spline, which for a 20 Hz band at 200 Hz sampling or faster is accurate to about 1e-3 of the
signal (tests/test_reference_forms.py measures it).

Accepted files:

- netCDF: a variable ``contact_force`` (the raw force) and/or ``contact_force_filtered`` (the
  force after a low-pass), with a ``units`` attribute ``N`` (``newton`` accepted), on a
  coordinate ``x`` (m along the track) or ``time`` (s, converted with ``x = x_at_t0 + v t``).
  A filtered variable states its filter in attributes ``lowpass_hz``, ``lowpass_kind`` and
  ``lowpass_order`` (files written by this tool do); a ``contact_force`` with these attributes
  is a filtered force too. ``contact_force_filtered`` is used when its filter is known, else
  ``contact_force``; a filtered force of unknown filter alone is refused. Speed: attribute
  ``speed_kmh`` (km/h) or ``speed`` (m/s) (the nominal speed), and/or a variable ``speed``
  along the samples with units ``m/s`` or ``km/h``.
- CSV: a header row with ``x`` or ``time`` and ``contact_force`` (N), optionally ``speed_kmh``
  (km/h) or ``speed`` (m/s) per sample; comment lines before it may state ``# speed_kmh =
  192``, ``# speed = 53.33`` (m/s), ``# units = N``, and for a filtered force ``# lowpass_hz =
  20``, ``# lowpass_kind = butterworth-zero-phase`` and ``# lowpass_order = 4``.

Varying speed: a record with a time and a position column (speed = dx/dt, central differences)
or a speed column gives its speed at every sample; when these speeds spread by more than
:data:`SPEED_TOLERANCE_KMH` the record has a speed profile v(x) (:attr:`Reference.profile`,
knots at the samples), which the forward follows; its samples are uniform in time and filtered
on time. A missing, zero or negative speed is a one-line error naming the file and the row.

Samples must be uniform in time (spacing within 1 % of its median). A force in kN is refused
(convert it to N, i.e. multiply by 1000, and set units to 'N').
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from inverse.record_filter import (
    FIELDS,
    RecordFilter,
    high_band_fraction,
    model_filter,
    stated_filter,
)

__all__ = ["Reference", "RawRecord", "load_reference", "read_record", "SPEED_TOLERANCE_KMH"]

SPEED_TOLERANCE_KMH = 0.5
_N_UNITS = {"n", "newton", "newtons"}
UNIFORM_TOLERANCE = 0.01  # largest relative deviation of a sample spacing from its median
# spectral checks of the stated form: share of the variance above twice the cutoff. Measured on
# a ca220-small synthetic record (2 N noise, 40 Hz): raw 0.086; after the model's 20 Hz
# zero-phase filter 3.5e-7, after a causal 20 Hz or a zero-phase 30 Hz Butterworth 1.5e-4
RAW_LOOKS_FILTERED = 1e-3
FILTERED_LOOKS_RAW = 1e-2
# the label this tool has always given its filtered force (files without the lowpass_* fields)
_OWN_LABEL = re.compile(r"contact force, ([0-9.]+) Hz zero-phase low-pass$")


@dataclass(frozen=True)
class RawRecord:
    """A record as read: samples by position (m) or time (s), force (N), speed (m/s or None)."""

    source: str
    coord: str  # "x" or "time"
    values: np.ndarray  # (n,) m or s, increasing
    force: np.ndarray  # (n,) N
    speed: float | None  # m/s
    lowpass: RecordFilter | None = None  # the filter the force went through; None = raw
    column: str = "contact_force"  # the variable or column the force came from
    time: np.ndarray | None = None  # (n,) s, when the record has time beside x
    speed_samples: np.ndarray | None = None  # (n,) m/s per sample (speed column, or dx/dt)

    @property
    def form(self) -> str:
        """``"raw"`` or ``"filtered"``."""
        return "raw" if self.lowpass is None else "filtered"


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
    form : ``"raw"`` or ``"filtered"``: what the file held.
    record_filter : the filter a filtered record went through (None for a raw one).
    simulated_filter : a further filter the simulated force must go through to be compared
        (a record filtered by another filter than the model's), None = none.
    record_dt : s between the record's samples (its raw noise is white at that spacing).
    profile : the record's speed profile, knots (x m, v m/s) at its samples, when its speed
        varies (module doc); None: constant :attr:`speed`, which is otherwise the nominal one.
    """

    x: np.ndarray
    force: np.ndarray
    sector: tuple[float, float]
    speed: float
    source: str = "<array>"
    form: str = "filtered"
    record_filter: RecordFilter | None = None
    simulated_filter: RecordFilter | None = None
    record_dt: float | None = None
    profile: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def fingerprint(self) -> str:
        """sha256 of the grid, force, sector and speed, and of a further filter of the
        simulated force when there is one (identifies the run for resume)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.x, dtype=float).tobytes())
        h.update(np.nan_to_num(np.ascontiguousarray(self.force, dtype=float), nan=-1e300).tobytes())
        h.update(np.array([*self.sector, self.speed], dtype=float).tobytes())
        if self.simulated_filter is not None:
            h.update(self.simulated_filter.describe().encode())
        if self.profile is not None:
            h.update(np.ascontiguousarray(np.concatenate(self.profile), dtype=float).tobytes())
        return h.hexdigest()

    def simulated(self, force: np.ndarray) -> np.ndarray:
        """The simulated filtered force (N, on :attr:`x`) as this record is compared with it:
        through :attr:`simulated_filter` when there is one."""
        if self.simulated_filter is None:
            return force
        dt = float(np.median(np.diff(self.x))) / self.speed
        return self.simulated_filter.apply(force, dt)


def _speed_scale(src: str, name: str, units: str | None) -> float:
    """m/s per unit of a speed attribute, variable or column ``name`` with ``units``."""
    u = (units or "").strip().lower().replace(" ", "")
    if name.endswith("_kmh") or u in ("km/h", "kmh", "km h-1", "kmh-1", "km.h-1"):
        return 1 / 3.6
    if u in ("", "m/s", "ms-1", "m.s-1", "ms^-1"):
        return 1.0
    raise UserError(f"{src}: {name}: units must be 'm/s' or 'km/h', got {units!r}")


def _speed_samples(src: str, name: str, values, scale: float, row=None) -> np.ndarray:
    """(n,) m/s of a speed variable or column; a missing, zero or negative value is a
    UserError naming the row (``row(i)``, default ``f"sample {i}"``)."""
    v = np.asarray(values, dtype=float).ravel() * scale
    where = (lambda i: f"sample {i}") if row is None else row
    bad = np.flatnonzero(~np.isfinite(v) | (v <= 0))
    if bad.size:
        i = int(bad[0])
        what = "missing" if not np.isfinite(v[i]) else f"{v[i] / scale:g}, must be > 0"
        raise UserError(f"{src}: {where(i)}: {name}: speed {what}")
    return v


def _speed_from_attr(src: str, name: str, value, units: str | None) -> float:
    """The record's speed (m/s) from an attribute or a speed variable; a speed variable whose
    values differ by more than :data:`SPEED_TOLERANCE_KMH` is a UserError (the model runs at
    one speed)."""
    try:
        values = np.asarray(value, dtype=float).ravel()
        v = float(values[0])
    except (TypeError, ValueError, IndexError):
        raise UserError(f"{src}: {name}: speed must be a number, got {value!r}") from None
    u = (units or "").strip().lower().replace(" ", "")
    if name.endswith("_kmh") or u in ("km/h", "kmh", "km h-1", "kmh-1", "km.h-1"):
        scale = 1 / 3.6
    elif u in ("", "m/s", "ms-1", "m.s-1", "ms^-1"):
        scale = 1.0
    else:
        raise UserError(f"{src}: {name}: units must be 'm/s' or 'km/h', got {units!r}")
    lo, hi = 3.6 * scale * float(np.nanmin(values)), 3.6 * scale * float(np.nanmax(values))
    if hi - lo > SPEED_TOLERANCE_KMH:
        raise UserError(
            f"{src}: {name}: the speed varies from {lo:.2f} to {hi:.2f} km/h; the model runs at "
            f"one speed (allowed spread {SPEED_TOLERANCE_KMH} km/h): cut the record to a stretch "
            "at constant speed"
        )
    return v * scale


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
        var, lowpass = _netcdf_force(src, ds)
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
        samples = None
        if "speed" in ds.variables and ds["speed"].dims == (dim,):
            scale = _speed_scale(src, "speed", ds["speed"].attrs.get("units"))
            samples = _speed_samples(src, "speed", ds["speed"].values, scale)
        elif "speed" in ds.variables and speed is None:
            speed = _speed_from_attr(
                src, "speed", ds["speed"].values, ds["speed"].attrs.get("units")
            )
        force = np.asarray(da.values, dtype=float)
        time = None
        if coord == "x" and "time" in ds.variables and ds["time"].dims == (dim,):
            time = np.asarray(ds["time"].values, dtype=float)
        return RawRecord(src, coord, values, force, speed, lowpass, var, time, samples)


def _variable_filter(src: str, var: str, da) -> RecordFilter | None:
    """The filter a netCDF force variable states (its ``lowpass_*`` attributes), else, for a
    ``contact_force_filtered`` labelled as this tool labels its own, the tool's filter."""
    stated = stated_filter(src, var, dict(da.attrs))
    if stated is not None or var != "contact_force_filtered":
        return stated
    own = _OWN_LABEL.match(str(da.attrs.get("long_name", "")))
    return model_filter(float(own.group(1))) if own else None


def _netcdf_force(src: str, ds) -> tuple[str, RecordFilter | None]:
    """(variable, its filter or None for raw) of the force of a netCDF record: the filtered
    force when its filter is known, else the raw force; a filtered force of unknown filter
    with no raw force beside it is a UserError."""
    if "contact_force_filtered" in ds:
        lowpass = _variable_filter(src, "contact_force_filtered", ds["contact_force_filtered"])
        if lowpass is not None:
            return "contact_force_filtered", lowpass
        if "contact_force" not in ds:
            raise UserError(
                f"{src}: contact_force_filtered: filtered by an unknown filter; give the raw "
                f"force as 'contact_force', or state the filter in attributes {', '.join(FIELDS)}"
            )
    if "contact_force" in ds:
        return "contact_force", _variable_filter(src, "contact_force", ds["contact_force"])
    raise UserError(f"{src}: needs a variable 'contact_force' (raw) or 'contact_force_filtered'")


def _csv_numbers(
    src: str, line: int, row: str, header: list[str], blank: tuple[str, ...] = ()
) -> list[float]:
    """The numbers of one CSV row; a bad cell is an error naming its line and column (an empty
    cell of a column in ``blank`` reads as NaN, for its own check)."""
    cells = [c.strip() for c in row.split(",")]
    if len(cells) != len(header):
        raise UserError(
            f"{src}: line {line}: {len(cells)} cells, the header has {len(header)} ({header})"
        )
    out = []
    for name, cell in zip(header, cells, strict=True):
        if not cell and name.lower() in blank:
            out.append(float("nan"))
            continue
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
    columns = [c for c in ("contact_force", "contact_force_filtered") if c in lower]
    if len(columns) != 1:
        raise UserError(
            f"{src}: header: needs one column 'contact_force' (N; raw, or filtered with "
            f"# lowpass_hz, # lowpass_kind and # lowpass_order comments), got {header}"
        )
    column = columns[0]
    lowpass = stated_filter(src, column, meta)
    if column == "contact_force_filtered" and lowpass is None:
        raise UserError(
            f"{src}: contact_force_filtered: filtered by an unknown filter; give the raw force "
            f"(column contact_force), or state the filter in comments "
            f"'# lowpass_hz = ...', '# lowpass_kind = ...', '# lowpass_order = ...'"
        )
    coord = "x" if "x" in lower else "time" if "time" in lower else None
    if coord is None:
        raise UserError(f"{src}: header: needs a column 'x' (m) or 'time' (s), got {header}")
    _check_units(src, "units", meta.get("units"))
    speed_cols = [c for c in ("speed_kmh", "speed") if c in lower]
    data = np.array(
        [_csv_numbers(src, n, row, header, tuple(speed_cols)) for n, row in body[1:]], dtype=float
    )
    if data.ndim != 2 or data.shape[0] < 2:
        raise UserError(f"{src}: needs at least two rows of {len(header)} numbers")
    speed = None
    if "speed_kmh" in meta:
        speed = _speed_from_attr(src, "speed_kmh", meta["speed_kmh"], "km/h")
    elif "speed" in meta:
        speed = _speed_from_attr(src, "speed", meta["speed"], "m/s")
    elif speed_kmh_cli is not None:
        speed = speed_kmh_cli / 3.6
    time = data[:, lower.index("time")] if coord == "x" and "time" in lower else None
    samples = None
    if speed_cols:
        name = speed_cols[0]
        lines = [n for n, _row in body[1:]]
        scale = _speed_scale(src, name, None)
        samples = _speed_samples(
            src, name, data[:, lower.index(name)], scale, lambda i: f"line {lines[i]}"
        )
    return RawRecord(
        src, coord, data[:, lower.index(coord)], data[:, lower.index(column)], speed, lowpass,
        column, time, samples,
    )  # fmt: skip


def read_record(path: str | os.PathLike, speed_kmh: float | None = None) -> RawRecord:
    """Read a reference record (netCDF ``.nc`` or ``.csv``); ``speed_kmh`` if the file has none.

    A record with both a position and a time column has its speed per sample from them
    (``dx/dt``, central differences; time must increase strictly), unless a speed column
    gives it; speeds per sample that do not vary give the record's speed when it states
    none."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: reference file not found")
    rec = _read_csv(path, speed_kmh) if path.suffix.lower() == ".csv" else _read_netcdf(path)
    if rec.speed is None and speed_kmh is not None:
        rec = dataclasses.replace(rec, speed=speed_kmh / 3.6)
    if rec.values.size < 2 or np.any(np.diff(rec.values) <= 0):
        raise UserError(f"{rec.source}: {rec.coord}: must be strictly increasing (>= 2 samples)")
    if not np.all(np.isfinite(rec.force)):
        raise UserError(f"{rec.source}: contact_force: contains NaN or infinite values")
    if rec.time is not None and rec.speed_samples is None:
        d = np.diff(rec.time)
        if d.size and not np.all(d > 0):
            i = int(np.flatnonzero(~(d > 0))[0]) + 1
            raise UserError(f"{rec.source}: sample {i}: time does not increase")
        rec = dataclasses.replace(rec, speed_samples=np.gradient(rec.values, rec.time))
    if rec.speed is None and rec.speed_samples is not None and not _varies(rec.speed_samples):
        rec = dataclasses.replace(rec, speed=float(np.mean(rec.speed_samples)))
    return rec


def _varies(samples: np.ndarray | None) -> bool:
    """Whether per-sample speeds (m/s) spread by more than :data:`SPEED_TOLERANCE_KMH`."""
    return samples is not None and 3.6 * float(np.ptp(samples)) > SPEED_TOLERANCE_KMH


def load_reference(
    path: str | os.PathLike,
    grid_x: np.ndarray,
    sector: tuple[float, float],
    case_speed_kmh: float,
    speed_kmh: float | None = None,
    x_at_t0: float = 0.0,
    record: RawRecord | None = None,
    cutoff_hz: float = 20.0,
) -> Reference:
    """Read a reference record, put it through the model's filter and onto the model grid.

    Parameters
    ----------
    path : netCDF or CSV file (see module docstring).
    grid_x : (n,) positions of the simulation's samples (m), uniform in time.
    sector : (x0, x1) analysis sector (m); the record must cover it.
    case_speed_kmh : speed of the case (km/h); the record's speed must agree within 0.5 km/h.
    speed_kmh : speed (km/h) given on the command line, used if the file states none; if both
        are given they must agree.
    x_at_t0 : position of the pantograph at time 0 of a time-based record (m).
    record : the file's :func:`read_record` with ``speed_kmh``, when the caller has read it.
    cutoff_hz : Hz, the case's low-pass of the simulated force (zero-phase Butterworth, order 4).
    """
    rec = read_record(path, speed_kmh) if record is None else record
    src = rec.source
    if speed_kmh is not None and rec.speed is not None:
        if abs(rec.speed * 3.6 - speed_kmh) > SPEED_TOLERANCE_KMH:
            raise UserError(
                f"{src}: speed: file says {rec.speed * 3.6:.2f} km/h, command line {speed_kmh} km/h"
            )
    varying = _varies(rec.speed_samples)
    if rec.speed is None:
        if rec.coord == "time" and not varying:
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
    if varying:
        return _load_profiled(rec, grid_x, sector, speed, x_at_t0, cutoff_hz)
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
    record_dt = _uniform_spacing(rec) if rec.coord == "time" else _uniform_spacing(rec) / speed
    model = model_filter(cutoff_hz)
    _check_form(rec, record_dt, model)
    if rec.lowpass is not None and rec.lowpass.same_as(model):
        force, further = rec.force, None  # already through the model's filter
    else:
        if not 0.0 < cutoff_hz < 0.5 / record_dt:
            raise UserError(
                f"{src}: {rec.coord}: samples every {record_dt:.6g} s ({1 / record_dt:g} Hz) are "
                f"too sparse for the {cutoff_hz:g} Hz filter (the record must be sampled above "
                f"{2 * cutoff_hz:g} Hz)"
            )
        force, further = model.apply(rec.force, record_dt), rec.lowpass
    model_dt = float(np.median(np.diff(grid_x))) / speed if grid_x.size > 1 else record_dt
    if abs(record_dt - model_dt) <= 1e-9 * model_dt:
        on_grid = np.interp(grid_x, xr_, force, left=np.nan, right=np.nan)
    else:  # another rate: the band-limited force by a cubic spline, NaN outside the record
        from scipy.interpolate import CubicSpline

        inside = (grid_x >= xr_[0]) & (grid_x <= xr_[-1])
        on_grid = np.full(grid_x.shape, np.nan)
        on_grid[inside] = CubicSpline(xr_, force)(grid_x[inside])
    return Reference(
        grid_x.copy(), on_grid, (x0, x1), float(speed), src, rec.form, rec.lowpass, further,
        float(record_dt),
    )  # fmt: skip


def _load_profiled(
    rec: RawRecord,
    grid_x: np.ndarray,
    sector: tuple[float, float],
    speed: float,
    x_at_t0: float,
    cutoff_hz: float,
) -> Reference:
    """:func:`load_reference` of a record whose speed varies: its times (given, or
    ``t = int dx / v`` on a record by position, trapezoidal) must be uniform; the force is
    filtered on time and put on ``grid_x`` by position (cubic spline, out to 1.5 samples past
    the record's ends, NaN beyond); the profile's knots are the samples' (x, v)."""
    v = rec.speed_samples
    if rec.coord == "time":
        t = rec.values
        x = x_at_t0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    else:
        x = rec.values
        t = rec.time
        if t is None:
            t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(x) / (v[1:] + v[:-1]))])
    on_time = dataclasses.replace(rec, coord="time", values=t)
    record_dt = _uniform_spacing(on_time)
    x0, x1 = float(sector[0]), float(sector[1])
    if x[0] > x0 or x[-1] < x1:
        raise UserError(
            f"{rec.source}: {rec.coord}: record covers x {x[0]:.2f}..{x[-1]:.2f} m, shorter "
            f"than the analysis sector x {x0:.2f}..{x1:.2f} m"
        )
    model = model_filter(cutoff_hz)
    _check_form(rec, record_dt, model)
    if rec.lowpass is not None and rec.lowpass.same_as(model):
        force, further = rec.force, None
    else:
        if not 0.0 < cutoff_hz < 0.5 / record_dt:
            raise UserError(
                f"{rec.source}: time: samples every {record_dt:.6g} s are too sparse for the "
                f"{cutoff_hz:g} Hz filter (the record must be sampled above {2 * cutoff_hz:g} Hz)"
            )
        force, further = model.apply(rec.force, record_dt), rec.lowpass
    from scipy.interpolate import CubicSpline

    grid_x = np.asarray(grid_x, dtype=float)
    # the model grid's last sample may lie a fraction of a sample past a record that ends
    # where the run ends (the grid is at the nominal speed): the spline's end polynomial
    reach = 1.5 * float(np.max(np.diff(x)))
    inside = (grid_x >= x[0] - reach) & (grid_x <= x[-1] + reach)
    on_grid = np.full(grid_x.shape, np.nan)
    on_grid[inside] = CubicSpline(x, force)(grid_x[inside])
    return Reference(
        grid_x.copy(), on_grid, (x0, x1), float(speed), rec.source, rec.form, rec.lowpass,
        further, float(record_dt), (x.copy(), v.copy()),
    )  # fmt: skip


def _uniform_spacing(rec: RawRecord) -> float:
    """The record's sample spacing (its coordinate's units); a spacing more than
    :data:`UNIFORM_TOLERANCE` away from the median is a UserError naming the sample."""
    d = np.diff(rec.values)
    step = float(np.median(d))
    off = np.flatnonzero(np.abs(d - step) > UNIFORM_TOLERANCE * step)
    if off.size:
        i = int(off[0])
        raise UserError(
            f"{rec.source}: {rec.coord}: samples must be uniform to be filtered; the spacing "
            f"after sample {i} ({rec.coord} = {rec.values[i]:.6g}) is {d[i]:.6g}, the median "
            f"{step:.6g} (allowed within {UNIFORM_TOLERANCE:.0%}); resample the raw record "
            "uniformly (after an anti-aliasing low-pass)"
        )
    return step


def _check_form(rec: RawRecord, dt: float, model: RecordFilter) -> None:
    """Warn when the spectrum contradicts the stated form: a 'raw' force with (almost) no
    variance above twice the model's cutoff, or a 'filtered' one with much."""
    above = 2.0 * model.cutoff_hz
    if above >= 0.5 / dt:
        return
    share = high_band_fraction(rec.force, dt, above)
    if rec.lowpass is None and share < RAW_LOOKS_FILTERED:
        warnings.warn(
            f"{rec.source}: {rec.column}: read as the raw force, but only {share:.1e} of its "
            f"variance lies above {above:g} Hz: it looks low-passed already. If it is, state "
            f"its filter ({', '.join(FIELDS)}) or name it contact_force_filtered",
            UserWarning,
            stacklevel=3,
        )
    elif rec.lowpass is not None and share > FILTERED_LOOKS_RAW:
        warnings.warn(
            f"{rec.source}: {rec.column}: stated as low-passed ({rec.lowpass.describe()}), but "
            f"{share:.1e} of its variance lies above {above:g} Hz: it looks raw. If it is, "
            "give it as contact_force without the lowpass_* fields",
            UserWarning,
            stacklevel=3,
        )
