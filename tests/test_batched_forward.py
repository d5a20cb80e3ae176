"""Jacobian columns through the forward and the evaluators in one batched time loop: each
column equals its own run to 1e-9 N, its bits do not depend on the batch, and the MPI pool
(each rank's share in one call) gives the serial columns bit for bit.

The MPI test: ``mpirun -n 2 python -m pytest -m mpi -p no:cacheprovider
tests/test_batched_forward.py`` (on one rank the pool is serial and the test still holds).
"""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from inverse.evaluator import EvalRequest, SerialEvaluator
from tests.conftest import fe_spec
from tests.support.mpi_reference import seed3_record_on_ranks

RESTART = 80.0  # m: 15 m before span 3 (mast 3 at 95 m)
STEP = 2e-4  # m: the Jacobian's finite-difference step


def _setup(cache, ref):
    from problem.identification import build_problem

    problem = build_problem(fe_spec(cache, ref))
    return problem.forward_factory.kwargs["spec"], list(problem.layout.names)


def _columns(n: int, stop_x: float | None = None) -> list[EvalRequest]:
    """Five columns of span 3's droppers about an incumbent a few millimetres off the design."""
    inc = np.zeros(n)
    inc[::3] = 0.004  # m
    reqs = []
    for j in (0, 1, 5, 8, 15):
        theta = inc.copy()
        theta[j] += STEP
        reqs.append(EvalRequest(theta, restart_x=RESTART, incumbent=inc, stop_x=stop_x,
                                jacobian=True))  # fmt: skip
    return reqs


@pytest.fixture(scope="module")
def forward(fe_reference):
    from problem.forward import make_forward

    _folder, cache, ref = fe_reference
    spec, names = _setup(cache, ref)
    return make_forward(spec, names), len(names)


def test_columns_equal_their_single_runs(forward):
    fwd, n = forward
    reqs = _columns(n)
    batch = fwd.batch(reqs)
    assert all(r.info["batch"] == len(reqs) and r.info["restarted"] == 1 for r in batch)
    worst = 0.0
    for req, res in zip(reqs, batch, strict=True):
        single = fwd._single(req)  # the single-run kernel
        worst = max(worst, float(np.max(np.abs(res.force - single.force))))
        np.testing.assert_allclose(
            res.observables["contact_height"], single.observables["contact_height"], atol=1e-12
        )
    print(f"max |F_batch - F_single| = {worst:.2e} N (filtered, on the grid)")
    assert worst < 1e-9  # N
    # a column is visible: the force moves by far more than the batch's rounding
    inc = fwd(EvalRequest(reqs[0].incumbent))
    assert np.max(np.abs(batch[0].force - inc.force)) > 1e-4


def test_a_column_does_not_depend_on_its_batch(forward):
    fwd, n = forward
    reqs = _columns(n)
    batch = fwd.batch(reqs)
    alone = fwd(reqs[3])  # a batch of one
    np.testing.assert_array_equal(alone.force, batch[3].force)
    mixed = fwd.batch([reqs[4], EvalRequest(reqs[0].theta), reqs[3]])  # with a full run
    np.testing.assert_array_equal(mixed[2].force, batch[3].force)
    np.testing.assert_array_equal(mixed[0].force, batch[4].force)
    assert "batch" not in mixed[1].info  # the full run took the single path
    serial = SerialEvaluator(fwd).map(reqs)
    for a, b in zip(serial, batch, strict=True):
        np.testing.assert_array_equal(a.force, b.force)


def test_stopped_columns_batch_together(forward):
    fwd, n = forward
    stop = 150.0  # m
    reqs = _columns(n, stop_x=stop)
    batch = fwd.batch(reqs)
    after = fwd.x_grid >= stop
    for req, res in zip(reqs, batch, strict=True):
        assert np.all(np.isnan(res.force[after])) and not np.any(np.isnan(res.force[~after]))
        assert np.max(np.abs(res.force[~after] - fwd._single(req).force[~after])) < 1e-9


@pytest.mark.mpi
def test_mpi_pool_gives_the_serial_columns(tmp_path_factory, request):
    from inverse.mpi_evaluator import ForwardFactory, mpi_evaluator
    from problem.forward import make_forward

    comm = MPI.COMM_WORLD
    if comm.size == 1:  # the same record as fe_reference's
        _folder, cache, ref = request.getfixturevalue("fe_reference")
    else:
        cache, ref = seed3_record_on_ranks(comm, tmp_path_factory, "batch-mpi")
    spec, names = _setup(cache, ref)
    reqs = _columns(len(names))
    factory = ForwardFactory("problem.forward:make_forward", {"spec": spec, "names": names})
    with mpi_evaluator(comm, factory) as ev:
        if ev is None:
            return
        pooled = ev.map(reqs)
        if comm.size > 1:
            assert all(n > 0 for n in ev.rank_simulations)
    serial = SerialEvaluator(make_forward(spec, names)).map(reqs)
    for a, b in zip(pooled, serial, strict=True):
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_array_equal(a.observables["contact_height"],
                                      b.observables["contact_height"])  # fmt: skip
