"""Contact-force post-processing: EN 50318-style statistics (the low-pass is
:func:`common.lowpass.lowpass`, re-exported here)."""

from __future__ import annotations

import numpy as np

from common.errors import UserError
from common.lowpass import lowpass

__all__ = ["lowpass", "contact_statistics", "STAT_NAMES"]

STAT_NAMES = (
    "mean_contact_force",
    "std_contact_force",
    "max_contact_force",
    "min_contact_force",
    "stat_max_contact_force",
    "stat_min_contact_force",
    "contact_loss_percent",
)


def contact_statistics(
    force: np.ndarray, raw_force: np.ndarray | None = None, contact_threshold: float = 0.0
) -> dict[str, float]:
    """Statistics of the contact force over an analysis sector (N, %).

    Parameters
    ----------
    force : (n,) contact force (N) in the sector, usually filtered; gives mean, std (population,
        ddof=0), max, min, and the statistical extremes mean +/- 3 std.
    raw_force : (n,) unfiltered force (N) for the contact-loss percentage (share of samples with
        force <= ``contact_threshold``); defaults to ``force``.
    """
    f = np.asarray(force, dtype=float)
    if f.size == 0:
        raise UserError("statistics: analysis sector: contains no samples")
    raw = f if raw_force is None else np.asarray(raw_force, dtype=float)
    mean = float(f.mean())
    std = float(f.std())
    return {
        "mean_contact_force": mean,
        "std_contact_force": std,
        "max_contact_force": float(f.max()),
        "min_contact_force": float(f.min()),
        "stat_max_contact_force": mean + 3.0 * std,
        "stat_min_contact_force": mean - 3.0 * std,
        "contact_loss_percent": float(100.0 * np.mean(raw <= contact_threshold)),
    }
