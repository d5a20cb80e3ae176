"""Loading the cached basis and computing / loading the residual flexibility (full ca220).

Usage: python -m benchmarks.residual_flexibility  (needs the 12 000-mode basis in the cache,
``$CATENARY_CACHE_DIR``; prints load, selected-inverse, compute and cached-load times)
"""

import os
import time

import numpy as np
from mpi4py import MPI

from fem import modal_system as msys
from fem.assembly import linearised_operators
from fem.case import load_case
from fem.modal_basis import compute_modal_basis
from fem.model import discretize
from fem.path_geometry import path_geometry
from fem.residual_flexibility import stiffness_inverse
from fem.static import form_find, solve_static

model = discretize(load_case("ca220"))
design = form_find(model, MPI.COMM_SELF)
st = solve_static(model, design, None, MPI.COMM_SELF)
t = time.perf_counter()
basis = compute_modal_basis(
    model,
    st,
    MPI.COMM_SELF,
    n_modes=12000,
    cache_dir=os.environ.get("CATENARY_CACHE_DIR", os.path.expanduser("~/.cache/catenary")),
)
print(f"basis load {time.perf_counter() - t:.2f} s", basis.info.get("source"))
K, _ = linearised_operators(model, st)
geo = path_geometry(model, st)
dof_x = np.zeros(K.shape[0])
free = model.dof >= 0
dof_x[model.dof[free]] = np.broadcast_to(model.mesh.xyz[:, :1], model.dof.shape)[free]
t = time.perf_counter()
inv = stiffness_inverse(K, np.stack([geo.dof_uz, geo.dof_beta], 1), geo.node_x, 5.0, dof_x=dof_x)
print(
    f"banded selected inverse: {time.perf_counter() - t:.2f} s, "
    f"half-bandwidth {inv.bandwidth} (K: {inv.structural_bandwidth})"
)
t = time.perf_counter()
rf = msys._compute_residual_flexibility(model, st, basis, 12000, 5.0)
print(f"residual flexibility (contact + droppers, 12000 modes): {time.perf_counter() - t:.2f} s")
t = time.perf_counter()
msys._RF_CACHE.clear()
msys.contact_residual_flexibility(model, st, basis, 12000)
print(f"from the disk cache: {time.perf_counter() - t:.2f} s")
