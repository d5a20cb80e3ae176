"""Waiting for another process (server, worker, flow-run process, Slurm job) to reach the state a
test asserts: poll with a bounded timeout, and on timeout fail with what was last seen."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import pytest

__all__ = ["wait_for"]

T = TypeVar("T")


def wait_for(
    probe: Callable[[], T],
    ok: Callable[[T], bool] = bool,
    *,
    timeout: float,
    what: str,
    poll: float = 0.5,
    context: Callable[[], str] | None = None,
) -> T:
    """Call ``probe()`` every ``poll`` s until ``ok(value)``; return that value.

    Parameters
    ----------
    probe : reads the state (a REST call, a file, a log).
    ok : whether the state read is the one awaited (default: truthy).
    timeout : seconds before failing.
    what : what is awaited, for the failure message.
    context : called on timeout for more to print (a log, a run's timeline).
    """
    deadline = time.monotonic() + timeout
    while True:
        value = probe()
        if ok(value):
            return value
        if time.monotonic() >= deadline:
            extra = "" if context is None else f"\n{context()}"
            pytest.fail(
                f"timed out after {timeout:.0f} s waiting for {what}; last seen: {value!r}{extra}",
                pytrace=False,
            )
        time.sleep(poll)
