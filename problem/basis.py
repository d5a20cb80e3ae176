"""The modal basis of a forward spec, collectively on a communicator (worker ranks import this:
no Prefect). Target of :func:`problem.evaluator_ranks.run_collective` in the ``modal-basis``
task."""

from __future__ import annotations

import time

from problem.setup import build_setup, init_petsc, shared_setup
from problem.spec import ForwardSpec

__all__ = ["collective_basis"]


def collective_basis(comm, forward: dict) -> dict:
    """Solve (or load from the cache) the modal basis of ``forward`` on every rank of ``comm``
    together (SLEPc spectrum slicing over the ranks); ``comm=None``: this process alone.

    Returns modes, highest frequency (Hz), ``source`` (``cache`` or ``solve``), wall time (s),
    the ranks that took part and the fingerprint's start.
    """
    t0 = time.perf_counter()
    spec = ForwardSpec.from_dict(forward)
    if comm is None or comm.Get_size() == 1:
        setup = shared_setup(spec)
        ranks = 1
    else:
        from mpi4py import MPI

        # PETSc on COMM_SELF, as a worker rank's forward will need it; the solve's objects
        # live on ``comm``
        init_petsc(spec.petsc_options, MPI.COMM_SELF)
        setup = build_setup(spec, comm)
        ranks = comm.Get_size()
    b = setup.basis
    return {
        "case": setup.case.name,
        "modes": int(b.n_modes),
        "highest_frequency_hz": float(b.frequency_hz[-1]),
        "source": str(b.info.get("source", "solve")),
        "cache_hit": str(b.info.get("source", "solve")) == "cache",
        "ranks": ranks,
        "wall_time_s": time.perf_counter() - t0,
        "fingerprint": str(b.fingerprint)[:16],
    }
