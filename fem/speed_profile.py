"""A pantograph speed profile v(x): piecewise linear in x (m/s against m), and the positions it
gives a run's time steps.

Between knots ``x_i < x_{i+1}`` the speed is linear, ``v(x) = v_i + b_i (x - x_i)`` with
``b_i = (v_{i+1} - v_i) / (x_{i+1} - x_i)`` (1/s). The motion ``dx/dt = v(x)`` is integrated
exactly: within a segment ``v(t) = v_i e^{b_i t}`` and ``x(t) = x_i + v_i (e^{b_i t} - 1) / b_i``
(``x_i + v_i t`` where ``b_i = 0``); the segment is crossed in ``ln(v_{i+1} / v_i) / b_i`` s.
Every step's position comes from this closed form at ``t_n = n dt`` (no step-by-step sum, so a
restart at any step continues on the same positions). A profile whose speeds are all equal is
a constant speed: its positions are ``x_start + v (n dt)``, the constant-speed run's bits.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fem.errors import UserError

__all__ = ["SpeedProfile", "grid_positions", "read_speed_profile"]


@dataclass(frozen=True)
class SpeedProfile:
    """Knots ``x`` (m, strictly increasing, >= 2) and speeds ``v`` (m/s, > 0) there.

    Tuples, so a profile is hashable and compares by value (it sits in frozen settings).
    """

    x: tuple[float, ...]
    v: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", tuple(float(a) for a in self.x))
        object.__setattr__(self, "v", tuple(float(a) for a in self.v))
        check_profile(np.array(self.x), np.array(self.v), "speed profile")

    @classmethod
    def from_arrays(cls, x, v, source: str = "speed profile") -> SpeedProfile:
        """A profile from knot arrays (m, m/s); bad knots are a UserError naming ``source``."""
        x, v = np.asarray(x, dtype=float).ravel(), np.asarray(v, dtype=float).ravel()
        check_profile(x, v, source)
        return cls(tuple(x), tuple(v))

    @property
    def constant(self) -> bool:
        """All speeds equal: the constant-speed special case."""
        return len(set(self.v)) == 1

    def speed_at(self, x) -> np.ndarray | float:
        """v (m/s) at ``x`` (m), linear between knots (the end speeds outside)."""
        out = np.interp(x, self.x, self.v)
        return float(out) if np.ndim(out) == 0 else out

    def covers(self, x0: float, x1: float) -> bool:
        """Whether the knots span ``[x0, x1]`` (m)."""
        return self.x[0] <= x0 and x1 <= self.x[-1]

    def time_to(self, x_start: float, x: float) -> float:
        """s from ``x_start`` to ``x`` (m, both inside the profile, ``x >= x_start``)."""
        kx, kv = self._from(x_start)
        return float(_knot_times(kx, kv)[0][-1]) if x >= kx[-1] else _time_between(kx, kv, x)

    def positions(self, x_start: float, dt: float, n: int) -> np.ndarray:
        """(n + 1,) positions (m) at ``t = k dt``, k = 0..n, from ``x_start`` (module doc); past
        the last knot the motion goes on at the last speed."""
        k = np.arange(n + 1)
        if self.constant:
            return x_start + self.v[0] * (k * dt)
        kx, kv = self._from(x_start)
        t_knot, b = _knot_times(kx, kv)
        t = k * dt
        seg = np.clip(np.searchsorted(t_knot, t, side="right") - 1, 0, len(kx) - 1)
        tau = t - t_knot[seg]
        xs, vs = kx[seg], kv[seg]
        bs = np.append(b, 0.0)[seg]  # past the last knot: its speed
        lin = bs == 0.0
        bsafe = np.where(lin, 1.0, bs)
        return np.where(lin, xs + vs * tau, xs + vs * np.expm1(bs * tau) / bsafe)

    def _from(self, x_start: float) -> tuple[np.ndarray, np.ndarray]:
        """The knots from ``x_start`` on, ``x_start`` the first (its speed interpolated)."""
        x, v = np.array(self.x), np.array(self.v)
        keep = x > x_start
        return (np.concatenate([[x_start], x[keep]]),
                np.concatenate([[np.interp(x_start, x, v)], v[keep]]))  # fmt: skip

    def simplified(self, rtol: float = 1e-9) -> SpeedProfile:
        """The same profile without the knots that lie on the line through their neighbours
        (to ``rtol`` of the speed): a speed column sampled at every step of a piecewise-linear
        profile keeps only its kinks."""
        x, v = np.array(self.x), np.array(self.v)
        if x.size < 3:
            return self
        w = (x[1:-1] - x[:-2]) / (x[2:] - x[:-2])
        mid = v[:-2] + w * (v[2:] - v[:-2])
        keep = np.concatenate([[True], np.abs(mid - v[1:-1]) > rtol * v[1:-1], [True]])
        return SpeedProfile(tuple(x[keep]), tuple(v[keep]))

    def to_kmh_rows(self) -> list[tuple[float, float]]:
        """(x m, v km/h) rows, as :func:`read_speed_profile` reads them."""
        return [(a, 3.6 * b) for a, b in zip(self.x, self.v, strict=True)]


def _knot_times(kx: np.ndarray, kv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times at the knots from the first (s), slopes b of the segments (1/s))."""
    dx = np.diff(kx)
    b = np.diff(kv) / dx
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(b == 0.0, dx / kv[:-1], np.log1p(np.diff(kv) / kv[:-1]) / b)
    return np.concatenate([[0.0], np.cumsum(tau)]), b


