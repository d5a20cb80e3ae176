"""Memory per MPI rank holding the cached modal basis and the kernel's rows (one node).

Each rank loads the basis from the cache, builds the modal system of the time loop with its
float32 rows (as ``simulate`` does) and reads every stored value once; then it prints its
resident set (RSS), its proportional set (PSS: shared pages divided among the processes
mapping them) and the shared part, from ``/proc/self/smaps_rollup``.

Usage (for before/after, ``PYTHONPATH=DIR`` selects the checkout whose ``fem`` is imported; the
line printed names it)::

    mpirun -n 2 python -m benchmarks.basis_memory [--case ca220] [--n-modes 12000]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def smaps_mib() -> dict[str, float]:
    out = {}
    for line in Path("/proc/self/smaps_rollup").read_text().splitlines()[1:]:
        key, val = line.split(":", 1)
        out[key.strip()] = float(val.split()[0]) / 1024.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="ca220")
    ap.add_argument("--n-modes", type=int, default=12000)
    args = ap.parse_args()
    import numpy as np
    from mpi4py import MPI

    from fem.case import load_case
    from fem.modal_basis import compute_modal_basis
    from fem.modal_system import modal_system
    from fem.model import discretize
    from fem.static import form_find, solve_static

    comm = MPI.COMM_WORLD
    model = discretize(load_case(args.case))
    design = form_find(model, MPI.COMM_SELF)
    static = solve_static(model, design, None, MPI.COMM_SELF)
    cache = os.environ.get("CATENARY_CACHE_DIR", os.path.expanduser("~/.cache/catenary"))
    basis = compute_modal_basis(model, static, comm, n_modes=args.n_modes, cache_dir=cache)
    sys_, _, _ = modal_system(model, static, basis, static_correction=False)
    rows32 = sys_.kernel_arrays(True)[0]
    touched = float(np.asarray(basis.shapes).sum()) + float(rows32.sum())  # read every page
    m = smaps_mib()
    line = (
        f"rank {comm.Get_rank()}/{comm.Get_size()} (fem from "
        f"{Path(sys.modules['fem'].__file__).parent.parent}): RSS {m['Rss']:.0f} MiB, "
        f"PSS {m['Pss']:.0f} MiB, shared {m['Shared_Clean'] + m['Shared_Dirty']:.0f} MiB "
        f"(basis {basis.shapes.nbytes / 2**20:.0f} MiB, float32 rows "
        f"{rows32.nbytes / 2**20:.0f} MiB; checksum of values {touched:.6e})"
    )
    for text in comm.gather(line, root=0) or []:
        print(text, flush=True)


if __name__ == "__main__":
    main()
