"""How a pantograph run is simulated: speed, modes, time grid, slack, windows, corrections.

One frozen :class:`RunSettings` is what :func:`fem.dynamics.simulate` and
:func:`fem.dynamics.simulate_batch` take; its defaults are the ones users run. ``None`` means
"the case's value" (``case.simulation``) or "derived from the case" (the path's ends).
"""

from __future__ import annotations

from dataclasses import dataclass

from fem.speed_profile import SpeedProfile


@dataclass(frozen=True)
class RunSettings:
    """Settings of one run (or one batch) of the modal time loop.

    Attributes
    ----------
    speed_kmh : km/h (None: the case's); with a ``speed_profile``, the run's nominal speed.
    speed_profile : v(x), m/s against m (``fem.speed_profile.SpeedProfile``) that sets the
        pantograph position of every step; it must cover the run. None: constant
        ``speed_kmh``. A restart must use the profile of the run it continues.
    n_modes : the lowest modes of the basis used (None: all).
    time_step : s (None: the case's).
    x_start : m, contact start (None: the case's ``contact_start_mast``; a restart keeps the
        saved run's).
    x_end : m, end of the run (None: 5 m past the last analysis mast, for the filter's edge).
    slack : model dropper slack (False: linear droppers).
    window_behind, window_ahead : m, dropper monitoring window (``fem.newmark_kernel``).
    window_steady_arm : m, steady arms within this distance have their uplift computed.
    static_correction : add the quasi-static residual flexibility of the truncated modes to
        the contact law (mode-acceleration correction, ``fem.residual_flexibility``).
        False: plain modal truncation.
    residual_band : m, band of the stored residual flexibility (>= 2 element lengths): the
        contact-contact result does not depend on it; dropper-contact couplings farther than
        this are dropped.
    dropper_correction : with ``static_correction``, also the slack droppers' residual
        flexibility (with each other, full; with the contact points, within the band).
        Off by default: measured not to help (``tests/test_dynamics.py``).
    float32_rows : the kernel reads shape and dropper rows in float32 (half the memory
        traffic per step; modal states and all sums stay float64; it changes the filtered
        force by ~1e-5 N, ``tests/test_dynamics.py``). False: float64 rows, the exact modal
        algebra (verification, Jacobian columns). A restart must use the setting of the run
        it continues to reproduce that run bit for bit.
    """

    speed_kmh: float | None = None
    speed_profile: SpeedProfile | None = None
    n_modes: int | None = None
    time_step: float | None = None
    x_start: float | None = None
    x_end: float | None = None
    slack: bool = True
    window_behind: float = 20.0
    window_ahead: float = 20.0
    window_steady_arm: float = 60.0
    static_correction: bool = True
    residual_band: float = 5.0
    dropper_correction: bool = False
    float32_rows: bool = True
