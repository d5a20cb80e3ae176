"""Time-step convergence of the 20 Hz filtered contact force on ca220-small (full model path:
static state, SLEPc basis, modal Newmark with contact, slack and static correction).

Measured (modes < 30 Hz): RMS vs dt = 2.5e-4 s: 2.09 N (2e-3 s), 0.507 N (1e-3 s), 0.102 N
(5e-4 s, the case default); the order p of e(dt) = C (dt^p - dt_ref^p) (the reference's own
error included) is 1.98, as average-acceleration Newmark should give (a straight line through
log e, which ignores the reference's error, gives 2.18).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import least_squares

from fem.dynamics import simulate
from fem.run_settings import RunSettings
from problem.setup import shared_setup
from problem.spec import ForwardSpec

pytestmark = pytest.mark.slow


def test_filtered_contact_force_converges_at_second_order(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("modes-cache"))
    s = shared_setup(ForwardSpec("ca220-small", f_max=30.0, cache_dir=cache))
    runs = {}
    for dt in (2e-3, 1e-3, 5e-4, 2.5e-4):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # dt = 2e-3 s is flagged as coarse, on purpose
            runs[dt] = simulate(s.model, s.nominal, s.basis, RunSettings(time_step=dt),
                                basis_static=s.nominal)  # fmt: skip
    x = np.linspace(s.case.mast_x[2], s.case.mast_x[4], 3000)

    def force(dt):
        return np.interp(x, runs[dt].x.values, runs[dt].contact_force_filtered.values)

    ref = force(2.5e-4)
    dts = np.array([2e-3, 1e-3, 5e-4])
    errs = np.array([np.sqrt(np.mean((force(dt) - ref) ** 2)) for dt in dts])
    # errors against a finer run: e(dt) = C (dt^p - dt_ref^p), fitted for (log C, p)
    dt_ref = 2.5e-4
    fit = least_squares(
        lambda q: np.log(errs) - q[0] - np.log(dts ** q[1] - dt_ref ** q[1]), [0.0, 2.0]
    )
    rate, misfit = fit.x[1], np.max(np.abs(fit.fun))
    print(f"filtered force RMS vs dt={dt_ref}: {errs} N, order {rate:.3f} (misfit {misfit:.4f})")
    assert rate == pytest.approx(2.0, abs=0.1)  # README: fitted rate 2.0 +- 0.1
    assert misfit < 0.02  # the three errors follow the one power law to 2 %
    assert errs[-1] < 0.5  # the case default dt = 5e-4 s
