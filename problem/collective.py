"""Collective steps of a flow run on the entry point's MPI ranks (no Prefect: worker ranks
import this).

Under ``flows.run_mpi`` the ranks > 0 run :func:`serve_ranks`: they evaluate batches
(:func:`inverse.mpi_evaluator.serve_forever`) and, between evaluator pools, join a collective
call of rank 0 (:func:`call_collective`: rank 0 stops the pool, sends ``module:function`` and
its keyword arguments, and every rank calls ``function(comm, **kwargs)`` together, e.g. the
SLEPc solve of a modal basis), until rank 0 releases them (:func:`release_ranks`). A collective
call must not happen while an evaluator pool is in use (the workers drop their forward; the
next pool builds it again). The communicator is always an argument.
"""

from __future__ import annotations

import time
import traceback

from inverse.mpi_evaluator import load_target, serve_forever, shutdown_workers

__all__ = ["call_collective", "release_ranks", "serve_ranks"]

TAG_COLLECTIVE = 7201  # rank 0 -> worker: ("call", target, kwargs) | ("exit",)


def _recv_idle(comm, interval: float):
    sleep = 1e-4
    while not comm.Iprobe(source=0, tag=TAG_COLLECTIVE):
        time.sleep(sleep)
        sleep = min(2 * sleep, interval)
    return comm.recv(source=0, tag=TAG_COLLECTIVE)


def _call(comm, target: str, kwargs: dict):
    """``(result, error text or None)`` of ``target(comm, **kwargs)`` on this rank."""
    try:
        return load_target(target)(comm, **kwargs), None
    except Exception:  # noqa: BLE001 - gathered on rank 0 and raised there
        return None, f"rank {comm.Get_rank()}: {traceback.format_exc()}"


def serve_ranks(comm, idle_interval: float = 0.01) -> int:
    """Worker loop of a rank > 0: evaluation pools and collective calls until 'exit'.

    Returns the number of simulations this rank ran.
    """
    n = 0
    while True:
        n += serve_forever(comm, idle_interval)
        msg = _recv_idle(comm, idle_interval)
        if msg[0] == "exit":
            return n
        if msg[0] != "call":
            raise RuntimeError(f"rank {comm.Get_rank()}: unknown message {msg[0]!r} from rank 0")
        _, error = _call(comm, msg[1], msg[2])
        comm.gather(error, root=0)


def call_collective(comm, target: str, kwargs: dict | None = None):
    """Rank 0: run ``target(comm, **kwargs)`` on every rank of ``comm`` (ranks > 0 in
    :func:`serve_ranks`); returns rank 0's result, raises if any rank failed."""
    kwargs = dict(kwargs or {})
    shutdown_workers(comm)  # out of the evaluation pool, into the collective call
    for r in range(1, comm.Get_size()):
        comm.send(("call", target, kwargs), dest=r, tag=TAG_COLLECTIVE)
    result, error = _call(comm, target, kwargs)
    errors = [e for e in comm.gather(error, root=0) if e]
    if errors:
        raise RuntimeError(f"collective {target} failed on {len(errors)} rank(s):\n" + errors[0])
    return result


def release_ranks(comm) -> None:
    """Rank 0, once at the end: stop the evaluation pool and let the ranks > 0 exit."""
    shutdown_workers(comm)
    for r in range(1, comm.Get_size()):
        comm.send(("exit",), dest=r, tag=TAG_COLLECTIVE)
