"""The settings of a Gauss-Newton identification and the optimiser's revision."""

from __future__ import annotations

import textwrap
from dataclasses import asdict, dataclass

from common.errors import UserError

__all__ = ["GN_REVISION", "USER_OPTIONS", "GNConfig", "options_help"]


# the optimiser's revision, part of a run's resume key: a change of its logic that takes another
# path from the same config must not replay (and then contradict) an older run's journals
# 2: swaps after a crawling descent, a step budget per descent; 3: a new descent
# of a window starts at the damping of the last accepted step, not at lambda0;
# 4: the damping follows a trust radius with MINPACK's updates; 5: multistart
# starts ranked by the Phi predicted after refitting the swapped candidate; 6: a
# descent whose damping has grown tries the Gauss-Newton step (lambda0) before it stops; 7:
# the multistart trigger looks at each data block's chi2, not at chi2 pooled over all blocks;
# 8: Broyden updates of the Jacobian between fresh ones (jacobian_updates), no Jacobian after a
# multistart descent's last step; 9: a step that would cross a bound fixes that variable at the
# bound and solves the others again (it was clipped); 10: a variable at a bound keeps its
# Gauss-Newton variance and correlations in the posterior (it was held, uncorrelated)
GN_REVISION = 10


@dataclass(frozen=True)
class GNConfig:
    """Settings of a Gauss-Newton identification (part of the resume key). The defaults are
    the ones users run (measured on the FE model: docs/gauss-newton.md, "Options").

    Options a user sets in the ``[gn]`` table (:data:`USER_OPTIONS`):

    max_iterations : accepted steps per descent (each followed by one Jacobian batch); a swap
        or a multistart that is kept starts a new descent with its own budget. A descent that
        used its budget while the data misfit (see ``multistart_chi2``) goes on to the swaps.
    chi2_tol : chi2 units; the descent ends when a step lowers Phi, or the linear model predicts
        it would lower Phi, by less than ``max(ftol * Phi, chi2_tol)``. 0.5: below that, most
        trials of the non-smooth FE forward are rejected (ca220-small seed 1: 36 of 71 against
        11 accepted, worth 2.3 in all) and the swaps and the polish take over sooner.
    cutoffs : Hz, frequency continuation: before the full-band fit, fit all data with the force
        records low-passed at each of these cutoffs in turn (increasing, each below the
        records' filter; :mod:`inverse.gn.continuation`); () = none. With pair_means_first,
        these stages fit pair means too.
    window_size : spans per window, None = all spans in one window.
    static_first : with static data (surveys) and dynamic data (records), first fit the static
        data alone (static solves only, cheap, nearly linear), window by window, and start the
        fit of all data from there: a survey brings the start into the force's basin.
    pair_means_first : with dynamic data and twin-wire pairs, fit all data with each pair tied
        to its mean first (the half-differences kept from the previous stage; a linear
        reparametrisation, :mod:`inverse.gn.ties`), window by window, then free every
        parameter: the force sees pair means far better than pair differences.
    column_margin : m before the first parameter of a parameter's span where its Jacobian
        column's run restarts from the incumbent's saved state (causality); None = full runs.
        20 m: within 2.4 % of full-run central differences on ca220-small (a dropper's static
        change spills upstream over its span).
    jacobian_updates : Broyden rank-one updates of the Jacobian after accepted steps before a
        fresh one (:func:`inverse.gn.descent.broyden_update`; a step's full run is its only
        cost). An update follows a step whose gain ratio is at least 0.75; a poorer step, a
        rejected or a stalled trial with an updated Jacobian, and the end of every descent take
        a fresh Jacobian, so the swaps, the polish and the posterior see fresh ones. 0 = a fresh
        Jacobian after every step. 4: ca220-small spans 3-4 seed 3 (force 2 N + survey at masts
        and mid-span) took 2502 simulations instead of 5339, droppers 0.332 mm RMS against
        0.444 (docs/gauss-newton.md, "Where the simulations go").
    max_swap_rounds : rounds of the twin-wire swap trial per window when a descent stalls
        (0 = no swaps, no multistarts).
    multistart_starts, multistart_chi2 : when no swap lowers Phi and the data misfit (some
        block, or all data pooled, has chi2 above ``multistart_chi2`` per point and above its
        99.9 % quantile under noise alone), short descents of ``multistart_iterations`` steps
        from ``multistart_starts`` swap candidates (the mirror image first, then the lowest
        Phi predicted); the best end point is kept if it lowers Phi (0 starts = off).
    polish_directions : at the end of a window, probe Phi by full runs at +-1 posterior std
        along this many weakest posterior directions, move to the parabola's minimum along each
        (within +-2 std) if that lowers Phi, and recompute the Jacobian; up to ``polish_rounds``
        rounds (0 = off). Where the forward is not smooth below the finite-difference step
        (contact switching), the descent stops short along the weakest directions.
    curvature_directions, hessian_max_variables : the posterior at the solution (the last
        window's, or the joint one of all windows) takes the Hessian of Phi in the span of its
        ``curvature_directions`` weakest Gauss-Newton directions from central differences of
        the gradient at +-``curvature_step`` posterior std along each (a full run and a Jacobian
        at each probe: 2 Jacobians per direction; the cross terms with the other directions
        stay J^T J's), or in every direction when the posterior has at most
        ``hessian_max_variables`` variables (parameters and nuisances). J^T J leaves out the
        residual-curvature term, not small where the data are weak
        (:func:`inverse.posterior.hessian_covariance`). 0 directions = J^T J's Laplace posterior.
        The 4 directions (8 Jacobians, ~145 runs for one span) against the whole Hessian (38
        Jacobians, ~646 runs), ca220-small span 3 seeds 3, 1, 2: 43 of 48 truths inside the 95 %
        intervals, RMS error / RMS std 1.35, against 45 of 48, 0.88 (docs/gauss-newton.md).

    Set in code only (tests of the optimiser, studies), not from a config file:

    fd_step : m, finite-difference step of the Jacobian columns (forward differences).
    restart_per : ``"span"`` (columns restart at their span's first parameter -
        ``column_margin``: one restart position per span, for a forward that saves one
        incumbent state per restart position) or ``"parameter"`` (at the parameter's own x).
    column_length : m after a parameter's x where its column is truncated; None = whole record.
    ftol : relative part of the descent's stopping test (see ``chi2_tol``).
    xtol : a step shorter than this (in prior-std units, 2-norm) ends the descent.
    lambda0 : initial Marquardt damping (relative to the diagonal of J^T J) of a window's first
        descent; later descents of the window start at the damping of its last accepted step.
    max_step : largest change of one variable per step, in its prior std (the step is scaled
        down to it, direction kept); None = no cap (the damping alone controls the step).
    swap_block_length : longest run of consecutive pairs exchanged together in a swap trial.
    multistart_iterations : steps of each multistart descent (8: with 4, ca220-small seed 2
        stayed in a local minimum at chi2/nu 42, 1.83 mm; with 8 it reached 1.01 mm).
    polish_rounds : rounds of the polish.
    window_overlap : spans shared by consecutive windows.
    curvature_step : posterior std of the curvature probes.
    """

    max_iterations: int = 15
    chi2_tol: float = 0.5
    cutoffs: tuple[float, ...] = (2.0, 5.0, 10.0)
    window_size: int | None = None
    static_first: bool = True
    pair_means_first: bool = False
    column_margin: float | None = 20.0
    jacobian_updates: int = 4
    max_swap_rounds: int = 6
    multistart_starts: int = 3
    multistart_chi2: float = 2.0
    polish_directions: int = 4
    curvature_directions: int = 4
    hessian_max_variables: int = 0
    # set in code only
    fd_step: float = 2e-4
    restart_per: str = "span"
    column_length: float | None = None
    ftol: float = 1e-6
    xtol: float = 1e-4
    lambda0: float = 1e-3
    max_step: float | None = None
    swap_block_length: int = 8
    multistart_iterations: int = 8
    polish_rounds: int = 3
    window_overlap: int = 0
    curvature_step: float = 1.0

    def __post_init__(self):
        def need(ok: bool, key: str, allowed: str):
            if not ok:
                raise UserError(f"config: gn.{key}: must be {allowed}, got {getattr(self, key)!r}")

        need(1e-6 <= self.fd_step <= 1e-2, "fd_step", "in [1e-6, 1e-2] m")
        need(self.column_margin is None or self.column_margin >= 0, "column_margin", ">= 0 m")
        need(self.restart_per in ("parameter", "span"), "restart_per", "'parameter' or 'span'")
        need(self.column_length is None or self.column_length > 0, "column_length", "> 0 m")
        need(
            isinstance(self.swap_block_length, int) and self.swap_block_length >= 1,
            "swap_block_length",
            "an integer >= 1",
        )
        need(self.multistart_chi2 >= 0, "multistart_chi2", ">= 0")
        for key in (
            "max_iterations", "jacobian_updates", "max_swap_rounds", "multistart_starts",
            "multistart_iterations", "polish_directions", "polish_rounds",
            "curvature_directions", "hessian_max_variables",
        ):  # fmt: skip
            v = getattr(self, key)
            need(isinstance(v, int) and v >= 0, key, "an integer >= 0")
        need(0 < self.ftol < 1, "ftol", "in (0, 1)")
        need(self.chi2_tol >= 0, "chi2_tol", ">= 0")
        need(self.xtol > 0, "xtol", "> 0")
        need(self.lambda0 >= 0, "lambda0", ">= 0")
        need(self.max_step is None or self.max_step > 0, "max_step", "> 0 (prior std) or null")
        need(0 < self.curvature_step <= 3, "curvature_step", "in (0, 3] posterior std")
        need(
            all(c > 0 for c in self.cutoffs) and list(self.cutoffs) == sorted(self.cutoffs),
            "cutoffs",
            "increasing cutoffs > 0 Hz",
        )
        need(
            self.window_size is None
            or (isinstance(self.window_size, int) and self.window_size >= 1),
            "window_size",
            "an integer >= 1 or null (all)",
        )

    @classmethod
    def from_dict(cls, d: dict | None) -> GNConfig:
        """The config of a ``[gn]`` table: only :data:`USER_OPTIONS`, over the defaults."""
        d = dict(d or {})
        for k in d:
            if k not in USER_OPTIONS:
                raise UserError(f"config: gn.{k}: unknown key (allowed: {sorted(USER_OPTIONS)})")
        if d.get("window_size") == "all":
            d["window_size"] = None
        if "cutoffs" in d:
            d["cutoffs"] = tuple(float(c) for c in d["cutoffs"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


# the options of a [gn] table (GNConfig.from_dict), each with its unit and when to change it;
# the other fields are set in code only
USER_OPTIONS = {
    "max_iterations": "accepted steps per descent (15); raise if a window stops on "
    "max_iterations with the data fit; lower to shorten runs",
    "chi2_tol": "chi2 units (0.5): least decrease of Phi worth a step; lower for a smooth "
    "forward, raise if many trial steps are rejected",
    "cutoffs": "Hz, increasing ([2, 5, 10]): low-pass stages before the full-band fit; [] "
    "when the start is close (a dense survey)",
    "window_size": "spans per window (all); 1-2 for long sections (cost per window)",
    "static_first": "fit the surveys alone first (true); false only to compare",
    "pair_means_first": "fit twin-pair means before the pairs (false); try with the force "
    "alone and no survey",
    "column_margin": "m before a parameter's span where its Jacobian column restarts (20); "
    "null = full runs, to check restarted columns",
    "jacobian_updates": "Broyden updates of the Jacobian between fresh ones (4); each saves "
    "one Jacobian batch, a fresh one is taken after a poor step and at a descent's end",
    "max_swap_rounds": "twin-wire swap rounds per window (6); 0 = no swaps, no multistarts",
    "multistart_starts": "short descents from swap candidates while a block misfits (3); "
    "0 = off, more for a start far off",
    "multistart_chi2": "chi2 per data point (2.0) above which a block is misfit and "
    "multistarts begin; raise for records with model error",
    "polish_directions": "weakest posterior directions probed by full runs at the end (4); "
    "0 = off (cheaper)",
    "curvature_directions": "weakest directions whose Hessian of Phi is measured for the "
    "posterior (4; 2 Jacobians each); 0 = the J^T J posterior",
    "hessian_max_variables": "variables up to which the whole Hessian is measured (0 = never; "
    "24 takes it for a one-span window: 2 Jacobians per variable, better calibrated)",
}


def options_help() -> str:
    """The ``[gn]`` options, one a line with unit, default and when to change it (CLI help)."""
    return "\n".join(
        textwrap.fill(f"{k}: {v}", 96, initial_indent="  ", subsequent_indent="      ")
        for k, v in USER_OPTIONS.items()
    )
