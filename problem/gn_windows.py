"""Gauss-Newton step by step: the plan of :func:`inverse.gn.run.identify_gn` as separate
calls, so that a Prefect task can run each (``flows.identify_gn``).

:func:`~inverse.gn.run.gn_steps` lists the steps of a run (``static-w0``, ... when surveys are
fitted first, ``lowpass-2Hz-w0``, ..., ``w0``, ``w1``, ..., and ``final``, the joint posterior
over all parameters after several windows); :class:`GNWindowRun` runs them in order with
:func:`~inverse.gn.run.solve_step` as ``identify_gn`` does, on the journals of
:func:`problem.gn.run_gn` (same files, same keys: a windowed run replays a direct one and vice
versa), and writes the same ``identify.nc``, with a record of each step. A step that fails
leaves the run's state at the step's start; running the step again replays its journal. No
Prefect here.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from common.errors import UserError
from inverse.gn.results import GNResult, WindowResult, gn_result
from inverse.gn.run import GNStep, gn_steps, solve_step, step_journal, step_problem
from inverse.gn.state import GNProblem
from inverse.gn.window import align_nuisances, joint_posterior
from inverse.posterior import block_fit
from inverse.replay import EvaluationCounts, ReplayingEvaluator
from inverse.residuals import ObservationSet
from problem.gn import GNSetup, gn_journal, gn_run_config, write_gn_result

__all__ = ["GNStep", "GNWindowRun", "gn_steps"]


def _key(theta) -> bytes:
    return np.ascontiguousarray(theta, dtype=float).tobytes()


class _Observing(ReplayingEvaluator):
    """A ReplayingEvaluator that keeps the complete (not restarted, not truncated) results of
    the current journal, by parameter vector, and the first of them."""

    def use_journal(self, journal) -> None:
        super().use_journal(journal)
        self.complete: dict[bytes, object] = {}
        self.first_complete = None

    def map(self, requests):
        out = super().map(requests)
        for req, res in zip(requests, out, strict=True):
            if req.restart_x is None and req.stop_x is None:
                self.complete[_key(req.theta)] = res
                if self.first_complete is None:
                    self.first_complete = res
        return out


def _nuisance_prior(obs: ObservationSet):
    q = obs.nuisances
    return tuple(
        np.array([getattr(n, a) for n in q], dtype=float)
        for a in ("initial", "prior_std", "lower", "upper")
    )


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


class GNWindowRun:
    """A Gauss-Newton run of ``gn`` step by step (rank 0; the evaluator may span MPI ranks).

    Call :meth:`run_step` for each of :attr:`steps` in order, then :meth:`finish`. The state
    (parameters, nuisances, finished windows) advances only when a step succeeds.
    """

    def __init__(self, gn: GNSetup, evaluator, config: dict | None, out: str | Path):
        self.gn = gn
        self.cfg = gn_run_config(config)
        self.out = Path(out)
        self.journal_dir, self.key = gn_journal(gn, self.cfg, self.out)
        self.ev = _Observing(evaluator)
        par = gn.problem.parameters
        self.theta = par.prior_mean.copy()
        self.nuisance = gn.problem.observations.initial_nuisance()
        self.windows: list[WindowResult] = []
        self.final_windows: list[WindowResult] = []
        self.joint = None  # the JointPosterior of the last step, when there are several windows
        self.steps = gn_steps(gn.problem, self.cfg)
        if any(step.tied for step in self.steps):
            raise UserError(
                "config: gn.pair_means_first: not available in the windowed (flow) run; "
                "use catenary identify without --flow, or set it to false"
            )

    def run_step(self, step: GNStep) -> dict:
        """Run ``step`` (its journal replayed); returns its record (JSON-able; chi2/nu and
        residual RMS per block before and after, counts, wall time in s, parameters changed)."""
        t0 = time.perf_counter()
        self.ev.use_journal(step_journal(self.journal_dir, self.key, step.label))
        before_counts = self.ev.counts.to_dict()
        problem = step_problem(self.gn.problem, step)
        obs = problem.observations
        par = problem.parameters
        if step.stage == "joint":
            record = self._joint(problem, t0, before_counts)
        elif step.stage == "align":
            q0 = self.nuisance
            self.nuisance = align_nuisances(problem, self.ev, self.theta, q0, self.cfg)
            run = self.ev.first_complete  # the one full run, at the start geometry
            nu = np.array([sl.stop - sl.start for sl in obs.block_slices], dtype=float)
            d0, d1 = (obs.predict(run, q) - obs.observed for q in (q0, self.nuisance))
            record = {
                "before": _fit_summary(obs, obs.whiten(d0), d0, nu),
                "after": _fit_summary(obs, obs.whiten(d1), d1, nu),
                "changed": [n.name for n in obs.nuisances], "max_change_m": 0.0,
                "stop_reason": "records aligned",
            }  # fmt: skip
        else:
            theta_start = par.clip(self.theta)
            last = step.stage == "all" and not any(t.stage == "joint" for t in self.steps)
            w = solve_step(self.gn.problem, self.ev, step, self.theta, self.nuisance, self.cfg,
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
                "max_change_m": float(np.max(np.abs(w.theta - theta_start))) if moved.size else 0,
            }
            self.windows.append(w)
            if step.stage == "all":
                self.final_windows.append(w)
            if step.stage != "static":  # as in identify_gn
                self.nuisance = w.nuisance
            self.theta = w.theta
        now = self.ev.counts.to_dict()
        counts = {k: now[k] - before_counts[k] for k in now}
        record.update(
            name=step.task_name, label=step.label, stage=step.stage, spans=list(step.spans),
            block_names=[b.name for b in obs.blocks], counts=counts,
            wall_time=time.perf_counter() - t0,
        )  # fmt: skip
        return record

    def _joint(self, problem: GNProblem, t0: float, before_counts: dict) -> dict:
        obs = problem.observations
        j = joint_posterior(problem, self.ev, self.theta, self.nuisance, self.cfg)
        r_w, difference = j.residual_w, j.difference
        fit = block_fit(j.jacobian_w, r_w, difference, j.fit_covariance, obs.block_slices)
        self.joint = j
        summary = _fit_summary(obs, r_w, difference, fit.nu)
        return {"before": summary, "after": summary, "changed": [], "max_change_m": 0.0,
                "stop_reason": "joint posterior"}  # fmt: skip

    def result(self) -> GNResult:
        """The :class:`~inverse.gn.results.GNResult` of the finished steps (as identify_gn)."""
        problem = self.gn.problem
        par = problem.parameters
        if len(self.final_windows) + (self.joint is not None) != len(
            [s for s in self.steps if s.stage in ("all", "joint")]
        ):
            raise RuntimeError("GNWindowRun.result: not every step has run")
        last = self.windows[-1]
        if self.joint is None:
            J, residual_w, difference = last.jacobian_w, last.residual_w, last.difference
            cov_free, objective, free = last.covariance, last.objective, last.free
            curvature = last.curvature
        else:
            j = self.joint
            J, residual_w, difference = j.jacobian_w, j.residual_w, j.difference
            cov_free, objective, free = j.covariance, j.objective, np.arange(len(par))
            curvature = j.curvature
        c = self.ev.counts
        counts = EvaluationCounts(c.full_runs, c.restarted_runs, c.static_solves, c.replayed)
        return gn_result(
            problem, self.cfg, self.theta, self.nuisance, list(self.windows),
            (J, residual_w, difference, cov_free, objective, free), counts, last.stop_reason,
            curvature,
        )  # fmt: skip

    def finish(self) -> GNResult:
        """Write ``identify.nc`` (as :func:`problem.gn.run_gn`) and return the result."""
        result = self.result()
        write_gn_result(self.gn, result, self.cfg, self.key, self.out)
        return result
