"""The filtered-force residual: data points at the filter's Nyquist spacing, noise via the filter.

White raw noise of std ``raw_std`` (N) on samples every ``dt`` (s) becomes, after a linear
zero-phase filter ``filt(signal, dt) -> signal``, stationary noise with autocovariance
``raw_std^2 * sum_j h_j h_{j+k}`` (``h``: the filter's impulse response, measured by filtering a
unit impulse). The residual is formed at data points every ``step`` samples, ``step * dt`` close
to ``1 / (2 cutoff)`` (the filter's Nyquist spacing: about 1.33 m at 192 km/h for 20 Hz). At
that spacing the filtered noise is still correlated (measured for the 4th-order Butterworth run
forward and backward at 20 Hz: +0.14 at one data spacing, -0.09 at two), so by default the
block carries the Cholesky factor of the exact noise covariance of the data points (whitening);
``whiten=False`` keeps the marginal std only (independent-noise approximation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, toeplitz

from common.errors import UserError
from inverse.residuals import ResidualBlock

__all__ = [
    "FilterNoise",
    "Filter",
    "check_records_cover",
    "filter_noise",
    "force_block",
    "nyquist_step",
]

Filter = Callable[[np.ndarray, float], np.ndarray]  # filt(signal, dt) -> filtered signal


@dataclass(frozen=True)
class FilterNoise:
    """Autocorrelation of white unit-variance noise after a filter, at lags of whole samples.

    acf : (n_lags,) ``acf[k]`` = covariance at lag ``k`` samples (dimensionless; acf[0] = the
        variance gain, so the filtered std is ``raw_std * sqrt(acf[0])``).
    """

    dt: float
    acf: np.ndarray

    def covariance(self, n_points: int, step: float, raw_std: float) -> np.ndarray:
        """(n, n) covariance (units^2) of ``n_points`` filtered samples ``step`` samples (of
        this filter's ``dt``) apart; a fractional ``step`` interpolates the autocorrelation
        linearly (the filtered noise is band-limited far below 1 / dt)."""
        if float(step) == int(step):
            lags = np.arange(n_points) * int(step)
            c = np.where(lags < self.acf.size, self.acf[np.minimum(lags, self.acf.size - 1)], 0.0)
        else:
            lags = np.arange(n_points) * float(step)
            c = np.interp(lags, np.arange(self.acf.size), self.acf, right=0.0)
        return raw_std**2 * toeplitz(c)

    def correlation(self, step: int) -> float:
        """Correlation of two filtered samples ``step`` samples apart."""
        return float(self.acf[step] / self.acf[0]) if step < self.acf.size else 0.0


def filter_noise(filt: Filter, dt: float, n_buffer: int = 8192) -> FilterNoise:
    """Measure the filter's noise autocorrelation from its response to a unit impulse.

    The impulse sits in the middle of a zero buffer of ``n_buffer`` samples (long enough for
    the response to decay); the filter is treated as linear and time-invariant there.
    """
    delta = np.zeros(n_buffer)
    delta[n_buffer // 2] = 1.0
    h = np.asarray(filt(delta, dt), dtype=float)
    n_lags = n_buffer // 4
    acf = np.array([np.dot(h[: n_buffer - k], h[k:]) for k in range(n_lags)])
    tail = np.abs(acf) > 1e-12 * acf[0]
    return FilterNoise(float(dt), acf[: int(np.flatnonzero(tail)[-1]) + 1] if tail.any() else acf)


def nyquist_step(speed: float, dt: float, cutoff_hz: float) -> int:
    """Samples between data points: ``round(1 / (2 cutoff) / dt)``, at least 1.

    speed : m/s (only to state the spacing in m in errors); dt : s; cutoff_hz : Hz.
    """
    if not (cutoff_hz > 0 and dt > 0 and speed > 0):
        raise UserError(f"force residual: cutoff ({cutoff_hz} Hz), dt ({dt} s), speed must be > 0")
    return max(1, int(round(1.0 / (2.0 * cutoff_hz) / dt)))


def force_block(
    name: str,
    x: np.ndarray,
    force: np.ndarray,
    sector: tuple[float, float],
    dt: float,
    raw_std: float,
    step: int,
    noise: FilterNoise | None = None,
    whiten: bool = True,
) -> ResidualBlock:
    """The residual block of a filtered force record, on data points ``step`` samples apart.

    Parameters
    ----------
    x, force : (n,) record positions (m, uniform in time) and filtered force (N).
    sector : (x0, x1) m; data points are the record samples inside it (NaN samples refused).
    dt : s between record samples; raw_std : N, std of the raw (unfiltered) noise.
    step : samples between data points (see :func:`nyquist_step`).
    noise : the filter's noise autocorrelation (:func:`filter_noise`), measured at the spacing
        where the raw noise is white (``noise.dt``, the raw record's; may differ from ``dt``);
        None = the record is unfiltered white noise (std ``raw_std``, no correlation).
    whiten : True = full covariance of the data points (Cholesky), False = marginal std only.
    """
    if not raw_std > 0:
        raise UserError(f"{name}: force_std: must be > 0 N, got {raw_std}")
    x = np.asarray(x, dtype=float)
    force = np.asarray(force, dtype=float)
    inside = np.flatnonzero((x >= sector[0]) & (x < sector[1]))
    if inside.size == 0:
        raise UserError(f"{name}: sector [{sector[0]}, {sector[1]}) m holds no record sample")
    idx = inside[::step]
    if not np.all(np.isfinite(force[idx])):
        raise UserError(
            f"{name}: contact_force: NaN inside the sector [{sector[0]}, {sector[1]}) m"
        )
    if noise is None:
        std = np.full(idx.size, float(raw_std))
        return ResidualBlock(name, "N", x[idx], force[idx], std)
    ratio = step * dt / noise.dt  # data spacing in samples of the raw noise
    cov = noise.covariance(idx.size, round(ratio) if abs(ratio - round(ratio)) < 1e-9 else ratio,
                           raw_std)  # fmt: skip
    std = np.sqrt(np.diag(cov)).copy()
    chol = cholesky(cov, lower=True) if whiten else None
    return ResidualBlock(name, "N", x[idx], force[idx], std, chol)


def check_records_cover(sectors: dict[str, tuple[float, float]], x0: float, x1: float) -> None:
    """Every record's sector must cover the identified stretch [x0, x1] m (spans' extent)."""
    for name, (a, b) in sectors.items():
        if a > x0 or b < x1:
            raise UserError(
                f"{name}: sector [{a:g}, {b:g}] m does not cover the identified spans "
                f"[{x0:g}, {x1:g}] m"
            )
