"""Record nuisances: force offset (N), position shift (m) and stretch (odometry scale).

A real record is not aligned with the model. A feature the model has at position ``x_m`` appears
in the record at ``x_rec = anchor + (1 + stretch) (x_m - anchor) + shift`` and the recorded
force is the model's plus ``offset``. So the prediction at a record position is

    F_pred(x_rec) = F_sim(x_m(x_rec)) + offset,
    x_m = anchor + (x_rec - shift - anchor) / (1 + stretch)

with analytic derivatives from the simulated dF/dx (:func:`alignment_jacobian`). The anchor is
the centre of the record's sector, which decorrelates shift and stretch.

A record whose speed varies is not refused: its speed profile drives the forward
(``inverse.reference``, ``docs/records.md``). :func:`check_speed_variation` measures the
variation of a record's speed over a sector (windowed, so odometry noise is not counted), for a
caller that needs one speed.
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError

__all__ = [
    "SPEED_VARIATION_LIMIT",
    "alignment_jacobian",
    "check_speed_variation",
    "model_positions",
    "sample_aligned",
]

SPEED_VARIATION_LIMIT = 0.02  # (max - min) / mean of the speed over the sector


def model_positions(x_rec: np.ndarray, shift: float, stretch: float, anchor: float) -> np.ndarray:
    """Model positions (m) of record positions ``x_rec`` (m) for a shift (m) and a stretch (1)."""
    return anchor + (np.asarray(x_rec, dtype=float) - shift - anchor) / (1.0 + stretch)


def sample_aligned(
    x_sim: np.ndarray,
    signal: np.ndarray,
    x_rec: np.ndarray,
    shift: float,
    stretch: float,
    anchor: float,
) -> np.ndarray:
    """``signal`` (on the model grid ``x_sim``, m) at the model positions of ``x_rec``.

    Linear interpolation; NaN where a position falls outside ``x_sim``.
    """
    xm = model_positions(x_rec, shift, stretch, anchor)
    return np.interp(xm, x_sim, signal, left=np.nan, right=np.nan)


def alignment_jacobian(
    x_sim: np.ndarray,
    signal: np.ndarray,
    x_rec: np.ndarray,
    shift: float,
    stretch: float,
    anchor: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of :func:`sample_aligned` with respect to shift (1/m) and stretch (1).

    Returns ``(d/dshift, d/dstretch)``, each (n,) in signal units per m and per unit stretch,
    from the simulated slope ``d signal / dx`` (central differences on ``x_sim``).
    """
    slope = np.gradient(np.asarray(signal, dtype=float), np.asarray(x_sim, dtype=float))
    xm = model_positions(x_rec, shift, stretch, anchor)
    s = np.interp(xm, x_sim, slope, left=np.nan, right=np.nan)
    return -s / (1.0 + stretch), -s * (xm - anchor) / (1.0 + stretch)


def check_speed_variation(
    source: str,
    time: np.ndarray,
    x: np.ndarray,
    sector: tuple[float, float],
    limit: float = SPEED_VARIATION_LIMIT,
    window_s: float = 1.0,
) -> float:
    """Speed variation (max - min) / mean over the sector from a record's time (s) and x (m).

    Speeds are averaged over windows of ``window_s`` seconds (odometry noise is not speed
    variation). Returns the variation; raises :class:`~common.errors.UserError` above ``limit``.
    """
    t = np.asarray(time, dtype=float)
    x = np.asarray(x, dtype=float)
    inside = (x >= sector[0]) & (x <= sector[1])
    if inside.sum() < 3:
        raise UserError(f"{source}: x: fewer than 3 samples inside the sector {sector} m")
    t, x = t[inside], x[inside]
    if np.any(np.diff(t) <= 0):
        raise UserError(f"{source}: time: must increase strictly")
    n_windows = max(2, int((t[-1] - t[0]) // window_s))
    edges = np.linspace(t[0], t[-1], n_windows + 1)
    xe = np.interp(edges, t, x)
    v = np.diff(xe) / np.diff(edges)
    mean = (x[-1] - x[0]) / (t[-1] - t[0])
    variation = float((v.max() - v.min()) / mean)
    if variation > limit:
        raise UserError(
            f"{source}: speed: varies by {100 * variation:.1f} % over the sector "
            f"[{sector[0]:g}, {sector[1]:g}] m ({3.6 * v.min():.1f}..{3.6 * v.max():.1f} km/h); "
            f"allowed {100 * limit:.0f} % (the model runs at one speed)"
        )
    return variation
