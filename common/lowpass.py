"""The zero-phase Butterworth low-pass that both the simulated and the measured force see."""

from __future__ import annotations

import numpy as np

from common.errors import UserError

__all__ = ["lowpass"]


def lowpass(
    signal: np.ndarray, time_step: float, cutoff_hz: float = 20.0, order: int = 4
) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward, ``scipy.signal.sosfiltfilt``).

    Parameters
    ----------
    signal : (n,) samples at a constant ``time_step`` (s).
    cutoff_hz : Hz, -3 dB frequency of the single pass (the two passes give -6 dB there).
    order : order of the single-pass filter (the zero-phase result has twice the roll-off).
    """
    from scipy.signal import butter, sosfiltfilt

    x = np.asarray(signal, dtype=float)
    fs = 1.0 / time_step
    if not 0.0 < cutoff_hz < 0.5 * fs:
        raise UserError(
            f"filter: cutoff_hz: must be in (0, {0.5 * fs:g}) Hz (Nyquist), got {cutoff_hz}"
        )
    if order < 1 or order > 12:
        raise UserError(f"filter: order: must be in 1..12, got {order}")
    sos = butter(order, cutoff_hz, btype="low", fs=fs, output="sos")
    return sosfiltfilt(sos, x)
