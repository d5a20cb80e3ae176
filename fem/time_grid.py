"""The time grid of a run: the pantograph moves from ``x_start``, one sample per time step, until
it passes ``x_end`` (default: 5 m past the last mast of the analysis sector), at constant speed
or along a speed profile v(x) (``fem.speed_profile``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fem.case import Case
from fem.errors import UserError
from fem.speed_profile import SpeedProfile, grid_positions

__all__ = ["TimeGrid", "time_grid"]

END_MARGIN_M = 5.0  # m run past the analysis sector's last mast


@dataclass(frozen=True)
class TimeGrid:
    """x_start, x_end (m), speed (m/s; the nominal one with a profile), time step (s), the
    number of steps and the speed profile (None: constant ``speed``)."""

    x_start: float
    x_end: float
    speed: float
    time_step: float
    n_steps: int
    profile: SpeedProfile | None = None

    @property
    def x(self) -> np.ndarray:
        """(n_steps + 1,) pantograph positions of the samples (m)."""
        if self.profile is None:
            return self.x_start + self.speed * self.time_step * np.arange(self.n_steps + 1)
        return self.positions

    @property
    def positions(self) -> np.ndarray:
        """(n_steps + 1,) pantograph positions of the steps as the time loop computes them (m):
        ``x_start + speed (k dt)`` at constant speed, else the profile's."""
        return grid_positions(self.x_start, self.speed, self.time_step, self.n_steps, self.profile)

    @property
    def time(self) -> np.ndarray:
        """(n_steps + 1,) sample times (s)."""
        return self.time_step * np.arange(self.n_steps + 1)


def time_grid(
    case: Case,
    *,
    speed_kmh: float | None = None,
    time_step: float | None = None,
    x_start: float | None = None,
    x_end: float | None = None,
    profile: SpeedProfile | None = None,
) -> TimeGrid:
    """The grid of a run of ``case`` (defaults from ``case.simulation``; km/h, s, m). With a
    ``profile`` (which must cover ``[x_start, x_end]``) the steps follow it and ``speed_kmh``
    is the nominal speed."""
    sim = case.simulation
    dt = float(sim.time_step if time_step is None else time_step)
    v = float(sim.speed_kmh if speed_kmh is None else speed_kmh) / 3.6
    xs = float(case.mast_x[sim.contact_start_mast - 1] if x_start is None else x_start)
    xe = float(case.mast_x[sim.analysis_masts[1] - 1] + END_MARGIN_M if x_end is None else x_end)
    if profile is None:
        n = int(np.floor((xe - xs) / (v * dt) + 1e-9))
        return TimeGrid(xs, xe, v, dt, n)
    if not profile.covers(xs, xe):
        raise UserError(
            f"speed profile: covers x {profile.x[0]:g}..{profile.x[-1]:g} m, the run needs "
            f"{xs:g}..{xe:g} m"
        )
    if profile.constant:  # the constant-speed count, bit for bit
        n = int(np.floor((xe - xs) / (profile.v[0] * dt) + 1e-9))
    else:
        n = int(np.floor(profile.time_to(xs, xe) / dt + 1e-9))
    return TimeGrid(xs, xe, v, dt, n, profile)
