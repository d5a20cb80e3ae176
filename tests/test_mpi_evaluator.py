"""MPIEvaluator on the toy forward: same results as SerialEvaluator, clean failures, resume.

Runs serially (one rank: local evaluation) and under ``mpirun -n 2 python -m pytest -m mpi``
(rank 0 drives, rank 1 serves). Every test uses its own duplicate of the communicator.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from inverse.evaluator import EvalRequest, SerialEvaluator
from inverse.mpi_evaluator import (
    BatchError,
    ForwardFactory,
    MPIEvaluator,
    mpi_evaluator,
)
from tests.conftest import FAST_TOY_CONFIG as FAST
from tests.support.toy_factory import toy_problem

pytestmark = pytest.mark.mpi


@pytest.fixture
def pcomm(comm):
    c = comm.Dup()
    yield c
    c.Free()


def _problem(**forward_kwargs):
    return toy_problem(**forward_kwargs)


def _shared_path(pcomm, tmp_path, name):
    """A path chosen by rank 0, known to every rank (ranks have different tmp_paths)."""
    return pcomm.bcast(str(tmp_path / name) if pcomm.Get_rank() == 0 else None, root=0)


def _requests(layout, n, seed=0):
    rng = np.random.default_rng(seed)
    inc = rng.uniform(layout.lower, layout.upper)
    out = []
    for _ in range(n):
        th = inc.copy()
        th[:2] = rng.uniform(layout.lower[:2], layout.upper[:2])
        out.append(EvalRequest(th, float(layout.x[0]) - 1.0, inc))
    return out


def test_batch_equals_serial_bitwise(pcomm):
    prob = _problem(honour_restart=True)
    reqs = _requests(prob.layout, 5)
    with mpi_evaluator(pcomm, prob.forward_factory, timeout=60) as ev:
        if ev is not None:
            got = ev.map(reqs)
            ref = SerialEvaluator(prob.forward_factory.build()).map(reqs)
            assert len(got) == 5
            for a, b in zip(got, ref, strict=True):
                assert np.array_equal(a.force, b.force)
                assert a.info == b.info
                assert a.wall_time > 0
            # different candidates give different forces: order really is preserved
            assert not np.array_equal(got[0].force, got[1].force)
            size = pcomm.Get_size()
            assert ev.n_workers == size
            assert ev.rank_simulations == [len(range(r, 5, size)) for r in range(size)]
            assert ev.map([]) == []


def test_a4_run_equals_serial(pcomm, tmp_path):
    from inverse.bo.identify import identify

    prob = _problem()
    with mpi_evaluator(pcomm, prob.forward_factory, timeout=60) as ev:
        if ev is not None:
            kw = {"case_fingerprint": prob.case_fingerprint, "true_theta": prob.true_theta}
            args = (prob.layout, ev, prob.reference, "A4", FAST)
            r_mpi = identify(*args, tmp_path / "mpi.nc", **kw)
            ser = SerialEvaluator(prob.forward_factory.build())
            r_ser = identify(prob.layout, ser, prob.reference, "A4", FAST, tmp_path / "s.nc", **kw)
            assert np.array_equal(r_mpi.best_theta, r_ser.best_theta)
            assert r_mpi.best_error == r_ser.best_error
            assert np.array_equal(r_mpi.error_history, r_ser.error_history)
            assert r_mpi.n_simulated == r_ser.n_simulated == 50  # 1 + 6 x 8 + 1
            assert r_mpi.best_error < 0.5 * r_mpi.initial_error
            assert ev.n_simulations == 50


def test_worker_exception_names_candidate_and_rank(pcomm, tmp_path):
    size = pcomm.Get_size()
    bad = size - 1  # rank 1 under mpirun -n 2, rank 0 serially
    marker = _shared_path(pcomm, tmp_path, "fail-once")
    prob = _problem(fail_marker=marker, fail_rank=bad)
    with mpi_evaluator(pcomm, prob.forward_factory, timeout=60) as ev:
        if ev is not None:
            open(marker, "w").close()
            reqs = _requests(prob.layout, 4, seed=3)
            with pytest.raises(BatchError) as info:
                ev.map(reqs)
            msg = str(info.value)
            # the first candidate of rank `bad` is candidate `bad` (round robin)
            assert f"candidate {bad} on rank {bad}" in msg
            assert "injected failure" in msg
            assert [(j, r) for j, r, _ in info.value.failures] == [(bad, bad)]
            # the pool survives: the same batch now succeeds and equals the serial result
            got = ev.map(reqs)
            ref = SerialEvaluator(_problem().forward_factory.build()).map(reqs)
            assert all(np.array_equal(a.force, b.force) for a, b in zip(got, ref, strict=True))


def test_hung_worker_times_out_naming_rank(pcomm, tmp_path):
    if pcomm.Get_size() < 2:
        pytest.skip("a batch timeout needs a worker rank (run under mpirun -n 2)")
    marker = _shared_path(pcomm, tmp_path, "hang-once")
    prob = _problem(hang_marker=marker, hang_rank=1, hang_seconds=1.5)
    with mpi_evaluator(pcomm, prob.forward_factory, timeout=0.5) as ev:
        if ev is not None:
            open(marker, "w").close()
            reqs = _requests(prob.layout, 2, seed=4)
            with pytest.raises(BatchError) as info:
                ev.map(reqs)
            assert "candidate 1 on rank 1: no answer within the batch timeout" in str(info.value)
            assert ev.unresponsive == {1}
            ev.timeout = 30.0
            got = ev.map(reqs)  # the late answer of the failed batch is discarded
            ref = SerialEvaluator(_problem().forward_factory.build()).map(reqs)
            assert all(np.array_equal(a.force, b.force) for a, b in zip(got, ref, strict=True))
            assert ev.unresponsive == set()


def test_failed_run_resumes_to_same_answer(pcomm, tmp_path):
    """A rank that raises mid-run fails identify cleanly; the rerun replays and ends the same."""
    from inverse.bo.identify import identify

    size = pcomm.Get_size()
    marker = _shared_path(pcomm, tmp_path, "fail-mid-run")
    faulty = _problem(fail_marker=marker, fail_rank=size - 1, fail_after_calls=10)
    clean = _problem()
    assert faulty.case_fingerprint == clean.case_fingerprint
    kw = {"case_fingerprint": clean.case_fingerprint}
    with mpi_evaluator(pcomm, faulty.forward_factory, timeout=60) as ev:
        if ev is not None:
            open(marker, "w").close()
            out = tmp_path / "run.nc"
            with pytest.raises(BatchError, match=rf"on rank {size - 1}: .*injected failure"):
                identify(faulty.layout, ev, faulty.reference, "A4", FAST, out, **kw)
            if out.exists():  # the partial result of the finished subproblems, marked incomplete
                with xr.open_dataset(out) as part:
                    assert int(part.attrs["complete"]) == 0
            again = identify(faulty.layout, ev, faulty.reference, "A4", FAST, out, **kw)
            ser = SerialEvaluator(clean.forward_factory.build())
            ref = identify(clean.layout, ser, clean.reference, "A4", FAST, tmp_path / "r.nc", **kw)
            assert np.array_equal(again.best_theta, ref.best_theta)
            assert again.best_error == ref.best_error
            # replayed: the initial run + the batches of 4 that finished before the 11th call of
            # the failing rank (serial: 2 batches; 2 ranks, 2 candidates per batch each: 5)
            assert again.n_replayed == {1: 1 + 2 * 4, 2: 1 + 5 * 4}[size]
            assert again.n_replayed + again.n_simulated == ref.n_simulated


def test_factory_errors_are_reported(pcomm):
    bad = ForwardFactory("tests.support.toy_factory:no_such_factory", {})
    if pcomm.Get_rank() == 0:
        with pytest.raises(AttributeError, match="no_such_factory"):
            with mpi_evaluator(pcomm, bad):
                pass
    else:
        with mpi_evaluator(pcomm, bad) as ev:
            assert ev is None
    # the failed pool left no worker answer in flight: the next pool on the same communicator
    # starts clean (CI once read the failed build's late 'ready' in the next test's pool)
    good = _problem()
    with mpi_evaluator(pcomm, good.forward_factory, timeout=60) as ev:
        if ev is not None:
            reqs = _requests(good.layout, pcomm.Get_size(), seed=2)
            assert len(ev.map(reqs)) == len(reqs)
    with pytest.raises(ValueError, match="module:function"):
        ForwardFactory("no_colon").build()
    if pcomm.Get_rank() != 0:
        return
    with pytest.raises(RuntimeError, match="rank 0"):
        MPIEvaluator(_FakeComm(1), bad)


class _FakeComm:
    def __init__(self, rank):
        self.rank = rank

    def Get_rank(self):
        return self.rank


def test_ranks_simulate_concurrently(pcomm):
    """A worker's (large, rendezvous) reply must not wait until rank 0 has finished its own
    share: with 4 requests of 0.5 s on 2 ranks (rank 0 takes 0 and 2, rank 1 takes 1 and 3),
    rank 1 starts request 3 while rank 0 still sleeps in request 2 (with the wait it would
    start 0.5 s after). Checked on the calls' own start and end times: margins on the batch's
    wall time failed on a loaded machine."""
    delay = 0.5
    prob = _problem(delay=delay)
    reqs = _requests(prob.layout, 4, seed=5)
    with mpi_evaluator(pcomm, prob.forward_factory, timeout=60) as ev:
        if ev is not None:
            ev.map(reqs[:1] * pcomm.Get_size())  # warm-up every rank
            res = ev.map(reqs)
            assert all(r.wall_time >= delay for r in res)
            if pcomm.Get_size() == 2:
                assert ev.rank_simulations[1] == 2 + 1  # with the warm-up's
                assert res[1].info["started"] < res[0].info["finished"]
                assert res[3].info["started"] < res[2].info["finished"]
