"""Folders shared by every pytest process of one run (the pytest-xdist workers, or the one
process without xdist): a modal-basis cache, and files built once under an exclusive lock."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

__all__ = ["built_once", "run_dir", "shared_dir"]

DONE = ".built"


def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The base temporary folder of this run: shared by its xdist workers (``popen-gwN``'s
    parent), pytest's own base folder without xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def shared_dir(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """``name`` under :func:`run_dir`, created if missing. For content-addressed caches whose
    writers replace files atomically (modal bases, designs), so concurrent writers are safe."""
    d = run_dir(tmp_path_factory) / name
    d.mkdir(exist_ok=True)
    return d


@contextmanager
def _exclusive(lock: Path) -> Iterator[None]:
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def built_once(
    tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], None]
) -> Path:
    """The folder ``name`` under :func:`run_dir`, filled by ``build(folder)`` by the first process
    that asks; the others wait on a lock and reuse it. A build that raised is retried."""
    d = shared_dir(tmp_path_factory, name)
    with _exclusive(d.with_name(f"{name}.lock")):
        if not (d / DONE).exists():
            build(d)
            (d / DONE).touch()
    return d
