"""The misfit flag: chi2/nu above its 99.9 % quantile under noise alone, exactly there."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from inverse.misfit import chi2_limit_per_nu, misfit_warnings


def test_the_limit_is_the_quantile_and_the_warning_fires_exactly_above_it():
    nu = np.array([4.0, 87.3, 1000.0])
    limit = chi2_limit_per_nu(nu)
    np.testing.assert_allclose(chi2.sf(limit * nu, nu), 1e-3, rtol=1e-9)
    # closed form for large nu: 1 + z sqrt(2 / nu), z = 3.09 for 0.999 (within 2 % at nu 1000)
    assert limit[2] == pytest.approx(1 + 3.0902 * np.sqrt(2 / 1000), rel=0.02)
    names = ("force:a.csv", "survey:s.csv", "force:b.nc")
    below = limit * nu * (1 - 1e-9)
    assert misfit_warnings(names, below, nu) == []
    above = below.copy()
    above[1] = limit[1] * nu[1] * (1 + 1e-9)
    (line,) = misfit_warnings(names, above, nu)
    assert line.startswith(f"block survey:s.csv ends at chi2/nu {limit[1]:.4g}, above ")
    # the raw record fitted as filtered (the measurement): chi2/nu 27 588
    assert len(misfit_warnings(("force:rec.csv",), np.array([27588.0 * 90]), np.array([90.0])))
