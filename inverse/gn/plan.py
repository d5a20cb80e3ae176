"""The plan of a Gauss-Newton run: its steps, what each fits and the journal of each.

A run is a list of steps (:func:`gn_steps`), each a call of
:func:`inverse.gn.window.solve_window` (or of the joint posterior):

- ``static-w0``, ``static-w1``, ... : the static data (surveys) alone, window by window, when
  static and dynamic data are fitted together (``GNConfig.static_first``);
- ``lowpass-2Hz-w0``, ... : frequency continuation, the force records low-passed at each cutoff
  (:mod:`inverse.gn.continuation`); ``pairs-w0``, ... : every twin pair tied to its mean
  (``GNConfig.pair_means_first``, which ties the low-pass steps too);
- ``w0``, ``w1``, ... : all data, window by window;
- ``final`` : one Jacobian over all parameters at the solution, when there are several windows.

The label of a step names its journal. :class:`inverse.gn.run.GNRun` runs the steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from inverse.gn.config import GNConfig
from inverse.gn.continuation import continuation_cutoffs, low_passed_observations
from inverse.gn.parameters import windows_of
from inverse.gn.state import GNProblem
from inverse.residuals import ObservationSet
from inverse.store import Journal, run_key

__all__ = ["GNStep", "gn_steps", "step_journal", "step_problem"]


@dataclass(frozen=True)
class GNStep:
    """One step of a Gauss-Newton run.

    label : journal part (``static-w0``, ``lowpass-2Hz-w0``, ``pairs-w0``, ``w0``, ``final``).
    stage : ``"static"`` (static data only), ``"lowpass"``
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
        ``lowpass-2Hz-window-03``, ``joint-posterior``."""
        if self.stage == "joint":
            return "joint-posterior"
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
    plan = windows_of(par.spans, cfg.window_size, cfg.window_overlap)
    every = tuple(sorted({s for w in plan for s in w}))
    steps = []
    if cfg.static_first and obs.dynamic and any(not o.dynamic for o in obs.observations):
        steps += [GNStep(f"static-w{k}", "static", w) for k, w in enumerate(plan)]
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


def step_journal(journal_dir, key: str, label: str) -> Journal | None:
    """The journal of the step ``label`` of the run ``key`` in ``journal_dir`` (None: none)."""
    if journal_dir is None:
        return None
    path = Path(journal_dir) / f"gn-{key[:16]}-{label}.jsonl"
    return Journal(path, run_key(run=key, part=label))
