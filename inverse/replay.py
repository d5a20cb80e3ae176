"""An Evaluator wrapper that journals every evaluation and replays a journal, and counts runs.

Evaluation ``i`` (0-based, in request order over the whole run) is looked up in the journal; if
it is there (and its request matches), its result is replayed, otherwise it is simulated and
appended (one write + fsync per batch). A deterministic optimiser rerun on the same journal thus
takes the same path without simulating what was already done.

Arrays are journaled exactly and compactly: float64 bytes in base64 (not decimal text), and a
result whose request names an ``incumbent`` that was itself evaluated recently (a Jacobian
column: restarted before, truncated after) is stored as the incumbent's evaluation index plus
the samples where it differs (one contiguous range) and where its NaN tail after ``stop_x``
starts. (A forward-backward IIR filter spreads a change backwards with exponentially small,
nonzero differences, so the range usually starts near the record's beginning; the saving is
the truncated tail and the binary encoding, about half of decimal text.)

Counts: ``full_runs`` (time simulations from the start), ``restarted_runs`` (from a saved state
at ``restart_x``, e.g. Jacobian columns), ``static_solves`` (static-only requests), ``replayed``,
``carried`` (see below).

Carried results: the forward is deterministic, so a request equal to one of the last
:data:`CARRIED` evaluations of the previous journals (a step of a Gauss-Newton run starts where
the previous step ended: its start point and first Jacobian are the previous step's last ones,
seen through other low-pass filters) is answered with that result, journaled with a
``carried`` mark and counted as ``carried``, not as a simulation.
"""

from __future__ import annotations

import base64
import contextlib
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from common.errors import UserError
from inverse.evaluator import EvalRequest, Evaluator, ForwardResult
from inverse.store import Journal, as_float_list

__all__ = ["EvaluationCounts", "ReplayingEvaluator", "decode_standalone", "replay_batch"]

_RECENT = 8  # evaluated points kept as bases for the diff encoding
CARRIED = 128  # results kept across journals for equal requests (a window's last Jacobian)


def replay_batch(
    journal: Journal | None,
    first: int,
    items: Sequence,
    replay: Callable[[dict, object], object | None],
    compute: Callable[[list], list],
    row: Callable[[int, object, object], dict],
) -> tuple[list, list[int], list[dict]]:
    """A batch of evaluations ``first, first + 1, ...`` against ``journal``: an item whose row
    is in the journal (and is this item's) is replayed, the others are computed in one batch
    and their rows appended (one write + fsync for the batch).

    replay(row, item) : the replayed value, or None if the row is not this item's (the item is
    then computed again); compute(items) : their results, in order; row(i, item, result) : the
    journal row of a computed item. Returns ``(out, todo, rows)``: ``out[j]`` the replayed
    value or the computed result of item j, ``todo`` the computed positions and ``rows`` their
    journal rows (none without a journal).
    """
    out: list = [None] * len(items)
    todo: list[int] = []
    for j, item in enumerate(items):
        rec = journal.get(first + j) if journal is not None else None
        got = None if rec is None else replay(rec, item)
        if got is None:
            todo.append(j)
        else:
            out[j] = got
    rows: list[dict] = []
    if todo:
        results = compute([items[j] for j in todo])
        for j, res in zip(todo, results, strict=True):
            out[j] = res
        if journal is not None:
            rows = [row(first + j, items[j], out[j]) for j in todo]
            journal.append(rows)
    return out, todo, rows


# the fields below
COUNT_KINDS = ("full_runs", "restarted_runs", "static_solves", "replayed", "carried")


@dataclass
class EvaluationCounts:
    """Evaluations of a run by kind (replayed ones are counted in their kind too; carried ones,
    answered by an equal earlier request, only as ``carried``)."""

    full_runs: int = 0
    restarted_runs: int = 0
    static_solves: int = 0
    replayed: int = 0
    carried: int = 0

    @property
    def simulations(self) -> int:
        """Time simulations (full and restarted), static-only solves not included."""
        return self.full_runs + self.restarted_runs

    def to_dict(self) -> dict:
        return {
            "full_runs": self.full_runs,
            "restarted_runs": self.restarted_runs,
            "static_solves": self.static_solves,
            "replayed": self.replayed,
            "carried": self.carried,
            "simulations": self.simulations,
        }


