"""Misfit flags: a data block whose chi2 is above what noise alone gives 999 times in 1000."""

from __future__ import annotations

import numpy as np

__all__ = ["MISFIT_PROBABILITY", "chi2_limit_per_nu", "misfit_warnings"]

MISFIT_PROBABILITY = 0.999  # a block is flagged above this quantile of chi2 under noise alone


def chi2_limit_per_nu(nu: np.ndarray, probability: float = MISFIT_PROBABILITY) -> np.ndarray:
    """The ``probability`` quantile of chi2 with ``nu`` degrees of freedom, divided by ``nu``
    (dimensionless; ``nu`` may be fractional, at least 1e-12)."""
    from scipy.stats import chi2

    nu = np.maximum(np.asarray(nu, dtype=float), 1e-12)
    return chi2.ppf(probability, nu) / nu


def misfit_warnings(names, chi2: np.ndarray, nu: np.ndarray) -> list[str]:
    """One line per block whose chi2/nu exceeds its :data:`MISFIT_PROBABILITY` quantile."""
    chi2 = np.asarray(chi2, dtype=float)
    nu = np.maximum(np.asarray(nu, dtype=float), 1e-12)
    limit = chi2_limit_per_nu(nu)
    return [
        f"block {name} ends at chi2/nu {c / n:.4g}, above {lim:.3g} (its "
        f"{MISFIT_PROBABILITY:.1%} quantile under noise alone): the model, the stated noise std "
        "or the record's form does not fit these data; do not trust the intervals"
        for name, c, n, lim in zip(names, chi2, nu, limit, strict=True)
        if c / n > lim
    ]
