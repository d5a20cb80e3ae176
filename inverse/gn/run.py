"""The Gauss-Newton driver: :class:`GNRun` runs the steps of a run's plan
(:func:`inverse.gn.plan.gn_steps`) one call at a time, and :func:`identify_gn` runs them all.

Each step goes through a step hook ``step_runner(step, attempt) -> record`` (by default
:func:`run_inline`, which calls ``attempt()``): the Prefect flow makes each step a task run
that may call ``attempt()`` again after a failure. A step that fails leaves the run's state
(parameters, nuisances, finished windows) at the step's start, and running it again replays
its journal; a run driven step by step and one driven by :func:`identify_gn` on the same
journals are one run, bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Callable

import numpy as np

from inverse.evaluator import Evaluator
from inverse.gn.config import GNConfig
from inverse.gn.plan import GNStep, gn_steps, step_journal, step_problem
from inverse.gn.results import GNResult, WindowResult, gn_result
from inverse.gn.state import GNProblem
from inverse.gn.ties import TiedEvaluator, pair_tie
from inverse.gn.window import joint_posterior, solve_window
from inverse.posterior import block_fit
from inverse.replay import ReplayingEvaluator
from inverse.residuals import ObservationSet

__all__ = ["GNRun", "StepRunner", "identify_gn", "run_inline", "solve_step"]

# runs one step: (step, attempt) -> the step's record; attempt() runs the step from its start
StepRunner = Callable[[GNStep, Callable[[], dict]], dict]


def solve_step(
    problem: GNProblem,
    evaluator: Evaluator,
    step: GNStep,
    theta: np.ndarray,
    nuisance: np.ndarray,
    cfg: GNConfig,
    posterior: bool = False,
) -> WindowResult:
    """Run the window of a ``static``, ``lowpass``, ``pairs`` or ``all`` step of ``problem``
    (the whole problem: :func:`step_problem` is applied here) from ``theta`` (m) and
    ``nuisance``; a static step starts the nuisances at their initial values."""
    staged = step_problem(problem, step)
    q = None if step.stage == "static" else nuisance
    if step.tied:
        tie = pair_tie(staged.parameters, staged.parameters.clip(theta))
        tied = GNProblem(tie.reduced, staged.observations)
        w = solve_window(tied, TiedEvaluator(evaluator, tie), step.spans, tie.project(theta), q,
                         cfg, posterior=posterior)  # fmt: skip
        w.theta = tie.expand(w.theta)
    else:
        w = solve_window(staged, evaluator, step.spans, theta, q, cfg, posterior=posterior)
    w.stage = step.stage_name
    return w


def run_inline(step: GNStep, attempt: Callable[[], dict]) -> dict:
    """The default step hook: run the step once, here."""
    return attempt()


def _key(theta) -> bytes:
    return np.ascontiguousarray(theta, dtype=float).tobytes()


class _Observing(ReplayingEvaluator):
    """A ReplayingEvaluator that keeps the first complete (not restarted, not truncated) result
    of the current journal: a step's start point, for its record."""

    def use_journal(self, journal) -> None:
        super().use_journal(journal)
        self.first_complete = None

    def map(self, requests):
        out = super().map(requests)
        for req, res in zip(requests, out, strict=True):
            if req.restart_x is None and req.stop_x is None and self.first_complete is None:
                self.first_complete = res
        return out


def _fit_summary(obs: ObservationSet, residual_w, difference, nu) -> dict:
    """chi2 (total and per block), chi2/nu with the given nu per block, residual RMS per block."""
    chi2 = [float(residual_w[s] @ residual_w[s]) for s in obs.block_slices]
    rms = [float(np.sqrt(np.mean(difference[s] ** 2))) for s in obs.block_slices]
    return {
        "chi2": float(sum(chi2)),
        "chi2_per_nu": float(sum(chi2) / max(float(np.sum(nu)), 1e-12)),
        "block_chi2_per_nu": [c / max(float(n), 1e-12) for c, n in zip(chi2, nu, strict=True)],
        "block_residual_rms": rms,
    }


