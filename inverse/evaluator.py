"""The interface between the optimiser and the simulations: a forward model and an Evaluator.

The inverse layer never imports PETSc. It sees a *forward function* that maps a full parameter
vector ``theta`` (m, ordered as the parameter layout's names) to the filtered contact force on
a fixed sample grid, and an :class:`Evaluator` that runs a batch of such calls, serially or on
MPI ranks (see ``inverse/mpi_evaluator.py``). A forward may offer ``batch(requests)`` (a share
of a batch in one call) and ``shared_state(requests)`` / ``receive_shared_state(shared)`` (what
the candidates of a batch share, made once and handed to the processes that evaluate them).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ForwardResult:
    """What one simulation returns to the optimiser.

    Attributes
    ----------
    force : (n_samples,) filtered contact force (N) on the reference's sample grid (may be empty
        for a static-only request). Samples at or after the request's ``stop_x`` are NaN.
    wall_time : s spent in this simulation.
    info : small dict of extra numbers (e.g. restart position, number of time steps).
    observables : further simulated observables by name, e.g. ``"contact_height"`` (m, on the
        force's grid, NaN at or after ``stop_x``) or ``"survey"`` (m, static values at the
        survey points, in the survey's order).
    """

    force: np.ndarray
    wall_time: float
    info: dict
    observables: dict[str, np.ndarray] = field(default_factory=dict)

    def with_wall_time(self, wall_time: float) -> ForwardResult:
        """A copy with ``wall_time`` replaced (everything else kept, observables included)."""
        return replace(self, wall_time=float(wall_time))


@dataclass(frozen=True)
class EvalRequest:
    """One candidate to evaluate: parameter vector and where the run may restart.

    ``theta`` is ordered as the layout the identification runs on (``identify(layout, ...)``);
    the forward maps it to the case with ``layout.to_deviations(theta)``.
    """

    theta: np.ndarray  # (n_parameters,) m
    restart_x: float | None = None  # m; None = simulate from the contact start
    # (n_parameters,) m: the incumbent that ``theta`` modifies (equal to it before restart_x);
    # a forward may restart from a saved state of a run of the incumbent. None = unknown.
    incumbent: np.ndarray | None = None
    # m; the forward may stop the simulation here (a Jacobian column that has decayed) and
    # return NaN for the samples at or after stop_x. None = simulate to the end.
    stop_x: float | None = None
    # True: only the static solution is needed (survey observables); no time simulation.
    static_only: bool = False
    # True: a finite-difference Jacobian column; the forward should use its exact (float64) path.
    jacobian: bool = False


ForwardFunction = Callable[[EvalRequest], ForwardResult]


class Evaluator(Protocol):
    """Runs a batch of forward simulations; results in the order of the requests."""

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]: ...

    @property
    def n_workers(self) -> int: ...


def evaluate_share(
    forward: ForwardFunction, requests: Sequence[EvalRequest]
) -> list[ForwardResult | Exception]:
    """Results of ``requests`` in their order, in this process: through ``forward.batch``
    (one call for the whole share: a forward may run candidates together) when the forward
    has one, else one call per request. A failure is returned in its request's place; a
    batch that raises is rerun one request at a time, so each failure is its candidate's.
    ``wall_time`` is filled in where the forward gave none (s)."""
    requests = list(requests)
    batch = getattr(forward, "batch", None)
    if batch is not None and len(requests) > 1:
        t0 = time.perf_counter()
        try:
            results = list(batch(requests))
        except Exception:  # noqa: BLE001 - rerun one by one below, to name the candidate
            results = None
        if results is not None and len(results) == len(requests):
            share = (time.perf_counter() - t0) / len(requests)
            return [r if r.wall_time > 0.0 else r.with_wall_time(share) for r in results]
    out: list[ForwardResult | Exception] = []
    for req in requests:
        t0 = time.perf_counter()
        try:
            res = forward(req)
        except Exception as e:  # noqa: BLE001 - returned in the request's place
            out.append(e)
            continue
        if res.wall_time <= 0.0:
            res = res.with_wall_time(time.perf_counter() - t0)
        out.append(res)
    return out


class SerialEvaluator:
    """Evaluates requests one after the other in this process."""

    def __init__(self, forward: ForwardFunction):
        self._forward = forward
        self.n_simulations = 0

    @property
    def n_workers(self) -> int:
        return 1

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        """Results in request order: the forward's ``batch`` when it has one (the first
        failure raised after the batch), else one call per request (a failure raised at once)."""
        if getattr(self._forward, "batch", None) is not None:
            out = evaluate_share(self._forward, requests)
            for res in out:
                if isinstance(res, Exception):
                    raise res
            self.n_simulations += len(out)
            return out
        out = []
        for req in requests:
            t0 = time.perf_counter()
            res = self._forward(req)
            if res.wall_time <= 0.0:
                res = res.with_wall_time(time.perf_counter() - t0)
            out.append(res)
            self.n_simulations += 1
        return out
