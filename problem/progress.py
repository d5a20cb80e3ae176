"""A progress line for people: subproblem i of n, evaluations, best ErrorFc, ETA.

:class:`Progress` listens to :func:`inverse.bo.identify.identify`: it receives every finished
:class:`~inverse.bo.identify.SubproblemRecord`, emits a line about it and a progress line, and
rewrites a small progress file. The CLI and the Prefect flow use the same listener.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from inverse.bo.identify import SubproblemRecord
from inverse.bo.schedules import Repeat, Schedule, Step
from inverse.evaluator import EvalRequest, Evaluator, ForwardResult
from inverse.io import write_dataset_atomic

__all__ = ["CountingEvaluator", "Progress", "progress_path", "schedule_sizes", "format_duration"]


def progress_path(store_path: str | os.PathLike) -> Path:
    """``<dir>/<stem>.progress.nc`` beside the result file."""
    p = Path(store_path)
    return p.with_name(f"{p.stem}.progress.nc")


def schedule_sizes(schedule: Schedule) -> tuple[int, int]:
    """(subproblems in one pass of every loop, subproblems if every loop runs its max passes)."""

    def count(nodes) -> int:
        n = 0
        for node in nodes:
            n += 1 if isinstance(node, Step) else node.max_passes * count(node.body)
        return n

    def one(nodes) -> int:
        return sum(1 if isinstance(n, Step) else one(n.body) for n in nodes)

    assert all(isinstance(n, Step | Repeat) for n in schedule.body)
    return one(schedule.body), count(schedule.body)


def format_duration(seconds: float) -> str:
    """'1h02m', '3m05s' or '12s'."""
    s = int(round(max(seconds, 0.0)))
    if s >= 3600:
        return f"{s // 3600}h{(s % 3600) // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class CountingEvaluator:
    """Wraps an Evaluator and counts simulations (and their wall time in s)."""

    def __init__(self, inner: Evaluator):
        self.inner = inner
        self.n_simulations = 0
        self.time_simulation = 0.0

    @property
    def n_workers(self) -> int:
        return self.inner.n_workers

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        t0 = time.perf_counter()
        out = self.inner.map(requests)
        self.time_simulation += time.perf_counter() - t0
        self.n_simulations += len(out)
        return out


class Progress:
    """Listener of identify: a line per finished subproblem and a progress line after it.

    Parameters
    ----------
    n_planned : subproblems in one pass (ETA assumes one pass; shown as 'i of n').
    n_max : subproblems if every loop runs its maximum passes (shown as '<= n_max').
    emit : where lines go (print, a logger's info...).
    clock : monotonic clock (s), injectable for tests.
    store : if given, a netCDF file rewritten (atomically) after every subproblem with one row
        per finished subproblem: label, window, ErrorFc before/after and global (N), evaluations,
        elapsed time (s). The full result is written by ``identify`` itself.
    """

    def __init__(
        self,
        n_planned: int,
        emit: Callable[[str], None],
        n_max: int | None = None,
        clock: Callable[[], float] = time.monotonic,
        store: str | os.PathLike | None = None,
    ):
        self.n_planned = n_planned
        self.n_max = n_max
        self.emit = emit
        self.clock = clock
        self.t0 = clock()
        self.done = 0
        self.best_global: float | None = None
        self.last_line = ""
        self.store = None if store is None else Path(store)
        self.rows: list[dict] = []

    def eta(self) -> float | None:
        """Seconds left assuming one pass at the mean time per subproblem so far, or None."""
        if self.done == 0 or self.done >= self.n_planned:
            return None
        per = (self.clock() - self.t0) / self.done
        return per * (self.n_planned - self.done)

    def line(self) -> str:
        """The current progress line."""
        n = f"{self.n_planned}" + (f" (<= {self.n_max})" if self.n_max else "")
        parts = [f"subproblem {self.done} of {n}"]
        if self.rows:
            parts.append(f"{self.rows[-1]['evaluations']} evaluations")
        if self.best_global is not None:
            parts.append(f"best ErrorFc {self.best_global:.4g} N")
        parts.append(f"elapsed {format_duration(self.clock() - self.t0)}")
        eta = self.eta()
        parts.append(f"ETA {format_duration(eta)}" if eta is not None else "ETA -")
        return ", ".join(parts)

    def __call__(self, rec: SubproblemRecord) -> None:
        self.emit(
            f"[{rec.index}] {rec.label} ({rec.window}): {rec.error_before:.4g} -> "
            f"{rec.best_error:.4g} N, global {rec.global_error_after:.4g} N"
        )
        self.done = rec.index + 1
        self.best_global = rec.global_error_after
        self.rows.append(
            {
                "label": rec.label,
                "window": rec.window,
                "error_before": rec.error_before,
                "best_error": rec.best_error,
                "global_error": rec.global_error_after,
                "evaluations": rec.n_evaluations,
                "elapsed": self.clock() - self.t0,
            }
        )
        if self.store is not None:
            self.write()
        self.last_line = self.line()
        self.emit(self.last_line)

    def write(self) -> None:
        """Write the finished subproblems to ``store`` (netCDF, temp file + rename)."""
        import xarray as xr

        r = self.rows
        col = lambda k: np.array([row[k] for row in r])  # noqa: E731
        N, S = {"units": "N"}, {"units": "s"}
        ds = xr.Dataset(
            {
                "subproblem_label": ("subproblem", col("label").astype(str)),
                "subproblem_window": ("subproblem", col("window").astype(str)),
                "subproblem_error_before": ("subproblem", col("error_before"), N),
                "subproblem_best_error": ("subproblem", col("best_error"), N),
                "subproblem_global_error": ("subproblem", col("global_error"), N),
                "subproblem_evaluations": ("subproblem", col("evaluations").astype(np.int64)),
                "subproblem_elapsed": ("subproblem", col("elapsed"), S),
            },
            attrs={
                "title": "identification progress (one row per finished subproblem)",
                "n_planned": self.n_planned,
            },
        )
        write_dataset_atomic(ds, self.store)
