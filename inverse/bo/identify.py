"""Identify catenary geometry parameters from a contact force record (the paper's method).

``identify`` runs an algorithm's schedule (A1..A5) of small BO subproblems on a parameter layout,
evaluating candidates through an :class:`~inverse.evaluator.Evaluator`. Every finished batch is
journaled; rerunning the same call replays the journal to the optimiser without re-simulating
and continues, so the result equals that of an uninterrupted run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import UserError
from inverse.bo.dataset import identify_dataset
from inverse.bo.optimiser import BOConfig, next_trust_radius, optimise_subproblem, trust_box
from inverse.bo.schedules import Repeat, ScheduleConfig, Step, build_schedule
from inverse.evaluator import EvalRequest, Evaluator
from inverse.io import write_dataset_atomic
from inverse.layout import ParameterLayout
from inverse.objective import error_fc, windows_for
from inverse.reference import Reference
from inverse.replay import replay_batch
from inverse.store import Journal, as_float_list, journal_path, run_key

__all__ = [
    "IdentifyConfig",
    "IdentifyResult",
    "SubproblemRecord",
    "UnitRecord",
    "identify",
    "run_inline",
]

INITIAL, FINAL = -1, -2  # subproblem index of the initial and the final evaluation


@dataclass(frozen=True)
class IdentifyConfig:
    """All settings of an identification (part of the resume key).

    seed : base seed; subproblem j uses ``seed + j``.
    restart_margin : m before the subproblem's first parameter where a run may restart; None =
        at the previous parameter of the layout (about one dropper spacing).
    """

    bo: BOConfig = field(default_factory=BOConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    seed: int = 0
    restart_margin: float | None = None

    @classmethod
    def from_dict(cls, d: dict | None) -> IdentifyConfig:
        d = dict(d or {})
        allowed = {"bo", "schedule", "seed", "restart_margin"}
        for k in d:
            if k not in allowed:
                raise UserError(f"config: {k}: unknown key (allowed: {sorted(allowed)})")
        seed = d.get("seed", 0)
        if not isinstance(seed, int) or seed < 0:
            raise UserError(f"config: seed: must be an integer >= 0, got {seed!r}")
        margin = d.get("restart_margin")
        if margin is not None and not (isinstance(margin, int | float) and margin >= 0):
            raise UserError(f"config: restart_margin: must be >= 0 m or null, got {margin!r}")
        return cls(
            BOConfig.from_dict(d.get("bo", {})),
            ScheduleConfig.from_dict(d.get("schedule", {})),
            seed,
            None if margin is None else float(margin),
        )

    def to_dict(self) -> dict:
        return {
            "bo": self.bo.to_dict(),
            "schedule": self.schedule.to_dict(),
            "seed": self.seed,
            "restart_margin": self.restart_margin,
        }


@dataclass
class SubproblemRecord:
    """One finished subproblem: what was optimised and what it gave (ErrorFc in N, times in s).

    ``n_evaluations`` is the number of evaluations of the run so far (replayed ones included).
    This record is what progress listeners receive (CLI progress line, Prefect logger, the
    progress file).
    """

    index: int
    label: str
    names: tuple[str, ...]
    window: str
    error_before: float
    best_error: float
    global_error_after: float
    improved: bool
    n_simulations: int
    time_ask_tell: float
    time_simulation: float
    first_evaluation: int
    n_evaluations: int = 0


@dataclass
class IdentifyResult:
    """Outcome of :func:`identify` (errors in N, parameters in m, times in s)."""

    layout: ParameterLayout
    algorithm: str
    best_theta: np.ndarray
    best_error: float
    initial_error: float
    best_force: np.ndarray
    subproblems: list[SubproblemRecord]
    n_evaluations: int
    n_simulated: int  # simulations actually run by this call
    n_replayed: int  # evaluations taken from the journal
    time_ask_tell: float
    time_simulation: float
    store_path: Path
    journal_path: Path
    stop_reason: str = "completed"  # "completed" (schedule ended), "budget", "running" (partial)
    units: list[UnitRecord] = field(default_factory=list)

    @property
    def error_history(self) -> np.ndarray:
        """Global ErrorFc before the first and after each subproblem (N): Figure 8."""
        return np.array([self.initial_error] + [s.global_error_after for s in self.subproblems])


class BudgetReached(Exception):
    """The evaluation budget is used up (internal: ends the run cleanly)."""


class _Run:
    on_step = None  # called after every subproblem (writes the partial result)

    def __init__(self, layout, evaluator, reference, config, journal, listener, budget):
        self.layout = layout
        self.ev = evaluator
        self.ref = reference
        self.cfg = config
        self.journal = journal
        self.listener = listener or (lambda record: None)
        self.budget = budget  # max evaluations (replayed included), None = no limit
        self.windows = windows_for(layout.mast_x, layout.spans, reference.sector)
        self.i = 0
        self.records: list[dict] = []  # all evaluations in order (journal records)
        self.subs: list[SubproblemRecord] = []
        self.n_sim = 0
        self.n_replay = 0
        self.t_at = 0.0
        self.t_sim = 0.0
        self.xs = np.sort(layout.x)
        self.trust: dict[tuple[str, ...], np.ndarray | None] = {}  # next search radius (m)
        self.sub_window: dict[int, str] = {INITIAL: "global", FINAL: "global"}
        self.units: list[UnitRecord] = []
        self.unit_runner: Callable[[str, Callable[[], UnitRecord]], UnitRecord] = run_inline

    # -- evaluation with journal replay -------------------------------------------------------
    def errors_of(self, force: np.ndarray) -> dict[str, float]:
        force = self.ref.simulated(np.asarray(force, dtype=float))
        if force.shape != self.ref.x.shape:
            raise ValueError(
                f"forward returned force of shape {force.shape}, "
                f"reference grid is {self.ref.x.shape}"
            )
        return {k: error_fc(force, self.ref.force, self.ref.x, w) for k, w in self.windows.items()}

    def evaluate(self, sub, names, idx, values_list, incumbent, restart_x, keep_force=False):
        """Evaluate candidates (values of ``idx``); returns their journal records.

        At the budget, only the candidates that fit are evaluated (and journaled), then
        :class:`BudgetReached` ends the run: a rerun with a larger budget replays them.
        """
        cut = self.budget is not None and self.i + len(values_list) > self.budget
        if cut:
            values_list = values_list[: max(self.budget - self.i, 0)]
        n = len(values_list)

        def replayed(rec: dict, vals) -> dict | None:
            same = (
                rec["sub"] == sub
                and len(rec["values"]) == len(vals)
                and np.array_equal(np.asarray(rec["values"], dtype=float), vals)
                and (not keep_force or "force" in rec)
            )
            return rec if same else None

        def compute(values: list) -> list:
            reqs = []
            for vals in values:
                theta = incumbent.copy()
                theta[idx] = vals
                reqs.append(EvalRequest(theta, restart_x, incumbent.copy()))
            t0 = time.perf_counter()
            results = self.ev.map(reqs)
            self.t_sim += time.perf_counter() - t0
            return results

        def row(i: int, vals, res) -> dict:
            rec = {
                "i": i,
                "sub": sub,
                "names": list(names),
                "values": as_float_list(vals),
                "errors": self.errors_of(res.force),
                "wall_time": float(res.wall_time),
                "restart_x": restart_x,
            }
            if keep_force:
                rec["force"] = as_float_list(res.force)
            return rec

        out, todo, rows = replay_batch(self.journal, self.i, values_list, replayed, compute, row)
        for j, rec in zip(todo, rows, strict=True):
            out[j] = rec
        self.n_sim += len(todo)
        self.n_replay += n - len(todo)
        computed = set(todo)
        for j in range(n):
            out[j] = dict(out[j], replayed=j not in computed)
        self.records += out
        self.i += n
        if cut:
            raise BudgetReached
        return out

    def restart_x(self, names) -> float | None:
        x0 = min(self.layout[n].x for n in names)
        if self.cfg.restart_margin is not None:
            return float(x0 - self.cfg.restart_margin)
        prev = self.xs[self.xs < x0 - 1e-9]
        return float(prev[-1]) if prev.size else None

    # -- schedule ----------------------------------------------------------------------------
    def run_step(self, step: Step) -> None:
        sub = len(self.subs)
        idx = np.array([self.layout.index(n) for n in step.names])
        inc = self.theta.copy()
        bounds = trust_box(self.layout.bounds[idx], inc[idx], self.trust.get(step.names))
        rx = self.restart_x(step.names)
        first = self.i
        window = step.window
        self.sub_window[sub] = window
        batch_records: list[dict] = []

        def batch(values_list):
            recs = self.evaluate(sub, step.names, idx, values_list, inc, rx)
            batch_records.extend(recs)
            return [r["errors"][window] for r in recs]

        before = self.inc_errors[window]
        res = optimise_subproblem(
            step.names,
            bounds,
            inc[idx],
            before,
            batch,
            self.cfg.bo,
            seed=(self.cfg.seed + sub) % (2**31),
        )
        self.t_at += res.time_ask_tell
        self.trust[step.names] = next_trust_radius(
            bounds, res.best_values - res.incumbent_values, self.cfg.bo
        )
        if res.improved:
            self.theta[idx] = res.best_values
            self.inc_errors = dict(batch_records[res.best_index]["errors"])
        rec = SubproblemRecord(
            sub,
            step.label,
            step.names,
            window,
            before,
            self.inc_errors[window],
            self.inc_errors["global"],
            res.improved,
            res.n_simulations,
            res.time_ask_tell,
            res.time_simulation,
            first,
            self.i,
        )
        self.subs.append(rec)
        self.listener(rec)
        if self.on_step is not None:
            self.on_step()

    def run_nodes(self, nodes) -> None:
        for node in nodes:
            if isinstance(node, Step):
                self.run_step(node)
            else:
                self.run_repeat(node)

    def run_repeat(self, node: Repeat, units: bool = False) -> None:
        """The loop of ``node``; with ``units``, each pass runs its steps as work units
        grouped by span or mast (A1/A2's outer loop)."""
        tol = self.cfg.schedule.tolerance
        err = self.inc_errors[node.until]
        for k in range(node.max_passes):
            if err <= tol:
                break
            if units:
                for key, steps in _unit_groups(node.body):
                    self.unit(f"pass-{k + 1}-{key}", lambda steps=steps: self.run_nodes(steps))
            else:
                self.run_nodes(node.body)
            new = self.inc_errors[node.until]
            if new > (1.0 - self.cfg.schedule.min_rel_decrease) * err:
                break
            err = new

    def run_schedule(self, body) -> None:
        """The top of the schedule as work units: one per span window (A3-A5: the span's
        loop), per pass and span or mast for A1/A2's outer loop."""
        for node in body:
            if isinstance(node, Repeat) and node.label == "outer":
                self.run_repeat(node, units=True)
            elif isinstance(node, Repeat):
                self.unit(_unit_key(node.label), lambda node=node: self.run_repeat(node))
            else:
                self.unit(_unit_key(node.label), lambda node=node: self.run_step(node))

    # -- work units (a Prefect task each in the flows) ------------------------------------------
    def snapshot(self) -> dict:
        return {
            "i": self.i, "theta": self.theta.copy(), "inc_errors": dict(self.inc_errors),
            "n_records": len(self.records), "n_subs": len(self.subs), "n_sim": self.n_sim,
            "n_replay": self.n_replay, "t_at": self.t_at, "t_sim": self.t_sim,
            "trust": dict(self.trust), "sub_window": dict(self.sub_window),
        }  # fmt: skip

    def restore(self, snap: dict) -> None:
        """Back to the state of ``snap``; the journal keeps what was evaluated since, so a
        retried unit replays it."""
        self.i, self.theta = snap["i"], snap["theta"].copy()
        self.inc_errors = dict(snap["inc_errors"])
        del self.records[snap["n_records"] :]
        del self.subs[snap["n_subs"] :]
        self.n_sim, self.n_replay = snap["n_sim"], snap["n_replay"]
        self.t_at, self.t_sim = snap["t_at"], snap["t_sim"]
        self.trust, self.sub_window = dict(snap["trust"]), dict(snap["sub_window"])

    def unit(self, name: str, body: Callable[[], None]) -> None:
        """Run ``body`` as the work unit ``name`` through ``self.unit_runner``; every attempt
        starts from the state before the unit (a retry replays the journal)."""
        snap = self.snapshot()

        def attempt() -> UnitRecord:
            self.restore(snap)
            t0 = time.perf_counter()
            stop = "completed"
            try:
                body()
            except BudgetReached:
                stop = "budget"
            changed = tuple(
                n for n, a, b in zip(self.layout.names, snap["theta"], self.theta, strict=True)
                if a != b
            )  # fmt: skip
            return UnitRecord(
                name, float(snap["inc_errors"]["global"]), float(self.inc_errors["global"]),
                len(self.subs) - snap["n_subs"], self.i - snap["i"], self.n_sim - snap["n_sim"],
                time.perf_counter() - t0, changed, stop,
            )  # fmt: skip

        record = self.unit_runner(name, attempt)
        self.units.append(record)
        if record.stop_reason == "budget":
            raise BudgetReached


def _unit_key(label: str) -> str:
    """'span 8' / 'span 8 pair 3' -> 'span-08'; 'mast 8' -> 'mast-08'."""
    kind, number = label.split()[:2]
    return f"{kind}-{int(number):02d}"


def _unit_groups(steps) -> list[tuple[str, list]]:
    """Consecutive steps grouped by their span or mast key."""
    groups: list[tuple[str, list]] = []
    for st in steps:
        key = _unit_key(st.label)
        if groups and groups[-1][0] == key:
            groups[-1][1].append(st)
        else:
            groups.append((key, [st]))
    return groups


@dataclass(frozen=True)
class UnitRecord:
    """One work unit (span window, or mast/span group of a pass): global ErrorFc before and
    after (N), subproblems, evaluations and simulations, wall time (s), parameters changed."""

    name: str
    error_before: float
    error_after: float
    n_subproblems: int
    n_evaluations: int
    n_simulated: int
    wall_time: float
    changed: tuple[str, ...]
    stop_reason: str = "completed"

    def to_dict(self) -> dict:
        return {**self.__dict__, "changed": list(self.changed)}


def run_inline(name: str, attempt: Callable[[], UnitRecord]) -> UnitRecord:
    """The default unit runner: run the unit here, once."""
    return attempt()


def identify(
    layout: ParameterLayout,
    forward_evaluator: Evaluator,
    reference: Reference,
    algorithm: str,
    config: IdentifyConfig | dict | None = None,
    store_path: str | Path = "identify.nc",
    *,
    case_fingerprint: str = "",
    initial_theta: np.ndarray | None = None,
    true_theta: np.ndarray | None = None,
    on_subproblem: Callable[[SubproblemRecord], None] | None = None,
    max_evaluations: int | None = None,
    unit_runner: Callable[[str, Callable[[], UnitRecord]], UnitRecord] | None = None,
) -> IdentifyResult:
    """Identify the parameters of ``layout`` so the simulated force matches ``reference``.

    Parameters
    ----------
    layout : the variables (e.g. ``layout_for(case, identified_only=True)``); every request's
        ``theta`` is a vector of this layout (m).
    forward_evaluator : runs batches of :class:`EvalRequest`; each returns the filtered contact
        force (N) on ``reference.x``.
    reference : reference force on the simulation grid, with the analysis sector.
    algorithm : 'A1'..'A5'.
    config : :class:`IdentifyConfig` or its dict form (``{"bo": {...}, "schedule": {...},
        "seed": 0, "restart_margin": None}``).
    store_path : result file (netCDF); the journal is written beside it.
    case_fingerprint : identifies the forward model (case, discretisation...) for resume.
    initial_theta : starting point (m), default the design (zeros).
    true_theta : the true parameters when known (synthetic tests), stored in the result.
    on_subproblem : called with each finished :class:`SubproblemRecord` (progress listeners).
    max_evaluations : stop after this many evaluations (replayed ones included): the result
        file then holds the best point so far with ``stop_reason = "budget"``; the same call
        with a larger budget continues from the journal and equals an uninterrupted run.
    unit_runner : ``runner(name, attempt) -> UnitRecord`` runs each work unit (span window;
        pass and span/mast for A1/A2): default inline; the Prefect flow makes each a task run
        with retries (every attempt restarts the unit from its initial state and replays the
        journal, so a retry ends at the uninterrupted answer).
    """
    if max_evaluations is not None and max_evaluations < 1:
        raise UserError(f"--max-evaluations: must be >= 1, got {max_evaluations}")
    cfg = config if isinstance(config, IdentifyConfig) else IdentifyConfig.from_dict(config)
    schedule = build_schedule(layout, algorithm, cfg.schedule)
    theta0 = layout.zeros() if initial_theta is None else np.asarray(initial_theta, float).copy()
    layout.check(theta0, "initial_theta")
    store_path = Path(store_path)
    key = run_key(
        case=case_fingerprint,
        reference=reference.fingerprint,
        layout=list(layout.names),
        algorithm=schedule.algorithm,
        config=cfg.to_dict(),
        initial=as_float_list(theta0),
    )
    jpath = journal_path(store_path, key)
    journal = Journal(jpath, key, {"algorithm": schedule.algorithm, "config": cfg.to_dict()})
    run = _Run(layout, forward_evaluator, reference, cfg, journal, on_subproblem, max_evaluations)
    if unit_runner is not None:
        run.unit_runner = unit_runner
    run.theta = theta0.copy()
    (r0,) = run.evaluate(INITIAL, (), np.array([], int), [np.array([])], theta0, None, True)
    initial_force = np.asarray(r0["force"], dtype=float)
    run.inc_errors = dict(r0["errors"])
    initial_error = run.inc_errors["global"]

    def result_now(best_error: float, best_force: np.ndarray, stop="completed") -> IdentifyResult:
        return IdentifyResult(
            layout=layout,
            algorithm=schedule.algorithm,
            best_theta=run.theta.copy(),
            best_error=float(best_error),
            initial_error=float(initial_error),
            best_force=best_force,
            subproblems=list(run.subs),
            n_evaluations=run.i,
            n_simulated=run.n_sim,
            n_replayed=run.n_replay,
            time_ask_tell=run.t_at,
            time_simulation=run.t_sim,
            store_path=store_path,
            journal_path=jpath,
            stop_reason=stop,
            units=list(run.units),
        )

    def write(res: IdentifyResult, complete: bool) -> None:
        ds = identify_dataset(
            res, run, reference, cfg, key, case_fingerprint, theta0, initial_force, true_theta
        )
        ds.attrs["complete"] = int(complete)
        ds.attrs["stop_reason"] = res.stop_reason
        if max_evaluations is not None:
            ds.attrs["max_evaluations"] = int(max_evaluations)
        write_dataset_atomic(ds, store_path)

    def so_far(stop: str = "running") -> IdentifyResult:
        # the best force is only simulated at the end
        return result_now(run.inc_errors["global"], np.full_like(initial_force, np.nan), stop)

    # after every subproblem, the result so far
    run.on_step = lambda: write(so_far(), False)
    try:
        run.run_schedule(schedule.body)
        (rf,) = run.evaluate(FINAL, (), np.array([], int), [np.array([])], run.theta, None, True)
    except BudgetReached:
        result = so_far("budget")
        write(result, False)
        return result
    result = result_now(rf["errors"]["global"], np.asarray(rf["force"], dtype=float))
    write(result, True)
    return result
