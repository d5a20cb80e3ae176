"""Evaluate batches of forward simulations on the ranks of an MPI communicator (mpi4py only).

Rank 0 drives (it runs the optimiser and calls :meth:`MPIEvaluator.map`); every other rank runs
:func:`serve_forever`, a loop that builds its forward function once from a picklable
:class:`ForwardFactory` (``"module:function"`` + keyword arguments: the rank loads the case,
static model and modal basis once and keeps them) and evaluates the candidates it is sent.
Candidate ``j`` of a batch runs on rank ``j % size`` (rank 0 included unless
``root_computes=False``), or, with ``ownership="planned"`` and a forward that gives
``cost_hint(request) -> (group, cost)``, where :func:`~inverse.share_plan.plan_shares` puts it
(a group's requests together, the ranks' costs balanced); each rank gets its share in one call
(:func:`~inverse.evaluator.evaluate_share`: the forward's ``batch`` when it has one) and runs
whole simulations. What the candidates of a batch share is made once: a forward with
``shared_state(requests) -> picklable`` (rank 0's; e.g. the incumbent's saved states the
candidates restart from) makes it on rank 0 for the whole batch, and each rank's part of it goes
with the rank's share to its forward's ``receive_shared_state`` (it must give the bits the rank
would have made). So the results are the same bit for bit as with
:class:`~inverse.evaluator.SerialEvaluator` on the same forward, provided a candidate's result
does not depend on the batch it runs in (true of ``problem.forward.CatenaryForward``).

Failures are reported, not hidden: a forward that raises on a worker sends the traceback back and
the batch fails on rank 0 with :class:`BatchError` naming the candidate and rank; a rank that
does not answer within ``timeout`` seconds fails the batch the same way. Late answers of a failed
batch are discarded. The communicator is an argument; this module never uses ``COMM_WORLD``.

Typical use (every rank)::

    with mpi_evaluator(comm, ForwardFactory("pkg.mod:make_forward", {...})) as ev:
        if ev is not None:  # rank 0; the other ranks served until rank 0 left the block
            identify(layout, ev, ...)
"""

from __future__ import annotations

import contextlib
import importlib
import secrets
import time
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

from inverse.evaluator import EvalRequest, ForwardFunction, ForwardResult, evaluate_share
from inverse.share_plan import plan_shares

__all__ = [
    "BatchError",
    "ForwardFactory",
    "MPIEvaluator",
    "mpi_evaluator",
    "serve_forever",
    "shutdown_workers",
]

# rank 0 -> worker: ("init", id, factory) | ("batch", id, items, shared) | ("stop",)
TAG_TASK = 7101
# worker -> rank 0: ("ready", id, rank, error) | ("result" or "error", id, j, rank, payload)
TAG_REPLY = 7102


def load_target(target: str):
    """Import ``"package.module:attribute"`` and return the attribute."""
    mod, sep, attr = target.partition(":")
    if not sep or not mod or not attr:
        raise ValueError(f"forward factory target must be 'module:function', got {target!r}")
    obj = importlib.import_module(mod)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


@dataclass(frozen=True)
class ForwardFactory:
    """Picklable recipe for a forward function: ``load_target(target)(**kwargs)``.

    target : ``"module:function"``; the function returns a ``ForwardFunction``
        (``EvalRequest -> ForwardResult``). kwargs : JSON-like keyword arguments.
    """

    target: str
    kwargs: dict = field(default_factory=dict)

    def build(self) -> ForwardFunction:
        """Call the factory (once per rank) and return the forward function."""
        return load_target(self.target)(**dict(self.kwargs))

    def to_dict(self) -> dict:
        return {"target": self.target, "kwargs": dict(self.kwargs)}

    @classmethod
    def from_dict(cls, d: dict | ForwardFactory) -> ForwardFactory:
        if isinstance(d, ForwardFactory):
            return d
        return cls(str(d["target"]), dict(d.get("kwargs") or {}))


class BatchError(RuntimeError):
    """A batch failed: a forward raised on some rank, or a rank did not answer in time.

    failures : list of ``(candidate index, rank, message)``.
    """

    def __init__(self, message: str, failures: list[tuple[int, int, str]]):
        super().__init__(message)
        self.failures = failures


