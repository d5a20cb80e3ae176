"""A whole Gauss-Newton run: its plan of steps and :func:`identify_gn`, which runs them.

A run is a list of steps (:func:`gn_steps`), each a call of
:func:`inverse.gn.window.solve_window` (or of the alignment, or of the joint posterior):

- ``static-w0``, ``static-w1``, ... : the static data (surveys) alone, window by window, when
  static and dynamic data are fitted together (``GNConfig.static_first``);
- ``align`` : the records' nuisances alone at the start geometry (``GNConfig.align_first``);
- ``lowpass-2Hz-w0``, ... : frequency continuation, the force records low-passed at each cutoff
  (:mod:`inverse.gn.continuation`); ``pairs-w0``, ... : every twin pair tied to its mean
  (``GNConfig.pair_means_first``, which ties the low-pass steps too);
- ``w0``, ``w1``, ... : all data, window by window;
- ``final`` : one Jacobian over all parameters at the solution, when there are several windows.

The label of a step names its journal. :func:`identify_gn` runs the plan in one call;
``problem.gn_windows`` runs it step by step (a Prefect task each) on the same journals.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from inverse.evaluator import Evaluator
from inverse.gn.config import GNConfig
from inverse.gn.continuation import continuation_cutoffs, low_passed_observations
from inverse.gn.parameters import windows_of
from inverse.gn.results import GNResult, WindowResult, gn_result
from inverse.gn.state import GNProblem
from inverse.gn.ties import TiedEvaluator, pair_tie
from inverse.gn.window import align_nuisances, joint_posterior, solve_window
from inverse.replay import ReplayingEvaluator
from inverse.residuals import ObservationSet
from inverse.store import Journal, run_key

__all__ = ["GNStep", "gn_steps", "identify_gn", "solve_step", "step_journal", "step_problem"]


@dataclass(frozen=True)
class GNStep:
    """One step of a Gauss-Newton run.

    label : journal part (``static-w0``, ``lowpass-2Hz-w0``, ``pairs-w0``, ``w0``, ``final``).
    stage : ``"static"`` (static data only), ``"align"`` (the nuisances alone), ``"lowpass"``
        (all data, the force records low-passed at ``cutoff_hz``), ``"pairs"`` (all data, pair
        means only), ``"all"`` (all data) or ``"joint"`` (the joint posterior after several
        windows: one Jacobian over all parameters, no iteration).
    spans : spans whose parameters the step frees. cutoff_hz : Hz, of a ``"lowpass"`` step.
    tied : the step fits pair means only (``GNConfig.pair_means_first``).
    """

    label: str
    stage: str
    spans: tuple[int, ...]
    cutoff_hz: float | None = None
    tied: bool = False

    @property
    def task_name(self) -> str:
        """``window-03``, ``window-03-04`` (first and last span), ``static-window-03``,
        ``lowpass-2Hz-window-03``, ``align-records``, ``joint-posterior``."""
        if self.stage == "joint":
            return "joint-posterior"
        if self.stage == "align":
            return "align-records"
        a, b = self.spans[0], self.spans[-1]
        name = f"window-{a:02d}" if a == b else f"window-{a:02d}-{b:02d}"
        if self.stage == "lowpass":
            return f"lowpass-{self.cutoff_hz:g}Hz-{name}"
        if self.stage in ("static", "pairs"):
            return f"{self.stage}-{name}"
        return name

    @property
    def stage_name(self) -> str:
        """The stage as a result names it (``WindowResult.stage``): ``static``,
        ``lowpass-2Hz`` (``lowpass-2Hz-pairs`` when tied), ``pairs``, ``all``."""
        if self.stage == "lowpass":
            return f"lowpass-{self.cutoff_hz:g}Hz" + ("-pairs" if self.tied else "")
        return self.stage


def gn_steps(problem: GNProblem, cfg: GNConfig) -> list[GNStep]:
    """The steps of a run of ``problem`` with ``cfg``, in order."""
    par, obs = problem.parameters, problem.observations
    plan = windows_of(sorted(set(par.span.tolist())), cfg.window_size, cfg.window_overlap)
    every = tuple(sorted({s for w in plan for s in w}))
    steps = []
    if cfg.static_first and obs.dynamic and any(not o.dynamic for o in obs.observations):
        steps += [GNStep(f"static-w{k}", "static", w) for k, w in enumerate(plan)]
    if cfg.align_first and obs.dynamic and obs.n_nuisance:
        steps.append(GNStep("align", "align", every))
    tied = bool(cfg.pair_means_first and par.pairs and obs.dynamic)
    for c in continuation_cutoffs(cfg.cutoffs, obs):
        steps += [
            GNStep(f"lowpass-{c:g}Hz-w{k}", "lowpass", w, c, tied) for k, w in enumerate(plan)
        ]
    if tied:
        steps += [GNStep(f"pairs-w{k}", "pairs", w, None, True) for k, w in enumerate(plan)]
    steps += [GNStep(f"w{k}", "all", w) for k, w in enumerate(plan)]
    if len(plan) > 1:
        steps.append(GNStep("final", "joint", every))
    return steps


def step_problem(problem: GNProblem, step: GNStep) -> GNProblem:
    """The problem a step fits: the static data alone, the records low-passed, or all data."""
    if step.stage == "lowpass":
        return GNProblem(problem.parameters, low_passed_observations(problem.observations,
                                                                     step.cutoff_hz))  # fmt: skip
    if step.stage == "static":
        static = [o for o in problem.observations.observations if not o.dynamic]
        return GNProblem(problem.parameters, ObservationSet(static))
    return problem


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


def step_journal(journal_dir, key: str, label: str) -> Journal | None:
    """The journal of the step ``label`` of the run ``key`` in ``journal_dir`` (None: none)."""
    if journal_dir is None:
        return None
    path = Path(journal_dir) / f"gn-{key[:16]}-{label}.jsonl"
    return Journal(path, run_key(run=key, part=label))


def identify_gn(
    problem: GNProblem,
    evaluator: Evaluator,
    theta0: np.ndarray | None = None,
    config: GNConfig | None = None,
    journal_dir: str | os.PathLike | None = None,
    key: str = "",
) -> GNResult:
    """The steps of :func:`gn_steps` in order, then the joint Laplace posterior of all
    parameters at the solution.

    theta0 : (n_parameters,) m start (default: the prior mean). journal_dir : where the per-
    step journals live (None = no resume); key : identifies the run (e.g. ``run_key(...)``
    of case, records, layout and config), so that a rerun replays its journals.
    """
    cfg = config or GNConfig()
    par = problem.parameters
    ev = ReplayingEvaluator(evaluator)
    theta = par.prior_mean.copy() if theta0 is None else np.asarray(theta0, dtype=float)
    q = problem.observations.initial_nuisance()
    steps = gn_steps(problem, cfg)
    n_final = sum(s.stage == "all" for s in steps)
    windows: list[WindowResult] = []
    joint = None
    for step in steps:
        ev.use_journal(step_journal(journal_dir, key, step.label))
        if step.stage == "align":
            q = align_nuisances(problem, ev, theta, q, cfg)
        elif step.stage == "joint":
            joint = joint_posterior(problem, ev, theta, q, cfg)
        else:
            posterior = step.stage == "all" and n_final == 1
            w = solve_step(problem, ev, step, theta, q, cfg, posterior)
            windows.append(w)
            theta = w.theta
            if step.stage != "static":
                q = w.nuisance
    last = windows[-1]
    if joint is None:
        J, residual_w, difference, objective = (
            last.jacobian_w, last.residual_w, last.difference, last.objective,
        )  # fmt: skip
        cov_free, curvature, free = last.covariance, last.curvature, last.free
    else:  # one Jacobian over all parameters at the solution
        J, residual_w, difference, cov_free, objective, curvature = (
            joint.jacobian_w, joint.residual_w, joint.difference, joint.covariance,
            joint.objective, joint.curvature,
        )  # fmt: skip
        free = np.arange(len(par))
    return gn_result(
        problem, cfg, theta, q, windows, (J, residual_w, difference, cov_free, objective, free),
        ev.counts, last.stop_reason, curvature,
    )  # fmt: skip
