"""Test support: the dense-basis ca220-small setup and the runs recorded before the kernel split
(``tests/data/kernel_before_split.npz``, written by ``tests/data/record_kernel_fixture.py``)."""

from __future__ import annotations

import os
import types
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from mpi4py import MPI

X_END = 112.0  # m: from mast 2 (40 m) into span 3, past mast 3 (95 m)

# name -> run_outputs() keywords (RunSettings fields, save_state_at); every kernel path:
# float64/float32 rows, static correction with and without the dropper residual flexibility,
# a run split by a saved state, slack off
RUNS = {
    "f64": dict(float32_rows=False, save_state_at=80.0),
    "f32": dict(float32_rows=True),
    "f64_800_dropper_rf": dict(float32_rows=False, n_modes=800, dropper_correction=True),
    "f64_no_slack_no_rf": dict(float32_rows=False, slack=False, static_correction=False),
}

OUTPUTS = (
    "contact_force_filtered",
    "contact_force_wire",
    "wire_height_at_contact",
    "pantograph_displacement",
    "uplift_steady_arm",
    "n_slack_droppers",
    "dropper_slack_count",
)


BASIS_FILE = "dense-basis.npy"


def dense_small(folder: Path | None = None):
    """ca220-small on a 2 m mesh with its complete modal basis (dense eigh, 2151 DOFs).

    With ``folder``, the eigenpairs (about 10 s of CPU) are read from ``folder/dense-basis.npy``
    when a process wrote them there before, else solved and written: one solve per test run,
    the same bits in every process that reads them.
    """
    from fem.assembly import linearised_operators
    from fem.case import load_case
    from fem.model import discretize
    from fem.static import form_find, solve_static

    case = load_case("ca220-small")
    model = discretize(case, 2.0)
    design = form_find(model, MPI.COMM_SELF)
    static = solve_static(model, design, None, MPI.COMM_SELF)
    K, M = linearised_operators(model, static)
    stored = None if folder is None else folder / BASIS_FILE
    if stored is not None and stored.exists():
        pairs = np.load(stored)
        lam, V = pairs[0], pairs[1:]
    else:
        lam, V = sla.eigh(K.toarray(), M.toarray())
        if stored is not None:
            tmp = stored.with_suffix(f".{os.getpid()}.tmp")
            with open(tmp, "wb") as f:
                np.save(f, np.vstack([lam[None, :], V]))
            os.replace(tmp, stored)
    rows = model.dynamic_dofs()
    basis = types.SimpleNamespace(
        frequency_hz=np.sqrt(np.maximum(lam, 0.0)) / (2 * np.pi),
        dof=rows,
        shapes=np.ascontiguousarray(V[rows]),
        fingerprint="dense-test",
    )
    return types.SimpleNamespace(case=case, model=model, design=design, static=static, basis=basis)


def run_outputs(small, save_state_at: float | None = None, **settings) -> dict[str, np.ndarray]:
    """The kernel's outputs of one ``simulate`` run to ``X_END`` (arrays by variable name);
    ``settings``: fields of :class:`fem.run_settings.RunSettings`."""
    from fem.dynamics import simulate
    from fem.run_settings import RunSettings

    run = RunSettings(x_end=X_END, **settings)
    ds = simulate(small.model, small.static, small.basis, run, save_state_at=save_state_at)
    return {k: np.asarray(ds[k].values) for k in OUTPUTS}
