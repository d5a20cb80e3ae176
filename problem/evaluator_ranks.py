"""The evaluator ranks of the flows of this process, handed in by the MPI entry point.

The entry point (:mod:`flows.run_mpi`, the CLI's ``--mpi --flow``) owns the communicator and
passes it in for the duration of a flow run with ``with evaluator_ranks(comm): ...``; inside,
:func:`make_evaluator` gives an :class:`~inverse.mpi_evaluator.MPIEvaluator` on those ranks,
outside (or with one rank) a serial evaluator. The binding is a context variable scoped to the
``with`` block, not module state: nested or concurrent runs each see their own.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field

from inverse.evaluator import Evaluator, SerialEvaluator
from inverse.mpi_evaluator import ForwardFactory, MPIEvaluator

__all__ = [
    "EvaluatorRanks",
    "current_ranks",
    "evaluator_ranks",
    "make_evaluator",
    "run_collective",
]


@dataclass
class EvaluatorRanks:
    """A communicator whose ranks > 0 run ``serve_forever``, and the ranks found unresponsive."""

    comm: object
    unresponsive: set[int] = field(default_factory=set)
    collective: bool = False  # ranks > 0 run problem.collective.serve_ranks (collective calls)

    @property
    def size(self) -> int:
        return self.comm.Get_size()


_RANKS: ContextVar[EvaluatorRanks | None] = ContextVar("catenary_evaluator_ranks", default=None)


@contextmanager
def evaluator_ranks(comm, collective: bool = False) -> Iterator[EvaluatorRanks | None]:
    """Bind ``comm`` (None = serial) as the flows' evaluator ranks inside the block.

    collective : the ranks > 0 run :func:`problem.collective.serve_ranks`, so that
        :func:`run_collective` calls them (else collective steps run on rank 0 alone).
    """
    ranks = None if comm is None else EvaluatorRanks(comm, collective=collective)
    token = _RANKS.set(ranks)
    try:
        yield ranks
    finally:
        _RANKS.reset(token)


def current_ranks() -> EvaluatorRanks | None:
    """The ranks bound by the enclosing :func:`evaluator_ranks`, or None."""
    return _RANKS.get()


def run_collective(target: str, kwargs: dict | None = None):
    """``target(comm, **kwargs)`` on all bound ranks when they take collective calls, else on
    this process alone with ``comm=None``; returns this rank's (rank 0's) result."""
    ranks = _RANKS.get()
    if ranks is not None and ranks.collective and ranks.size > 1:
        from problem.collective import call_collective

        return call_collective(ranks.comm, target, kwargs)
    from inverse.mpi_evaluator import load_target

    return load_target(target)(None, **dict(kwargs or {}))


def make_evaluator(factory: ForwardFactory | dict, timeout: float | None = None) -> Evaluator:
    """Evaluator for ``factory``: on the bound ranks when there are several, else serial.

    timeout : s per batch before unanswered ranks are reported (MPI only).
    """
    factory = ForwardFactory.from_dict(factory)
    ranks = _RANKS.get()
    if ranks is not None and ranks.size > 1:
        return MPIEvaluator(
            ranks.comm, factory, timeout=timeout, init_timeout=timeout,
            unresponsive=ranks.unresponsive,
        )  # fmt: skip
    return SerialEvaluator(factory.build())