def _error_text(exc: BaseException) -> str:
    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip()


def _recv_idle(comm, interval: float):
    """Receive the next task from rank 0, sleeping between probes.

    A blocking ``recv`` spins a core in Open MPI; with as many ranks as cores that steals CPU
    from rank 0's ask/tell (measured: x1.8 slower GP fits on 2 cores).
    """
    wait = 1e-4
    while not comm.Iprobe(source=0, tag=TAG_TASK):
        time.sleep(wait)
        wait = min(2 * wait, interval)
    return comm.recv(source=0, tag=TAG_TASK)


def _wait_idle(requests: list, interval: float) -> None:
    """Complete non-blocking sends, sleeping between tests (no spinning, see _recv_idle)."""
    from mpi4py import MPI

    wait = 1e-4
    while requests and not MPI.Request.testall(requests)[0]:
        time.sleep(wait)
        wait = min(2 * wait, interval)


def serve_forever(comm, idle_interval: float = 0.01) -> int:
    """Worker loop of a rank > 0: build the forward on 'init', evaluate batches until 'stop'.

    Returns the number of simulations this rank ran. Exceptions of the forward (and of its
    factory) are sent to rank 0 with their traceback; the loop keeps serving.
    idle_interval : s, longest sleep between checks for work while idle.
    """
    rank = comm.Get_rank()
    forward: ForwardFunction | None = None
    factory: ForwardFactory | None = None
    build_error: str | None = None
    n = 0
    while True:
        msg = _recv_idle(comm, idle_interval)
        kind = msg[0]
        if kind == "stop":
            return n
        if kind == "init":
            _, init_id, wanted = msg
            if wanted != factory or build_error is not None:
                factory, forward, build_error = wanted, None, None
                try:
                    forward = factory.build()
                except Exception as e:  # noqa: BLE001 - reported to rank 0
                    build_error = f"building the forward ({factory.target}) failed:\n"
                    build_error += _error_text(e)
            comm.send(("ready", init_id, rank, build_error), dest=0, tag=TAG_REPLY)
            continue
        if kind != "batch":
            raise RuntimeError(f"rank {rank}: unknown message {kind!r} from rank 0")
        _, batch_id, items, shared = msg
        sends = []
        share_error = None
        if forward is not None and shared is not None:
            try:
                forward.receive_shared_state(shared)
            except Exception as e:  # noqa: BLE001 - reported to rank 0
                share_error = "receiving the batch's shared state failed:\n" + _error_text(e)
        if forward is not None and share_error is None:  # the share in one call (may batch)
            results = evaluate_share(forward, [req for _j, req in items])
        for i, (j, _req) in enumerate(items):
            if forward is None:
                reply = ("error", batch_id, j, rank, build_error or "no forward (no 'init' seen)")
            elif share_error is not None:
                reply = ("error", batch_id, j, rank, share_error)
            elif isinstance(results[i], Exception):
                reply = ("error", batch_id, j, rank, _error_text(results[i]))
            else:
                reply = ("result", batch_id, j, rank, results[i])
                n += 1
            # non-blocking: a large reply (rendezvous protocol) must not wait for rank 0, which
            # may be busy with its own share of the batch
            sends.append(comm.isend(reply, dest=0, tag=TAG_REPLY))
        _wait_idle(sends, idle_interval)


def shutdown_workers(comm) -> None:
    """Send 'stop' to every rank > 0 (called by rank 0 once, at the end)."""
    for r in range(1, comm.Get_size()):
        comm.send(("stop",), dest=r, tag=TAG_TASK)


