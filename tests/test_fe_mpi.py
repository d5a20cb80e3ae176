"""The FE forward on MPI ranks: a BO batch evaluated by MPIEvaluator (forwards built on the
worker ranks from the picklable factory) equals the serial evaluation, bit for bit.

Regression: a worker rank builds its forward later than rank 0; PETSc must then be initialised
on COMM_SELF there (``problem.setup.init_petsc``), or its collective initialisation on
COMM_WORLD waits forever.
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from catenary.cli import main
from inverse.evaluator import EvalRequest, SerialEvaluator
from inverse.mpi_evaluator import mpi_evaluator
from problem.identification import build_problem
from problem.spec import ForwardSpec, IdentificationSpec, Observation

pytestmark = pytest.mark.mpi


def test_fe_batch_on_ranks_equals_serial(tmp_path_factory, request):
    comm = MPI.COMM_WORLD
    base = comm.bcast(str(tmp_path_factory.mktemp("fe-mpi")) if comm.rank == 0 else None)
    # one process: the run's shared basis cache; under mpirun each rank's base folder differs
    cache = str(request.getfixturevalue("basis_cache")) if comm.size == 1 else f"{base}/cache"
    ref = f"{base}/reference.nc"  # synth runs collectively; rank 0 writes it
    argv = ["synth", "ca220-small", "--seed", "2", "--dropper-spans", "3:3", "--f-max", "20"]
    assert main([*argv, "--cache-dir", cache, "--out", ref]) == 0
    comm.barrier()
    fwd = ForwardSpec("ca220-small", f_max=20.0, cache_dir=cache)
    problem = build_problem(IdentificationSpec(fwd, (Observation("force", ref),), "A4", (3, 3)))
    rng = np.random.default_rng(0)
    lo, hi = problem.layout.lower, problem.layout.upper
    requests = [EvalRequest(rng.uniform(lo, hi)) for _ in range(3)]
    with mpi_evaluator(comm, problem.forward_factory, timeout=300) as ev:
        if ev is None:
            return
        parallel = ev.map(requests)
        serial = SerialEvaluator(problem.forward_factory.build()).map(requests)
        for a, b in zip(parallel, serial, strict=True):
            assert np.array_equal(a.force, b.force)
        assert not np.array_equal(parallel[0].force, parallel[1].force)
