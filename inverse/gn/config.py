"""The settings of a Gauss-Newton identification and the optimiser's revision."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from common.errors import UserError

__all__ = ["GN_REVISION", "GNConfig"]


# the optimiser's revision, part of a run's resume key: a change of its logic that takes another
# path from the same config must not replay (and then contradict) an older run's journals
# 2: swaps after a crawling descent, a step budget per descent (session 5); 3: a new descent
# of a window starts at the damping of the last accepted step, not at lambda0 (session 6);
# 4: the damping follows a trust radius with MINPACK's updates (session 7); 5: multistart
# starts ranked by the Phi predicted after refitting the swapped candidate (session 8); 6: a
# descent whose damping has grown tries the Gauss-Newton step (lambda0) before it stops; 7:
# the multistart trigger looks at each data block's chi2, not at chi2 pooled over all blocks
GN_REVISION = 7


@dataclass(frozen=True)
class GNConfig:
    """Settings of a Gauss-Newton identification (part of the resume key).

    fd_step : m, finite-difference step of the Jacobian columns (forward differences).
    restart_margin : m before a parameter's x where its column's run restarts; None = full runs.
    restart_per : ``"parameter"`` (restart at each parameter's own x - margin) or ``"span"``
        (at the first parameter of its span - margin: one restart position per span, for a
        forward that saves one incumbent state per restart position).
    column_length : m after a parameter's x where its column is truncated; None = whole record.
    max_iterations : accepted steps per descent (each followed by one Jacobian batch); a swap
        or a multistart that is kept starts a new descent with its own budget. A descent that
        used its budget while the data misfit (see ``multistart_chi2``) goes on to the swaps.
    max_rejections : consecutive rejected trial steps before a window stops.
    ftol, chi2_tol : the descent ends when a step lowers Phi, or the linear model predicts it
        would lower Phi, by less than ``max(ftol * Phi, chi2_tol)`` (Phi is in chi2 units: a
        decrease of 1e-3 is a move of about 0.03 posterior std in the weakest direction).
    xtol : a step shorter than this (in prior-std units, 2-norm) ends the descent.
    lambda0 : initial Marquardt damping (relative to the diagonal of J^T J) of a window's first
        descent; later descents of the window (after a swap, multistarts) start at the damping
        of its last accepted step.
    max_step : largest change of one variable per step, in its prior std (the step is scaled
        down to it, direction kept); None = no cap (damping alone controls the step).
    swap_trials : try exchanging twin-wire pairs when the descent stalls.
    max_swap_rounds : swap rounds per window. swap_min_difference : m, pairs closer are skipped.
    swap_min_decrease : a swap or a multistart end point is kept only if it lowers Phi by more
        than this (chi2 units). 0 by default: at 1, on ca220-small seed 1 the 10 Hz stage no
        longer kept five end points each 0.1-0.2 below Phi = 3263, the steps accepted rose to
        85 % and the simulations fell by 20 %, but the run ended in a worse basin (chi2/nu
        7.3 against 1.2; docs/gauss-newton.md, "Session 7").
    swap_block_length : longest run of consecutive pairs exchanged together in a swap trial
        (1 = one pair at a time).
    multistart_starts, multistart_iterations, multistart_chi2 : when no swap lowers Phi and
        the data misfit (model or basin error: some block, or all data pooled, has chi2 above
        ``multistart_chi2`` per point and above its 99.9 % quantile under noise alone), short
        descents of ``multistart_iterations`` steps from ``multistart_starts`` swap candidates
        (the mirror image first, then the lowest Phi); the best end point is kept if it lowers
        Phi (0 starts = off).
    polish_directions, polish_rounds : at the end of a window, probe Phi by full runs at +-1
        posterior std along the ``polish_directions`` weakest posterior directions, move to
        the parabola's minimum along each (within +-2 std) if that lowers Phi, and recompute
        the Jacobian; up to ``polish_rounds`` rounds (0 directions = off). Where the forward is
        not smooth below the finite-difference step (contact switching), the Jacobian's
        gradient along the weakest directions is unreliable and the descent stops short there.
    window_size : spans per window, None = all spans in one window; window_overlap : spans.
    static_first : with static data (surveys) and dynamic data (records), first fit the static
        data alone (static solves only, cheap, nearly linear), window by window, and start the
        fit of all data from there: a survey brings the start into the force's basin.
    align_first : before the fits of the geometry to the records, fit the records' nuisances
        (offset, shift, stretch) alone at the start geometry, on the records low-passed at the
        lowest continuation cutoff (one full run: the nuisances' columns are analytic). Off by
        default: on ca220-small it recovered a record 0.3 m and 0.2 % off (seed 6; without it
        the geometry went to the exchanged-wire basin) but sent an aligned one (seed 1) into a
        wrong basin: the start geometry's force is too far from the record's to align on.
    pair_means_first : with dynamic data and twin-wire pairs, fit all data with each pair tied
        to its mean first (the half-differences kept from the previous stage; a linear
        reparametrisation, :mod:`inverse.gn.ties`), window by window, then free every
        parameter: the force sees pair means far better than pair differences.
    cutoffs : Hz, frequency continuation: before the full-band fit, fit all data with the force
        records low-passed at each of these cutoffs in turn (increasing, each below the
        records' filter; :mod:`inverse.gn.continuation`); () = none. With pair_means_first,
        these stages fit pair means too.
    n_weak_directions : weakest directions reported.
    curvature_directions, curvature_step, hessian_max_variables : the posterior at the solution
        (the last window's, or the joint one of all windows) takes the Hessian of Phi in the
        span of its ``curvature_directions`` weakest Gauss-Newton directions from central
        differences of the gradient at +-``curvature_step`` posterior std along each (a full
        run and a Jacobian at each probe: 2 Jacobians per direction; the cross terms with the
        other directions stay J^T J's), or in every direction when the posterior has at most
        ``hessian_max_variables`` variables (parameters and nuisances). J^T J leaves out the
        residual-curvature term, not small where the data are weak
        (:func:`inverse.posterior.hessian_covariance`). 0 directions = J^T J's Laplace posterior.
    """

    fd_step: float = 2e-4
    restart_margin: float | None = 5.0
    restart_per: str = "parameter"
    column_length: float | None = None
    max_iterations: int = 30
    max_rejections: int = 8
    ftol: float = 1e-6
    chi2_tol: float = 1e-3
    xtol: float = 1e-4
    lambda0: float = 1e-3
    max_step: float | None = None
    swap_trials: bool = True
    max_swap_rounds: int = 3
    swap_min_difference: float = 1e-4
    swap_min_decrease: float = 0.0
    swap_block_length: int = 8
    multistart_starts: int = 0
    multistart_iterations: int = 4
    multistart_chi2: float = 3.0
    polish_directions: int = 0
    polish_rounds: int = 2
    window_size: int | None = None
    window_overlap: int = 0
    static_first: bool = True
    align_first: bool = False
    pair_means_first: bool = False
    cutoffs: tuple[float, ...] = ()
    n_weak_directions: int = 5
    curvature_directions: int = 0
    curvature_step: float = 1.0
    hessian_max_variables: int = 0

    def __post_init__(self):
        def need(ok: bool, key: str, allowed: str):
            if not ok:
                raise UserError(f"config: gn.{key}: must be {allowed}, got {getattr(self, key)!r}")

        need(1e-6 <= self.fd_step <= 1e-2, "fd_step", "in [1e-6, 1e-2] m")
        need(self.restart_margin is None or self.restart_margin >= 0, "restart_margin", ">= 0 m")
        need(self.restart_per in ("parameter", "span"), "restart_per", "'parameter' or 'span'")
        need(self.column_length is None or self.column_length > 0, "column_length", "> 0 m")
        need(
            isinstance(self.swap_block_length, int) and self.swap_block_length >= 1,
            "swap_block_length",
            "an integer >= 1",
        )
        need(self.multistart_chi2 >= 0, "multistart_chi2", ">= 0")
        for key in (
            "max_iterations", "max_rejections", "max_swap_rounds", "n_weak_directions",
            "multistart_starts", "multistart_iterations", "polish_directions", "polish_rounds",
            "curvature_directions", "hessian_max_variables",
        ):  # fmt: skip
            v = getattr(self, key)
            need(isinstance(v, int) and v >= 0, key, "an integer >= 0")
        need(self.max_rejections >= 1, "max_rejections", "an integer >= 1")
        need(0 < self.ftol < 1, "ftol", "in (0, 1)")
        need(self.chi2_tol >= 0, "chi2_tol", ">= 0")
        need(self.xtol > 0, "xtol", "> 0")
        need(self.lambda0 >= 0, "lambda0", ">= 0")
        need(self.max_step is None or self.max_step > 0, "max_step", "> 0 (prior std) or null")
        need(self.swap_min_difference >= 0, "swap_min_difference", ">= 0 m")
        need(self.swap_min_decrease >= 0, "swap_min_decrease", ">= 0 (chi2 units)")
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
        d = dict(d or {})
        allowed = set(cls.__dataclass_fields__)
        for k in d:
            if k not in allowed:
                raise UserError(f"config: gn.{k}: unknown key (allowed: {sorted(allowed)})")
        if d.get("window_size") == "all":
            d["window_size"] = None
        if "cutoffs" in d:
            d["cutoffs"] = tuple(float(c) for c in d["cutoffs"])
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)