def _time_between(kx: np.ndarray, kv: np.ndarray, x: float) -> float:
    """s from ``kx[0]`` to ``x`` inside the knots (exact, as :meth:`SpeedProfile.positions`)."""
    t_knot, b = _knot_times(kx, kv)
    i = int(np.clip(np.searchsorted(kx, x, side="right") - 1, 0, len(kx) - 2))
    vx = kv[i] + b[i] * (x - kx[i])
    dt = (x - kx[i]) / kv[i] if b[i] == 0.0 else float(np.log(vx / kv[i]) / b[i])
    return float(t_knot[i] + dt)


def check_profile(
    x: np.ndarray, v: np.ndarray, source: str, label=None, unit: tuple[str, float] = ("m/s", 1.0)
) -> None:
    """Refuse a profile with fewer than 2 knots, a missing, zero or negative speed, or x not
    strictly increasing: a one-line UserError naming ``source`` and the knot (``label(i)``,
    default ``"knot {i + 1}"``; a file's reader gives its line), the speed in ``unit`` (name,
    factor from m/s)."""
    if x.shape != v.shape or x.size < 2:
        raise UserError(f"{source}: a speed profile needs >= 2 rows of x (m) and speed")
    where = (lambda i: f"knot {i + 1}") if label is None else label
    name, factor = unit
    for i in range(x.size):
        if not np.isfinite(x[i]):
            raise UserError(f"{source}: {where(i)}: x is missing or not a number")
        if not np.isfinite(v[i]):
            raise UserError(f"{source}: {where(i)}: speed is missing or not a number")
        if v[i] <= 0.0:
            raise UserError(f"{source}: {where(i)}: speed {v[i] * factor:g} {name} must be > 0")
        if i and x[i] <= x[i - 1]:
            raise UserError(
                f"{source}: {where(i)}: x {x[i]:g} m does not increase (previous {x[i - 1]:g})"
            )


def read_speed_profile(path: str | Path, run: tuple[float, float] | None = None) -> SpeedProfile:
    """A speed profile from a CSV file: a header line naming the columns ``x`` (m) and
    ``speed_kmh`` (km/h), then one knot per row (``#`` lines are comments). A missing,
    non-numeric, zero or negative speed, or an x that does not increase, is a UserError naming
    the file and the row (its line number in the file); fewer than 2 rows too. With ``run``
    (x_start, x_end in m), a profile that does not cover the run is one too (its first or
    last row named)."""
    path = Path(path)
    src = str(path)
    if not path.exists():
        raise UserError(f"{src}: speed profile file not found")
    lines = [(n, s) for n, s in enumerate(path.read_text().splitlines(), start=1)
             if s.strip() and not s.lstrip().startswith("#")]  # fmt: skip
    if not lines:
        raise UserError(f"{src}: empty speed profile (needs a header 'x,speed_kmh' and rows)")
    header = [h.strip().lower() for h in next(csv.reader([lines[0][1]]))]
    if "x" not in header or "speed_kmh" not in header:
        raise UserError(f"{src}: line {lines[0][0]}: header needs columns x and speed_kmh, got "
                        f"{header}")  # fmt: skip
    ix, iv = header.index("x"), header.index("speed_kmh")
    xs, vs, rows = [], [], []
    for n, s in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([s]))]
        vals = []
        for name, i in (("x", ix), ("speed_kmh", iv)):
            cell = cells[i] if i < len(cells) else ""
            try:
                vals.append(float(cell) if cell else np.nan)
            except ValueError:
                raise UserError(f"{src}: line {n}: {name} {cell!r} is not a number") from None
        xs.append(vals[0])
        vs.append(vals[1] / 3.6)
        rows.append(n)
    x, v = np.array(xs), np.array(vs)
    check_profile(x, v, src, lambda i: f"line {rows[i]}", ("km/h", 3.6))
    if run is not None and x[0] > run[0]:
        raise UserError(
            f"{src}: line {rows[0]}: the profile starts at x {x[0]:g} m, after the run's start "
            f"{run[0]:g} m"
        )
    if run is not None and x[-1] < run[1]:
        raise UserError(
            f"{src}: line {rows[-1]}: the profile ends at x {x[-1]:g} m, before the run's end "
            f"{run[1]:g} m"
        )
    return SpeedProfile(tuple(x), tuple(v))


def grid_positions(
    x_start: float, speed: float, dt: float, n: int, profile: SpeedProfile | None
) -> np.ndarray:
    """(n + 1,) pantograph positions (m) of steps 0..n from ``x_start``: ``x_start + speed
    (k dt)`` at constant ``speed`` (m/s), else the profile's (:meth:`SpeedProfile.positions`)."""
    if profile is None:
        return x_start + speed * (np.arange(n + 1) * dt)
    return profile.positions(x_start, dt, n)
