"""Fault injection around any forward factory (for flow retry tests): the first call after
``fail_after_calls`` calls (of this process) that finds the file ``fail_marker`` deletes it and
raises; otherwise the inner forward's result is returned unchanged (observables included)."""

from __future__ import annotations

from inverse.evaluator import EvalRequest, ForwardResult
from inverse.mpi_evaluator import ForwardFactory
from tests.support.toy_factory import _claim

__all__ = ["faulty_forward"]


def faulty_forward(target: str, kwargs: dict, fail_marker: str, fail_after_calls: int = 0):
    """Forward factory (target ``tests.support.faulty_forward:faulty_forward``) wrapping the
    forward ``ForwardFactory(target, kwargs)``."""
    inner = ForwardFactory(target, kwargs).build()
    calls = 0

    def forward(req: EvalRequest) -> ForwardResult:
        nonlocal calls
        calls += 1
        if calls > fail_after_calls and _claim(fail_marker, None):
            raise RuntimeError(f"injected failure after {calls - 1} calls")
        return inner(req)

    return forward
