"""Twin contact wires: at the design, the TOTAL contact force sees the sum of a dropper pair's
two length deviations and (to first order) not their difference; each wire's own force sees
the difference strongly.

The pantograph head is one vertical DOF pressing both wires through two 50 000 N/m penalty
springs, and the two wires are nearly identical, so a difference direction D = (e_w1 - e_w2)/sqrt2
moves force from one wire to the other while the total stays put; the sum direction
S = (e_w1 + e_w2)/sqrt2 moves the total. Measured on ca220-small, span 3, as-designed geometry,
central differences of 0.1 mm (the 60 Hz per-wire column: 1 mm), RMS over the analysis
sector (N/mm):

| basis | S, total force | D/S, total force | D/S, per-wire force |
|---|---|---|---|
| 30 Hz (this test) | 0.232..0.311 | 0.043..0.071 | >= 15.8 |
| 60 Hz (CLI default, ``studies/identifiability.py``) | 0.229..0.300 | 0.045..0.071 | >= 15 |

This holds only where both wires touch, and only for small steps, hence 0.1 mm: with 1 mm steps
the two positions where one wire's raw force under the dropper already dips to 7..20 N lose
contact on one wire and D/S rises to 0.3. At the as-built reference (``as_built_reference``,
seed 3: the head touches only one wire over half the sector) the total force's D/S is 3.8..8.2
(30 Hz basis) and this test's D/S assertion fails (checked by running it about that geometry).
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow

F_MAX_HZ = 30.0  # few modes (fast); the contrast is that of the 60 Hz default (docstring)
STEP_M = 1e-4  # central-difference step along the unit direction: linear regime


def _sector_forces(forward, window, theta):
    """Filtered total (n,) and per-wire (2, n) contact forces on the sector samples (N)."""
    from fem.signal import lowpass

    ds = forward.run(theta)
    grid = forward.x_grid
    m = window.mask(grid)
    dt = float(ds.attrs["time_step_s"])
    f_cut = forward.setup.case.simulation.filter_cutoff_hz
    raw = ds.contact_force_wire.values
    wire = np.stack([np.interp(grid, ds.x.values, lowpass(raw[:, w], dt, f_cut)) for w in (0, 1)])
    return forward.force(ds)[m], wire[:, m]


def test_pair_difference_is_invisible_in_the_total_force_but_not_per_wire(basis_cache):
    from inverse.objective import Window
    from problem.forward import CatenaryForward, sample_grid
    from problem.setup import shared_setup
    from problem.spec import ForwardSpec

    cache = str(basis_cache)
    s = shared_setup(ForwardSpec("ca220-small", f_max=F_MAX_HZ, cache_dir=cache))
    case, layout = s.case, s.layout_full
    a0, a1 = case.simulation.analysis_masts
    window = Window("sector", float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    forward = CatenaryForward(s, layout, sample_grid(s), restart=False)
    span = case.identified_spans[0]
    ratio_total, ratio_wire, slope_s = [], [], []
    for names in layout.pairs(span):
        i1, i2 = (layout.index(n) for n in sorted(names, key=lambda n: layout[n].wire))
        assert (layout.parameters[i1].wire, layout.parameters[i2].wire) == (1, 2)
        rms = {}
        for name, sign in (("S", 1.0), ("D", -1.0)):
            v = layout.zeros()
            v[i1], v[i2] = np.sqrt(0.5), sign * np.sqrt(0.5)
            tp, wp = _sector_forces(forward, window, STEP_M * v)
            tm, wm = _sector_forces(forward, window, -STEP_M * v)
            rms[name] = (
                np.sqrt(np.mean(((tp - tm) / (2 * STEP_M)) ** 2)),
                np.sqrt(np.mean(((wp - wm) / (2 * STEP_M)) ** 2, axis=1)),
            )
        slope_s.append(rms["S"][0] * 1e-3)
        ratio_total.append(rms["D"][0] / rms["S"][0])
        ratio_wire.append(np.min(rms["D"][1] / rms["S"][1]))
    print(
        f"span {span}: S slope {min(slope_s):.3f}..{max(slope_s):.3f} N/mm; total D/S "
        f"{min(ratio_total):.3f}..{max(ratio_total):.3f}; per-wire D/S min {min(ratio_wire):.1f}"
    )
    assert len(ratio_total) == len(case.spans[span - 1].dropper_x)
    assert min(slope_s) > 0.05  # the sum direction is seen: the derivatives are not noise
    assert max(ratio_total) < 0.25  # measured <= 0.071: the difference is near invisible
    assert min(ratio_wire) > 5.0  # measured >= 15: a per-wire measurement would see it