class GNRun:
    """A Gauss-Newton run of ``problem`` step by step (rank 0; the evaluator may span ranks).

    Call :meth:`run_step` for each of :attr:`steps` in order (or :meth:`run` for all), then
    :meth:`result`. journal_dir : where the per-step journals live (None = no resume); key :
    identifies the run, so that a rerun replays its journals. theta0 : (n_parameters,) m start
    (default: the prior mean).
    """

    def __init__(
        self,
        problem: GNProblem,
        evaluator: Evaluator,
        config: GNConfig | None = None,
        journal_dir: str | os.PathLike | None = None,
        key: str = "",
        theta0: np.ndarray | None = None,
    ):
        self.problem = problem
        self.cfg = config or GNConfig()
        self.journal_dir, self.key = journal_dir, key
        self.ev = _Observing(evaluator)
        par = problem.parameters
        self.theta = par.prior_mean.copy() if theta0 is None else np.asarray(theta0, dtype=float)
        self.nuisance = problem.observations.initial_nuisance()
        self.windows: list[WindowResult] = []
        self.joint = None  # the JointPosterior of the last step, when there are several windows
        self.steps = gn_steps(problem, self.cfg)
        self.n_done = 0
        self.records: list[dict] = []  # one per step run, in order (the stage table)

    def run(self, step_runner: StepRunner | None = None) -> list[dict]:
        """Every step through ``step_runner`` (default :func:`run_inline`); their records."""
        runner = step_runner or run_inline
        return [runner(step, functools.partial(self.run_step, step)) for step in self.steps]

    def run_step(self, step: GNStep) -> dict:
        """Run ``step`` (its journal replayed); returns its record (JSON-able; chi2/nu and
        residual RMS per block before and after, counts, wall time in s, parameters changed)."""
        t0 = time.perf_counter()
        self.ev.use_journal(step_journal(self.journal_dir, self.key, step.label))
        before_counts = self.ev.counts.to_dict()
        before_phases = self.ev.phase_table()
        problem = step_problem(self.problem, step)
        obs = problem.observations
        par = problem.parameters
        if step.stage == "joint":
            j = joint_posterior(problem, self.ev, self.theta, self.nuisance, self.cfg)
            fit = block_fit(j.jacobian_w, j.residual_w, j.difference, j.fit_covariance,
                            obs.block_slices)  # fmt: skip
            self.joint = j
            summary = _fit_summary(obs, j.residual_w, j.difference, fit.nu)
            record = {"before": summary, "after": summary, "changed": [], "max_change_m": 0.0,
                      "stop_reason": "joint posterior"}  # fmt: skip
        else:
            theta_start = par.clip(self.theta)
            last = step.stage == "all" and not any(t.stage == "joint" for t in self.steps)
            w = solve_step(self.problem, self.ev, step, self.theta, self.nuisance, self.cfg,
                           last)  # fmt: skip
            # the nuisances the step started from (a static step: their initial values)
            q_before = obs.initial_nuisance() if step.stage == "static" else self.nuisance
            r0 = self.ev.first_complete
            d0 = obs.predict(r0, q_before) - obs.observed
            fit = block_fit(w.jacobian_w, w.residual_w, w.difference, w.fit_covariance,
                            obs.block_slices)  # fmt: skip
            moved = np.flatnonzero(w.theta != theta_start)
            record = {
                "before": _fit_summary(obs, obs.whiten(d0), d0, fit.nu),
                "after": _fit_summary(obs, w.residual_w, w.difference, fit.nu),
                "iterations": w.iterations,
                "accepted_fraction": w.accepted_fraction,
                "swaps_accepted": w.swaps_accepted,
                "stop_reason": w.stop_reason,
                "changed": [par.names[i] for i in moved],
                # the geometry's (a parameter acting on the whole record has its own units)
                "max_change_m": float(
                    np.max(np.abs(w.theta - theta_start)[~par.whole_record], initial=0.0)
                )
                if moved.size
                else 0,
            }
            self.windows.append(w)
            if step.stage != "static":  # the static data have no nuisances of the records
                self.nuisance = w.nuisance
            self.theta = w.theta
        self.n_done += 1
        now = self.ev.counts.to_dict()
        counts = {k: now[k] - before_counts[k] for k in now}
        record.update(
            name=step.task_name, label=step.label, stage=step.stage, spans=list(step.spans),
            block_names=[b.name for b in obs.blocks], counts=counts,
            phases=_phase_difference(self.ev.phase_table(), before_phases),
            wall_time=time.perf_counter() - t0,
        )  # fmt: skip
        self.records.append(record)
        return record

    def result(self) -> GNResult:
        """The :class:`~inverse.gn.results.GNResult` of the finished run: the last window's
        posterior, or the joint one after several windows."""
        if self.n_done != len(self.steps):
            raise RuntimeError("GNRun.result: not every step has run")
        last = self.windows[-1]
        if self.joint is None:
            J, residual_w, difference = last.jacobian_w, last.residual_w, last.difference
            cov_free, objective, free = last.covariance, last.objective, last.free
            curvature = last.curvature
        else:  # one Jacobian over all parameters at the solution
            j = self.joint
            J, residual_w, difference = j.jacobian_w, j.residual_w, j.difference
            cov_free, objective = j.covariance, j.objective
            free, curvature = np.arange(len(self.problem.parameters)), j.curvature
        counts = dataclasses.replace(self.ev.counts)  # a copy: the run's counts so far
        res = gn_result(
            self.problem, self.cfg, self.theta, self.nuisance, list(self.windows),
            (J, residual_w, difference, cov_free, objective, free), counts, last.stop_reason,
            curvature,
        )  # fmt: skip
        res.steps = list(self.records)
        return res


def _phase_difference(now: dict[str, dict], before: dict[str, dict]) -> dict[str, dict]:
    """The phases' counts and wall time of one step: ``now`` less ``before``, phases with
    evaluations only."""
    out = {}
    for phase, row in now.items():
        prev = before.get(phase, {})
        d = {k: v - prev.get(k, 0) for k, v in row.items()}
        if d["simulations"] or d["static_solves"]:
            out[phase] = d
    return out


def identify_gn(
    problem: GNProblem,
    evaluator: Evaluator,
    theta0: np.ndarray | None = None,
    config: GNConfig | None = None,
    journal_dir: str | os.PathLike | None = None,
    key: str = "",
    step_runner: StepRunner | None = None,
) -> GNResult:
    """The steps of :func:`~inverse.gn.plan.gn_steps` in order (each through ``step_runner``),
    then the posterior at the solution (see :class:`GNRun` for the arguments)."""
    run = GNRun(problem, evaluator, config, journal_dir, key, theta0)
    run.run(step_runner)
    return run.result()