class MPIEvaluator:
    """Evaluator on rank 0 of ``comm``; ranks 1.. must be in :func:`serve_forever`.

    Parameters
    ----------
    comm : mpi4py communicator (rank 0 calls this; with one rank everything runs locally).
    forward_factory : :class:`ForwardFactory` (or its dict form) every rank builds once.
    timeout : s a batch may take before the ranks that did not answer are reported; None = wait.
    init_timeout : s the workers may take to build their forward; None = wait.
    root_computes : rank 0 also evaluates its share (``j % size == 0``); if False only ranks
        1.. do (rank 0 then stays responsive to timeouts).
    poll_interval : s between checks for answers (upper bound of an adaptive back-off).
    ownership : ``"round-robin"`` (request j on rank j % size) or ``"planned"``
        (:func:`~inverse.share_plan.plan_shares` on rank 0's forward's ``cost_hint``: one
        contiguous, cost-balanced run of requests per rank; round-robin without a hint).
    unresponsive : the caller's set of ranks that missed a deadline (still busy or dead),
        updated in place; pass the same set to every pool on ``comm`` so that a rank that hung
        in one pool is known to the next and to the entry point that must abort the job.
    """

    def __init__(
        self,
        comm,
        forward_factory: ForwardFactory | dict,
        *,
        timeout: float | None = None,
        init_timeout: float | None = None,
        root_computes: bool = True,
        poll_interval: float = 0.005,
        unresponsive: set[int] | None = None,
        ownership: str = "round-robin",
    ):
        if ownership not in ("round-robin", "planned"):
            raise ValueError(f"ownership: 'round-robin' or 'planned', got {ownership!r}")
        self.ownership = ownership
        if comm.Get_rank() != 0:
            raise RuntimeError("MPIEvaluator lives on rank 0; other ranks call serve_forever(comm)")
        self.comm = comm
        self.unresponsive = set() if unresponsive is None else unresponsive
        self.factory = ForwardFactory.from_dict(forward_factory)
        self.timeout = timeout
        self.poll_interval = poll_interval
        self.size = comm.Get_size()
        self.root_computes = root_computes or self.size == 1
        self.n_simulations = 0
        self.rank_simulations = [0] * self.size
        self.t_shared = 0.0  # s rank 0 spent making and sending what the ranks share
        self._forward: ForwardFunction | None = None
        # random 48-bit id: a 'ready' left over from an earlier pool (on this communicator, or
        # on a freed one whose context MPI reuses) never counts for this one
        init_id = secrets.randbits(48)
        for r in range(1, self.size):
            comm.send(("init", init_id, self.factory), dest=r, tag=TAG_TASK)
        try:
            if self.root_computes:
                self._forward = self.factory.build()
        except BaseException:
            # collect the workers' answers all the same, so that none is left in flight for a
            # later pool to read; rank 0's own error is the one raised
            if self.size > 1:
                with contextlib.suppress(BatchError):
                    self._wait_ready(init_id, init_timeout)
            raise
        if self.size > 1:
            self._wait_ready(init_id, init_timeout)

    @property
    def n_workers(self) -> int:
        return self.size if self.root_computes else self.size - 1

    def _ranks(self) -> list[int]:
        return list(range(self.size)) if self.root_computes else list(range(1, self.size))

    def _wait_ready(self, init_id: int, timeout: float | None) -> None:
        pending = set(range(1, self.size))
        errors = []
        deadline = None if timeout is None else time.monotonic() + timeout
        while pending:
            msg = self._poll(deadline)
            if msg is None:
                self.unresponsive.update(pending)
                raise BatchError(
                    f"ranks {sorted(pending)} did not build their forward within {timeout} s",
                    [(-1, r, "no answer") for r in sorted(pending)],
                )
            rank = msg[3] if msg[0] != "ready" else msg[2]
            self.unresponsive.discard(rank)
            if msg[0] != "ready" or msg[1] != init_id:
                continue  # a late answer of an earlier pool
            pending.discard(rank)
            if msg[3] is not None:
                errors.append((-1, rank, msg[3]))
        if errors:
            text = "\n".join(f"rank {r}: {m}" for _, r, m in errors)
            raise BatchError(f"forward factory failed on {len(errors)} rank(s):\n{text}", errors)

    def _poll(self, deadline: float | None):
        """Next reply from any worker, or None when ``deadline`` (monotonic s) has passed."""
        from mpi4py import MPI

        wait = 1e-4
        while True:
            if self.comm.Iprobe(source=MPI.ANY_SOURCE, tag=TAG_REPLY):
                return self.comm.recv(source=MPI.ANY_SOURCE, tag=TAG_REPLY)
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(wait)
            wait = min(2 * wait, self.poll_interval)

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        """Evaluate ``requests`` on the ranks; results in request order.

        Raises :class:`BatchError` naming the candidate(s) and rank(s) that failed or timed out.
        """
        requests = list(requests)
        n = len(requests)
        if n == 0:
            return []
        # random 48-bit id: a late answer of an earlier pool's batch never matches this one
        bid = secrets.randbits(48)
        t_start = time.monotonic()
        deadline = None if self.timeout is None else t_start + self.timeout
        ranks = self._ranks()
        hint = getattr(self._forward, "cost_hint", None) if self.ownership == "planned" else None
        if hint is not None and len(ranks) > 1:  # whole groups on a rank, cost-balanced
            owner = [ranks[i] for i in plan_shares([hint(q) for q in requests], len(ranks))]
        else:
            owner = [ranks[j % len(ranks)] for j in range(n)]
        share_of = getattr(self._forward, "shared_state", None)
        t0 = time.perf_counter()
        if share_of is not None and len(ranks) > 1:
            share_of(requests)  # made once here for the whole batch (e.g. incumbent states)
        self.t_shared += time.perf_counter() - t0
        for r in ranks:
            if r != 0:
                items = [(j, requests[j]) for j in range(n) if owner[j] == r]
                if items:
                    t0 = time.perf_counter()
                    shared = share_of([req for _j, req in items]) if share_of else None
                    self.comm.send(("batch", bid, items, shared), dest=r, tag=TAG_TASK)
                    self.t_shared += time.perf_counter() - t0
        out: list[ForwardResult | None] = [None] * n
        failures: list[tuple[int, int, str]] = []
        mine = [j for j in range(n) if owner[j] == 0]
        if mine:  # rank 0's share in one call, as every worker's
            share = evaluate_share(self._forward, [requests[j] for j in mine])
            for j, res in zip(mine, share, strict=True):
                if isinstance(res, Exception):
                    failures.append((j, 0, _error_text(res)))
                else:
                    out[j] = res
                    self.rank_simulations[0] += 1
        pending = {j for j in range(n) if owner[j] != 0}
        while pending:
            msg = self._poll(deadline)
            if msg is None:
                waited = time.monotonic() - t_start
                for j in sorted(pending):
                    self.unresponsive.add(owner[j])
                    failures.append(
                        (j, owner[j], f"no answer within the batch timeout ({waited:.1f} s)")
                    )
                break
            if msg[0] not in ("result", "error"):
                self.unresponsive.discard(msg[2])
                continue  # a late 'ready' of an earlier pool
            kind, mid, j, rank, payload = msg
            self.unresponsive.discard(rank)
            if mid != bid:
                continue  # late answer of a failed earlier batch
            pending.discard(j)
            if kind == "result":
                out[j] = payload
                self.rank_simulations[rank] += 1
            else:
                failures.append((j, rank, payload))
        if failures:
            failures.sort()
            lines = [f"batch {bid}: {len(failures)} of {n} candidate(s) failed"]
            for j, rank, text in failures:
                last = text.strip().splitlines()[-1] if text.strip() else ""
                lines.append(f"  candidate {j} on rank {rank}: {last}")
            lines.append("first failure in full:\n" + failures[0][2])
            raise BatchError("\n".join(lines), failures)
        self.n_simulations += n
        return out  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the worker ranks (call once, on rank 0, when no more batches will come)."""
        if self.size > 1 and self.comm is not None:
            shutdown_workers(self.comm)
        self.comm = None

    def __enter__(self) -> MPIEvaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextmanager
def mpi_evaluator(
    comm, forward_factory: ForwardFactory | dict, **kwargs
) -> Iterator[MPIEvaluator | None]:
    """On rank 0 yield an :class:`MPIEvaluator` and stop the workers on exit; on other ranks
    serve until rank 0 leaves the block, then yield None (the body must check for None).

    ``kwargs`` go to :class:`MPIEvaluator` (timeout, init_timeout, root_computes).
    """
    if comm.Get_rank() != 0:
        serve_forever(comm)
        yield None
        return
    try:
        ev = MPIEvaluator(comm, forward_factory, **kwargs)
    except BaseException:
        shutdown_workers(comm)
        raise
    try:
        yield ev
    finally:
        ev.close()