def _opt(v) -> float | None:
    return None if v is None else float(v)


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f8").tobytes()).decode("ascii")


def _unb64(s: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), dtype="<f8").astype(float)


def _encode(a: np.ndarray, base: np.ndarray | None) -> dict:
    """Exact encoding of ``a``; relative to ``base`` (same shape) where that is shorter."""
    a = np.asarray(a, dtype=float)
    if base is None or base.shape != a.shape or a.size == 0:
        return {"f8": _b64(a)}
    finite = ~np.isnan(a)
    tail = int(np.flatnonzero(finite)[-1]) + 1 if finite.any() else 0
    same = (a[:tail] == base[:tail]) | (np.isnan(a[:tail]) & np.isnan(base[:tail]))
    diff = np.flatnonzero(~same)
    lo, hi = (int(diff[0]), int(diff[-1]) + 1) if diff.size else (0, 0)
    return {"lo": lo, "hi": hi, "nan_from": tail, "f8": _b64(a[lo:hi])}


def _decode(d: dict, base: np.ndarray | None) -> np.ndarray:
    if "lo" not in d:
        return _unb64(d["f8"])
    out = np.array(base, dtype=float, copy=True)
    out[d["lo"] : d["hi"]] = _unb64(d["f8"])
    out[d["nan_from"] :] = np.nan
    return out


def decode_standalone(d: dict) -> np.ndarray:
    """An array of a journal row stored without a base (e.g. a journal's first, complete run);
    ValueError if it is stored relative to another evaluation."""
    if "lo" in d:
        raise ValueError("stored relative to another evaluation")
    return _unb64(d["f8"])


def _key(theta) -> bytes:
    return np.ascontiguousarray(theta, dtype=float).tobytes()


def _request_key(req: EvalRequest) -> tuple:
    """What a forward result depends on (the forward being fixed): equal keys, equal results."""
    inc = None if req.incumbent is None else _key(req.incumbent)
    return (_key(req.theta), req.restart_x, inc, req.stop_x, bool(req.static_only), req.jacobian)


