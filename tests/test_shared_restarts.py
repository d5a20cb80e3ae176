"""The incumbent's saved states: one run for all restart points of a batch, handed to other
processes instead of rerun there, with the same bits; BO's batches reach each rank in one call.

The MPI tests: ``mpirun -n 2 python -m pytest -m mpi -p no:cacheprovider
tests/test_shared_restarts.py`` (on one rank the pool is serial and the tests still hold).
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from mpi4py import MPI

from inverse.evaluator import EvalRequest, SerialEvaluator
from tests.conftest import FAST_TOY_CONFIG, fe_spec
from tests.support.mpi_reference import seed3_record_on_ranks

RESTARTS = (70.0, 80.0)  # m: 25 and 15 m before span 3 (mast 3 at 95 m)
STEP = 2e-4  # m: the Jacobian's finite-difference step
_BUILT: list = []  # the forwards this process's factories built (test_mpi_*)


def _setup(cache, ref):
    from problem.identification import build_problem

    problem = build_problem(fe_spec(cache, ref))
    return problem.forward_factory.kwargs["spec"], list(problem.layout.names)


def _requests(n: int, candidate: bool = True) -> list[EvalRequest]:
    """Span 3's dropper columns at two restart points about one incumbent (and, with
    ``candidate``, a BO-style candidate restarted at the second: float32 rows)."""
    inc = np.zeros(n)
    inc[::3] = 0.004  # m
    reqs = []
    for x, j in zip(RESTARTS * 2, (0, 1, 5, 8), strict=True):
        theta = inc.copy()
        theta[j] += STEP
        reqs.append(EvalRequest(theta, restart_x=x, incumbent=inc, jacobian=True))
    if candidate:
        theta = inc.copy()
        theta[2] -= 0.003
        reqs.append(EvalRequest(theta, restart_x=RESTARTS[1], incumbent=inc))
    return reqs


@pytest.fixture(scope="module")
def spec_names(fe_reference):
    _folder, cache, ref = fe_reference
    return _setup(cache, ref)


def _fresh(spec_names):
    from problem.forward import make_forward

    return make_forward(*spec_names)  # the setup (model, basis) is shared, the states are not


def _assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.force, y.force)
        np.testing.assert_array_equal(x.observables["contact_height"],
                                      y.observables["contact_height"])  # fmt: skip


def test_one_incumbent_run_serves_every_restart_point(spec_names):
    fwd = _fresh(spec_names)
    reqs = _requests(len(spec_names[1]))
    batch = fwd.batch(reqs)
    assert fwd.n_incumbent_runs == 2  # float64 for the columns' two points, float32 for BO's
    assert all(r.info["restarted"] == 1 for r in batch)
    # each request alone, in a forward that saved only its own restart point: the same bits
    for req, res in zip(reqs, batch, strict=True):
        alone = _fresh(spec_names)
        _assert_same([alone(req)], [res])
        assert alone.n_incumbent_runs == 1
    # the restart points differ: the columns are not the same runs
    assert np.max(np.abs(batch[0].force - batch[2].force)) > 1e-6


def test_received_states_give_the_same_bits(spec_names):
    maker, taker = _fresh(spec_names), _fresh(spec_names)
    reqs = _requests(len(spec_names[1]))
    shared = maker.shared_state(reqs)
    assert len(shared) == 3  # two float64 points, one float32
    hist = {id(b.history) for b in shared.values()}
    assert len(hist) == 2  # the points of one run share one history
    taker.receive_shared_state(pickle.loads(pickle.dumps(shared, pickle.HIGHEST_PROTOCOL)))
    got = taker.batch(reqs)
    assert taker.n_incumbent_runs == 0
    _assert_same(got, maker.batch(reqs))
    assert maker.n_incumbent_runs == 2  # the batch found the states it had made


def make_counting_forward(**kwargs):
    """``problem.forward.make_forward`` whose forward this process keeps (to count its runs)."""
    from problem.forward import make_forward

    fwd = make_forward(**kwargs)
    _BUILT.append(fwd)
    return fwd


@pytest.mark.mpi
@pytest.mark.parametrize("ownership", ["round-robin", "planned"])
def test_mpi_ranks_take_the_incumbent_states_from_rank_0(tmp_path_factory, request, ownership):
    from inverse.mpi_evaluator import ForwardFactory, mpi_evaluator

    comm = MPI.COMM_WORLD
    if comm.size == 1:
        spec, names = request.getfixturevalue("spec_names")
    else:  # the same record as fe_reference's
        cache, ref = seed3_record_on_ranks(comm, tmp_path_factory, "share-mpi")
        spec, names = _setup(cache, ref)
    reqs = _requests(len(names))
    target = "tests.test_shared_restarts:make_counting_forward"
    factory = ForwardFactory(target, {"spec": spec, "names": names})
    _BUILT.clear()
    pooled = None
    with mpi_evaluator(comm, factory, ownership=ownership) as ev:
        if ev is not None:
            pooled = ev.map(reqs)
            if comm.size > 1:
                assert all(n > 0 for n in ev.rank_simulations)
    runs = comm.gather([f.n_incumbent_runs for f in _BUILT], root=0)
    if comm.rank != 0:
        return
    # rank 0 ran the incumbent once per precision for the whole batch; no other rank ran it
    assert runs[0] == [2] and all(r == [0] for r in runs[1:])
    serial = SerialEvaluator(make_counting_forward(spec=spec, names=names)).map(reqs)
    _assert_same(pooled, serial)


class _ShareRecorder:
    """A forward with ``batch`` that records the size of every share it is given."""

    def __init__(self, inner):
        self.inner = inner
        self.shares: list[int] = []

    def __call__(self, req):
        self.shares.append(1)
        return self.inner(req)

    def batch(self, requests):
        self.shares.append(len(requests))
        return [self.inner(r) for r in requests]


def make_recording_toy(**kwargs):
    """The toy forward wrapped in :class:`_ShareRecorder`, kept by this process."""
    from tests.support.toy_factory import make_toy_forward

    fwd = _ShareRecorder(make_toy_forward(**kwargs))
    _BUILT.append(fwd)
    return fwd


class _Sizes:
    """Passes batches on to ``ev``; records their sizes."""

    def __init__(self, ev):
        self.ev, self.sizes = ev, []

    @property
    def n_workers(self):
        return self.ev.n_workers

    def map(self, requests):
        self.sizes.append(len(requests))
        return self.ev.map(requests)


@pytest.mark.mpi
def test_bo_batches_reach_each_rank_in_one_call(tmp_path):
    from inverse.bo.identify import identify
    from inverse.mpi_evaluator import ForwardFactory, mpi_evaluator
    from tests.support.toy_factory import toy_problem

    comm = MPI.COMM_WORLD.Dup()
    prob = toy_problem(honour_restart=True)
    factory = ForwardFactory("tests.test_shared_restarts:make_recording_toy",
                             dict(prob.forward_factory.kwargs))  # fmt: skip
    _BUILT.clear()
    sizes = None
    with mpi_evaluator(comm, factory, timeout=120) as ev:
        if ev is not None:
            timed = _Sizes(ev)
            identify(prob.layout, timed, prob.reference, "A4", FAST_TOY_CONFIG,
                     tmp_path / "bo.nc")  # fmt: skip
            sizes = timed.sizes
    shares = comm.gather(_BUILT[0].shares, root=0)
    rank = comm.rank
    comm.Free()
    if rank != 0:
        return
    k = FAST_TOY_CONFIG["bo"]["batch_size"]
    assert sizes.count(k) >= 4  # ask(n_points=k): one evaluator batch of k candidates each
    n = len(shares)
    for r, got in enumerate(shares):  # each rank: one call per batch with its round-robin share
        want = [len(range(r, s, n)) for s in sizes if len(range(r, s, n))]
        assert got == want
