"""Gauss-Newton / Levenberg-Marquardt identification with bounds and a Gaussian prior.

Objective (dimensionless)::

    Phi(theta, nu) = |W (predicted - observed)|^2 + |(theta - mu) / s|^2 + |(nu - nu0) / s_nu|^2

``W`` whitens each residual block by its noise (:mod:`inverse.residuals`), ``mu, s`` are the
parameters' prior (N(0, (bound/2)^2) by default), ``nu`` the observations' nuisances (record
offset, shift, stretch) with broad priors; ``theta`` and ``nu`` stay within their bounds.

One window (:func:`solve_window`, one call per window so that a Prefect task can run each) frees
the parameters of a set of spans, keeps the others fixed, and fits them with the nuisances to
all the data (the global error). Per iteration:

- one batch of finite-difference Jacobian columns through the Evaluator (forward differences
  with a fixed step ``fd_step``, 0.2 mm by default), each request restarted ``column_margin``
  before the parameter's span from the incumbent's run (causality) and truncated at
  ``x + column_length`` (samples after it are taken from the incumbent: the column has
  decayed); nuisance columns are analytic;
- a projected Levenberg-Marquardt step (Marquardt scaling; the damping follows a trust
  radius with MINPACK's updates) on the free variables not held at a bound; its trial point
  is evaluated by a FULL run (no restart) and accepted if it lowers Phi;
- when the descent stalls, the twin-wire swap trial (:mod:`inverse.gn.globalisation`): each
  run of up to ``swap_block_length`` consecutive free pairs exchanged, all in one batch of
  full runs; the best (or the union of the improving, non-overlapping swaps, if better) is
  kept if Phi drops, and the descent continues.

:func:`inverse.gn.run.identify_gn` runs the windows in order (each starting from the previous
estimate), then one Jacobian over all parameters at the solution for the joint Laplace
posterior.
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError
from inverse.evaluator import Evaluator
from inverse.gn.config import GNConfig
from inverse.gn.globalisation import Globalisation
from inverse.gn.posterior import WindowPosterior
from inverse.gn.results import JointPosterior, WindowResult
from inverse.gn.state import GNProblem, State
from inverse.posterior import laplace_covariance
from inverse.replay import COUNT_KINDS, EvaluationCounts, ReplayingEvaluator
from inverse.store import Journal

__all__ = ["Window", "jacobian_at", "joint_posterior", "solve_window"]


class Window(Globalisation, WindowPosterior):
    """The Levenberg-Marquardt loop of one window: descents, then swaps or multistarts when a
    descent stalls, then the polish."""

    def solve(self, s: State) -> tuple[State, np.ndarray, dict]:
        cfg = self.cfg
        stats = {
            "iterations": 0,
            "accepted": 0,
            "rejected": 0,
            "swap_trials": 0,
            "swaps_accepted": 0,
            "multistarts": 0,
            "polish_runs": 0,
            "polish_moves": 0,
            "history": [],
        }
        lin = self.fresh_jacobian(s, stats)
        lam = cfg.lambda0
        # the damping after the last accepted step: where a new descent of this window (after
        # a swap, from a multistart) begins; from lambda0 each began with 2-3 rejected trials
        lam_ok = cfg.lambda0
        swap_rounds = 0
        while True:
            s, lin, lam, lam_ok, reason = self.descend(s, lin, lam, lam_ok, stats)
            J = lin.jacobian_w
            # a descent that used its steps while the data are still misfit is crawling in a
            # wrong basin (twin wires exchanged): that is what the swaps are for
            crawling = reason == "max_iterations" and self.misfits(s)
            if not (swap_rounds < cfg.max_swap_rounds and (reason != "max_iterations" or crawling)):
                break
            swap_rounds += 1
            with self.ev.in_phase("swaps"):
                swapped, n, ranked = self.swap_trial(s, J)
            stats["swap_trials"] += n
            if swapped is None and cfg.multistart_starts and self.misfits(s):
                with self.ev.in_phase("multistart"):
                    swapped = self.multistart(s, ranked[: cfg.multistart_starts], stats, lam_ok)
            if swapped is None:
                break
            stats["swaps_accepted"] += 1
            s = swapped
            lin = self.fresh_jacobian(s, stats)
            lam = lam_ok  # a new descent from the swapped state, with its own step budget
        with self.ev.in_phase("polish"):
            s, J = self.polish(s, J, stats)
        stats["stop_reason"] = reason
        return s, J, stats

    def descend(self, s: State, lin, lam: float, lam_ok: float, stats: dict):
        """Accepted steps from ``s`` until the descent stalls or used ``max_iterations``:
        ``(state, linearisation, lam, lam_ok, reason)``, the Jacobian fresh at the end (the
        swaps, the polish and the posterior use it).

        A stall is only believed with a fresh Jacobian: a step from an updated one that is
        rejected (one trial) or too small recomputes the Jacobian and tries again."""
        cfg = self.cfg
        steps = 0
        while True:
            if steps >= cfg.max_iterations:
                reason = "max_iterations"
                break
            t, lam, stalled, lin = self.believed_trial(s, lin, lam, stats)
            if lin is None:
                lin = self.fresh_jacobian(s, stats)
                continue
            if stalled and lam > cfg.lambda0:
                # the trust radius had shrunk (after steps the linear model mispredicted):
                # before stopping, one more trial from lambda0, the Gauss-Newton step
                # (ca220-small seed 2 had stopped at Phi 2955 with lambda 3.75 after gains
                # of 0.1; a fresh window solve from that point reached Phi 115)
                t, lam, stalled = self.trial(s, lin.jacobian_w, cfg.lambda0, stats)
            if stalled:
                reason = stalled
                break
            lam_ok = lam
            steps += 1
            small = s.objective - t.objective < self.enough(t) and lam <= cfg.lambda0
            rho = stats["history"][-1]["rho"]
            # a small gain with a short step goes on to the swaps, with a fresh Jacobian
            lin = self.fresh_jacobian(t, stats) if small else self.after_step(s, t, lin, rho, stats)
            s = t
            if small:
                reason = "ftol"
                break
        if not lin.fresh:
            lin = self.fresh_jacobian(s, stats)
        return s, lin, lam, lam_ok, reason


def _as_replaying(evaluator: Evaluator, journal: Journal | None) -> ReplayingEvaluator:
    if isinstance(evaluator, ReplayingEvaluator) and journal is None:
        return evaluator
    return ReplayingEvaluator(evaluator, journal)


def _counts_since(ev: ReplayingEvaluator, before: dict) -> EvaluationCounts:
    now = ev.counts.to_dict()
    return EvaluationCounts(**{k: now[k] - before[k] for k in COUNT_KINDS})


def solve_window(
    problem: GNProblem,
    evaluator: Evaluator,
    spans,
    theta: np.ndarray,
    nuisance: np.ndarray | None = None,
    config: GNConfig | None = None,
    journal: Journal | None = None,
    posterior: bool = False,
) -> WindowResult:
    """Fit the parameters of ``spans`` (others fixed at ``theta``) and the nuisances to all data.

    theta : (n_parameters,) m, start (clipped to the bounds); nuisance : start (default: the
    observations' initial values). journal : replays and records this window's evaluations.
    posterior : this window's covariance is the run's posterior: measure its curvature
    (``GNConfig.curvature_directions``); else the Gauss-Newton Laplace covariance.
    """
    cfg = config or GNConfig()
    par = problem.parameters
    free = par.window_free(spans)
    if free.size == 0:
        raise UserError(f"window {tuple(spans)}: holds no parameter")
    ev = _as_replaying(evaluator, journal)
    before = ev.counts.to_dict()
    q = problem.observations.initial_nuisance() if nuisance is None else np.asarray(nuisance, float)
    win = Window(problem, ev, cfg, free)
    (s,) = win.full_runs([par.clip(theta)], [q])
    if not np.isfinite(s.objective):
        raise UserError(f"window {tuple(spans)}: the start point's residual is not finite")
    s, J, st = win.solve(s)
    with ev.in_phase("posterior"):
        cov, curvature = (
            win.posterior(s, J) if posterior else (laplace_covariance(J, win.scale), None)
        )
    obs = problem.observations
    return WindowResult(
        tuple(int(v) for v in spans),
        free,
        s.theta,
        s.nuisance,
        s.objective,
        s.chi2,
        J,
        s.residual_w,
        obs.predict(s.result, s.nuisance) - obs.observed,
        cov,
        st["iterations"],
        st["accepted"],
        st["rejected"],
        st["swap_trials"],
        st["swaps_accepted"],
        st["stop_reason"],
        _counts_since(ev, before),
        st["history"],
        curvature=curvature,
    )


def joint_posterior(
    problem: GNProblem,
    evaluator: Evaluator,
    theta: np.ndarray,
    nuisance: np.ndarray,
    config: GNConfig | None = None,
) -> JointPosterior:
    """One full run and one Jacobian over all parameters at ``theta``, and the posterior there
    (its curvature measured as ``config`` says)."""
    cfg = config or GNConfig()
    ev = _as_replaying(evaluator, None)
    win = Window(problem, ev, cfg, np.arange(len(problem.parameters)))
    with ev.in_phase("posterior"):
        (s,) = win.full_runs([np.asarray(theta, dtype=float)], [np.asarray(nuisance, float)])
        J = win.jacobian(s)
        cov, curvature = win.posterior(s, J)
    obs = problem.observations
    difference = obs.predict(s.result, s.nuisance) - obs.observed
    return JointPosterior(J, s.residual_w, difference, cov, s.objective, curvature)


def jacobian_at(
    problem: GNProblem,
    evaluator: Evaluator,
    theta: np.ndarray,
    nuisance: np.ndarray | None = None,
    config: GNConfig | None = None,
    free: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Whitened Jacobian and residual at ``theta`` without identifying (one full run + columns).

    Returns ``(J_w, r_w)``: (n_data, n_free + n_nuisance) with the columns of the parameters
    ``free`` (default: all) then the nuisances, and the (n_data,) whitened residual. The
    columns are computed exactly as in :func:`solve_window` (restarts, truncation, step).
    """
    cfg = config or GNConfig()
    ev = _as_replaying(evaluator, None)
    free = np.arange(len(problem.parameters)) if free is None else np.asarray(free, dtype=int)
    q = problem.observations.initial_nuisance() if nuisance is None else np.asarray(nuisance, float)
    win = Window(problem, ev, cfg, free)
    (s,) = win.full_runs([np.asarray(theta, dtype=float)], [q])
    return win.jacobian(s), s.residual_w