class ReplayingEvaluator:
    """Wraps an :class:`~inverse.evaluator.Evaluator`; journals, replays and counts.

    journal : None = no journal (still counts).
    """

    def __init__(self, evaluator: Evaluator, journal: Journal | None = None):
        self.evaluator = evaluator
        self.counts = EvaluationCounts()
        self.wall_time = 0.0  # s of simulation (replayed ones: as journaled)
        # what the evaluations are for (the GN phases: descent, swaps, multistart, polish,
        # posterior): counts and wall time (s, of the map calls) by phase
        self.phase = "descent"
        self.by_phase: dict[str, EvaluationCounts] = {}
        self.phase_time: dict[str, float] = {}
        self._carry: OrderedDict[tuple, ForwardResult] = OrderedDict()
        self.use_journal(journal)

    @contextlib.contextmanager
    def in_phase(self, name: str):
        """Count the evaluations of the ``with`` block under phase ``name``."""
        before, self.phase = self.phase, name
        try:
            yield self
        finally:
            self.phase = before

    def phase_table(self) -> dict[str, dict]:
        """{phase: counts (:meth:`EvaluationCounts.to_dict`) and ``wall_time`` (s)}."""
        return {
            k: {**c.to_dict(), "wall_time": self.phase_time.get(k, 0.0)}
            for k, c in self.by_phase.items()
        }

    @property
    def n_workers(self) -> int:
        return self.evaluator.n_workers

    def use_journal(self, journal: Journal | None) -> None:
        """Journal the following evaluations in ``journal``, numbered from 0 again."""
        self.journal = journal
        self._next = 0
        self._recent: OrderedDict[bytes, tuple[int, ForwardResult]] = OrderedDict()

    def _count(self, req: EvalRequest, replayed: bool, carried: bool = False) -> None:
        for c in (self.counts, self.by_phase.setdefault(self.phase, EvaluationCounts())):
            if carried:  # neither simulated nor replayed: an earlier result
                c.carried += 1
                continue
            if req.static_only:
                c.static_solves += 1
            elif req.restart_x is not None:
                c.restarted_runs += 1
            else:
                c.full_runs += 1
            c.replayed += int(replayed)

    def _remember(self, i: int, req: EvalRequest, res: ForwardResult) -> None:
        if req.restart_x is None and req.stop_x is None:  # a complete result: a usable base
            self._recent[_key(req.theta)] = (i, res)
            self._recent.move_to_end(_key(req.theta))
            while len(self._recent) > _RECENT:
                self._recent.popitem(last=False)

    def _base_of(self, req: EvalRequest) -> tuple[int, ForwardResult] | None:
        return None if req.incumbent is None else self._recent.get(_key(req.incumbent))

    def _record(self, i: int, req: EvalRequest, res: ForwardResult) -> dict:
        base = self._base_of(req)
        bres = None if base is None else base[1]
        rec = {
            "i": i,
            "theta": as_float_list(req.theta),
            "restart_x": _opt(req.restart_x),
            "stop_x": _opt(req.stop_x),
            "static_only": bool(req.static_only),
            "force": _encode(res.force, None if bres is None else bres.force),
            "observables": {
                k: _encode(v, None if bres is None else bres.observables.get(k))
                for k, v in res.observables.items()
            },
            "wall_time": float(res.wall_time),
            "info": {k: v for k, v in res.info.items() if isinstance(v, int | float | str | None)},
        }
        if base is not None:
            rec["base"] = base[0]
        if res.info.get("carried"):
            rec["carried"] = True
        return rec

    def _replay(self, rec: dict) -> ForwardResult:
        bres = None
        if "base" in rec:
            b = self.journal.get(int(rec["base"]))
            if b is None:
                raise ValueError(f"{self.journal.path}: evaluation {rec['i']}: its base is missing")
            bres = self._replay(b)
        force = _decode(rec["force"], None if bres is None else bres.force)
        obs = {
            k: _decode(v, None if bres is None else bres.observables.get(k))
            for k, v in rec.get("observables", {}).items()
        }
        info = dict(rec.get("info", {}))
        if rec.get("carried"):
            info["carried"] = True
        return ForwardResult(force, float(rec["wall_time"]), info, obs)

    def _replayed(self, rec: dict, req: EvalRequest) -> ForwardResult:
        if not np.array_equal(np.asarray(rec["theta"]), np.asarray(req.theta, float)):
            raise UserError(
                f"{self.journal.path}: evaluation {rec['i']} was of another parameter vector "
                "(a journal of a different run, or of another version of the optimiser):"
                " move the journal away or write to another --out"
            )
        return self._replay(rec)

    def _compute(self, requests: list[EvalRequest]) -> list[ForwardResult]:
        """Results of ``requests``: carried where an equal request was evaluated recently
        (marked ``info["carried"]``), the others from the evaluator in one batch."""
        out: list[ForwardResult | None] = []
        todo = []
        for j, req in enumerate(requests):
            got = self._carry.get(_request_key(req))
            if got is None:
                todo.append(j)
                out.append(None)
            else:
                out.append(ForwardResult(got.force, 0.0, {**got.info, "carried": True},
                                         got.observables))  # fmt: skip
        if todo:
            for j, res in zip(todo, self.evaluator.map([requests[j] for j in todo]), strict=True):
                out[j] = res
        return out

    def map(self, requests: Sequence[EvalRequest]) -> list[ForwardResult]:
        t0 = time.perf_counter()
        out, todo, _ = replay_batch(
            self.journal, self._next, requests, self._replayed, self._compute, self._record
        )
        elapsed = time.perf_counter() - t0
        self.phase_time[self.phase] = self.phase_time.get(self.phase, 0.0) + elapsed
        computed = set(todo)
        for j, req in enumerate(requests):
            self._count(req, replayed=j not in computed, carried=bool(out[j].info.get("carried")))
        for j, req in enumerate(requests):
            self._remember(self._next + j, req, out[j])
            key = _request_key(req)
            self._carry[key] = out[j]
            self._carry.move_to_end(key)
        while len(self._carry) > CARRIED:
            self._carry.popitem(last=False)
        self.wall_time += sum(r.wall_time for r in out)
        self._next += len(requests)
        return out
