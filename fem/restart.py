"""Initial contact and the restart hand-over: where the pantograph first presses the wires, and a
saved dynamic state carried over to another static state (geometry changed ahead only)."""

from __future__ import annotations

import numpy as np

from fem.dynamic_state import DynamicState
from fem.path_geometry import PathGeometry, wire_static_at

__all__ = ["RESTART_REVISION", "follow_static_change", "initial_contact"]


def initial_contact(geo: PathGeometry, pm, x0: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Head height H (m) pressing the wires with the static force; per-wire forces (N); z (m)."""
    zs = np.array([geo.static_height(0, x0), geo.static_height(1, x0)])
    kc, F0 = pm.contact_stiffness, pm.static_force
    lo, hi = np.sort(zs)
    H = lo + F0 / kc  # only the lower wire touched
    if H > hi:
        H = 0.5 * (lo + hi + F0 / kc)  # both wires touched
    F = kc * np.maximum(0.0, H - zs)
    z = pm.static_displacement(float(F.sum()))
    return H, F, z


# 2: a restart on another static state carries the pantograph over; results of
# restarted runs differ from revision 1's, so resume keys include it
RESTART_REVISION = 2


def follow_static_change(state: DynamicState, geo: PathGeometry, pm) -> DynamicState:
    """The restart ``state`` carried over to the static state of ``geo``.

    A candidate whose geometry differs ahead of the restart still has a slightly different
    static wire height at the restart point (a dropper's static change spills tens of metres
    upstream). The candidate's own run has its pantograph following that height; the saved
    state's pantograph follows the incumbent's. Without a correction the head starts pressed
    into (or lifted off) the candidate's wire by the height difference, and the penalty
    contact turns that into a force transient; on ``ca220-small`` it was 70-100 % of a 0.2 mm
    Jacobian column of the first dropper pair of a span, restarting 10-20 m before it. The
    pantograph displacements and velocities are moved by its quasi-static response to the
    change of the touched wires' static height (m) and slope (1, times the speed) at the
    restart point, the contact set kept; the catenary's modal state is kept."""
    if state.wire_static is None:
        return state
    now = wire_static_at(geo, state.x)
    dh, dslope = (now - state.wire_static).T
    touched = state.contact.astype(bool)
    if not touched.any():
        return state
    kc = pm.contact_stiffness
    a = pm.K.copy()
    a[0, 0] += kc * touched.sum()
    unit = np.linalg.solve(a, np.array([kc, 0.0, 0.0]))  # response to 1 m of imposed height
    out = state.copy()
    out.z = out.z + unit * float(dh[touched].sum())
    out.zd = out.zd + unit * state.speed_now * float(dslope[touched].sum())
    out.wire_static = now
    return out
