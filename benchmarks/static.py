"""Benchmark: form-finding plus one as-built static solve of a case (default: full ca220).

Prints wall times and peak memory. Run: ``.venv/bin/python -m benchmarks.static [CASE]``
(``make bench``). Target on this 2-core machine: under 5 s and 2 GB on one rank.
"""

from __future__ import annotations

import resource
import sys
import time

import numpy as np
from mpi4py import MPI


def main(case_name: str = "ca220") -> None:
    t0 = time.perf_counter()
    from fem.case import load_case
    from fem.model import discretize
    from fem.static import form_find, solve_static
    from problem.parameters import as_built_reference, layout_for, to_deviations

    t_import = time.perf_counter() - t0
    comm = MPI.COMM_WORLD
    case = load_case(case_name)
    t1 = time.perf_counter()
    model = discretize(case)
    t2 = time.perf_counter()
    design = form_find(model, comm)
    t3 = time.perf_counter()
    layout = layout_for(case)
    dev = to_deviations(case, layout, as_built_reference(case, seed=1))
    state = solve_static(model, design, dev, comm)
    t4 = time.perf_counter()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if comm.rank == 0:
        print(
            f"case {case.name}: {model.n_dof} DOFs, {model.mesh.n_droppers} droppers, "
            f"h = {model.element_size} m, {comm.size} rank(s)"
        )
        print(f"  imports            {t_import:6.2f} s")
        print(f"  discretize         {t2 - t1:6.2f} s")
        print(f"  form-finding       {t3 - t2:6.2f} s  ({design.report.iterations} Newton it)")
        print(f"  as-built static    {t4 - t3:6.2f} s  ({state.report.iterations} Newton it)")
        print(f"  total (no imports) {t4 - t1:6.2f} s")
        print(f"  peak RSS rank 0    {rss:6.0f} MB")
        print(f"  max |u| {np.max(np.abs(state.u)):.4f} m")


if __name__ == "__main__":
    main(*sys.argv[1:])
