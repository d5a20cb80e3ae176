"""The toy problem (analytic forward :class:`tests.support.toy.ToyForward`) for tests.

:func:`toy_problem` builds the case, layout and a synthetic reference on rank 0;
:func:`make_toy_forward` is the forward factory every rank calls. Fault injection for tests:
``fail_marker`` (the first call that finds this file, on ``fail_rank`` or any rank and after
``fail_after_calls`` calls, deletes it and raises) and ``hang_marker`` (same, but sleeps
``hang_seconds`` before answering). No Prefect.
"""

from __future__ import annotations

import hashlib
import os
import time

import numpy as np

from inverse.evaluator import EvalRequest, ForwardResult
from inverse.mpi_evaluator import ForwardFactory
from inverse.reference import Reference, load_reference
from problem.parameters import as_built_reference, layout_for
from tests.support.toy import ToyForward, make_case

__all__ = ["make_toy_forward", "toy_grid", "toy_problem"]


def toy_grid(case, dx: float) -> np.ndarray:
    """Sample positions (m) every ``dx`` m over the whole toy line."""
    return np.arange(0.0, float(case.mast_x[-1]) + 0.5 * dx, dx)


def current_rank() -> int:
    """This process's rank in MPI_COMM_WORLD (test code may look at the world)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD.Get_rank()


def _claim(marker: str | None, rank: int | None) -> bool:
    """True once: for the first call that finds ``marker`` (on ``rank`` if given) and deletes it."""
    if not marker or (rank is not None and current_rank() != rank):
        return False
    try:
        os.remove(marker)
    except FileNotFoundError:
        return False
    return True


class _FaultyForward:
    def __init__(
        self, inner, fail_marker, fail_rank, fail_after, hang_marker, hang_rank, hang_seconds, delay
    ):
        self.inner = inner
        self.fail_after = fail_after
        self.n_calls = 0
        self.fail = (fail_marker, fail_rank)
        self.hang = (hang_marker, hang_rank)
        self.hang_seconds = hang_seconds
        self.delay = delay

    def __call__(self, req: EvalRequest) -> ForwardResult:
        self.n_calls += 1
        if self.n_calls > self.fail_after and _claim(*self.fail):
            raise RuntimeError(f"toy forward: injected failure on rank {current_rank()}")
        if _claim(*self.hang):
            time.sleep(self.hang_seconds)
        t0 = time.perf_counter()
        started = time.time()  # s since the epoch: comparable between ranks of one machine
        if self.delay > 0:
            time.sleep(self.delay)
        res = self.inner(req)
        info = {**res.info, "started": started, "finished": time.time()} if self.delay else res.info
        return ForwardResult(res.force, time.perf_counter() - t0, info)


def make_toy_forward(
    case_kwargs: dict | None = None,
    dx: float = 0.5,
    honour_restart: bool = False,
    delay: float = 0.0,
    fail_marker: str | None = None,
    fail_rank: int | None = None,
    fail_after_calls: int = 0,
    hang_marker: str | None = None,
    hang_rank: int | None = None,
    hang_seconds: float = 5.0,
):
    """Forward factory of the toy problem (call once per rank).

    dx : sample spacing (m); delay : s of sleep per call (to mimic a simulation's cost).
    fail_marker / fail_rank / fail_after_calls : the first call after ``fail_after_calls``
    calls of this rank that finds the file ``fail_marker`` (on rank ``fail_rank``, or any)
    deletes it and raises. hang_marker / hang_rank / hang_seconds : same, but sleeps.
    """
    case = make_case(**(case_kwargs or {}))
    layout = layout_for(case, identified_only=True)
    inner = ToyForward(layout, toy_grid(case, dx), honour_restart=honour_restart)
    if not (fail_marker or hang_marker or delay > 0):
        return inner
    return _FaultyForward(
        inner, fail_marker, fail_rank, fail_after_calls, hang_marker, hang_rank, hang_seconds, delay
    )


def toy_problem(
    case_kwargs: dict | None = None,
    dx: float = 0.5,
    seed: int = 1,
    reference: str | None = None,
    algorithm: str = "A4",
    **forward_kwargs,
):
    """The toy :class:`~problem.identification.Problem`: synthetic reference from the as-built
    geometry drawn with ``seed`` (or read from the file ``reference``).

    ``forward_kwargs`` go to :func:`make_toy_forward` (honour_restart, delay, fault markers);
    only ``honour_restart`` changes results, so only it enters the case fingerprint.
    """
    from problem.identification import Problem
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    case = make_case(**(case_kwargs or {}))
    layout = layout_for(case, identified_only=True)
    x = toy_grid(case, dx)
    a0, a1 = case.simulation.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    speed = case.simulation.speed_kmh / 3.6
    factory = ForwardFactory(
        "tests.support.toy_factory:make_toy_forward",
        {"case_kwargs": case_kwargs, "dx": dx, **forward_kwargs},
    )
    true = None
    if reference is None:
        true = as_built_reference(case, seed, layout)
        force = ToyForward(layout, x).force(true)
        ref = Reference(x, force, sector, speed, f"<toy as-built seed {seed}>")
    else:
        ref = load_reference(reference, x, sector, case.simulation.speed_kmh)
    what = ("toy", sorted((case_kwargs or {}).items()), dx, forward_kwargs.get("honour_restart"))
    fp = hashlib.sha256(repr(what).encode()).hexdigest()
    spec = IdentificationSpec(
        ForwardSpec("toy"), (Observation("force", reference or "<toy>"),), algorithm
    )
    return Problem(spec, case, layout, ref, factory, x, sector, speed, fp, true)
