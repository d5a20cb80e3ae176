"""Geometry changes with a basis of the as-designed catenary: the run stays stable and close to
a run whose basis is extracted about the changed geometry itself.

Regression: a lateral bracket shift (Y_sa) tilts the droppers near the mast by ~0.03 rad and a
dropper length change alters EA/L0; if slack removed the *candidate's* axial stiffness instead
of the one the basis holds, the difference left a negative stiffness and the run diverged.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from fem.dynamics import simulate
from fem.modal_basis import compute_modal_basis
from fem.static import solve_static
from problem.setup import shared_setup
from problem.spec import ForwardSpec


@pytest.mark.slow
def test_bracket_and_dropper_changes_with_nominal_basis(basis_cache):
    cache = str(basis_cache)
    s = shared_setup(ForwardSpec("ca220-small", f_max=40.0, cache_dir=cache))
    lay = s.layout_full
    theta = lay.zeros()
    theta[lay.index("Y_sa.m03")] = 0.05
    theta[lay.index("H_sa.m04")] = -0.05
    for name in lay.span_names(3):
        theta[lay.index(name)] = -0.02  # shorter droppers: stiffer EA/L0 than in the basis
    static = solve_static(s.model, s.design, s.deviations(theta), MPI.COMM_SELF)
    shared = simulate(s.model, static, s.basis, basis_static=s.nominal)
    own_basis = compute_modal_basis(s.model, static, MPI.COMM_SELF, f_max=40.0)
    own = simulate(s.model, static, own_basis)
    f1 = shared.contact_force_filtered.values
    f2 = np.interp(shared.x.values, own.x.values, own.contact_force_filtered.values)
    sector = (shared.x.values >= s.case.mast_x[2]) & (shared.x.values <= s.case.mast_x[4])
    assert np.all(np.isfinite(f1)) and np.max(np.abs(f1)) < 1000.0
    rms = float(np.sqrt(np.mean((f1 - f2)[sector] ** 2)))
    print(f"nominal-basis vs own-basis RMS {rms:.3f} N (std {float(own.std_contact_force):.1f} N)")
    assert rms < 0.1 * float(own.std_contact_force)
