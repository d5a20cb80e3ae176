"""Survey values of a static state: heights and lateral positions of the wires at track points.

The static counterpart of a survey trolley or an optical measuring car: ``survey_values`` gives,
for each ``(x, wire, quantity)`` point, the height (z, m) or lateral position (y, m) of the wire
at x in the as-built static equilibrium (the height as the forward reads it,
:func:`fem.model.hermite_height`; linear for the lateral position, which the dynamics do not
read).
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError
from fem.model import Model, wire_height_at
from fem.static import StaticState

__all__ = ["WIRES", "survey_values"]

WIRES = {"messenger": 0, "contact1": 1, "contact2": 2}


def survey_values(model: Model, state: StaticState, points) -> np.ndarray:
    """(n,) m: the value of each ``(x, wire, quantity)`` point in ``state``."""
    pos = None
    out = np.empty(len(points))
    for k, (x, wire, quantity) in enumerate(points):
        if wire not in WIRES:
            raise UserError(f"survey: wire: must be one of {', '.join(WIRES)}, got {wire!r}")
        w = WIRES[wire]
        if quantity == "height":
            out[k] = float(wire_height_at(model, state.u, w, np.array([x]))[0])
        elif quantity == "lateral":
            if pos is None:
                pos = model.positions(state.u)
            nodes = model.mesh.wire_nodes[w]
            out[k] = float(np.interp(x, pos[nodes, 0], pos[nodes, 1]))
        else:
            raise UserError(f"survey: quantity: must be height or lateral, got {quantity!r}")
    return out
