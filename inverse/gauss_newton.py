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
  with a fixed step ``fd_step``, 0.2 mm by default), each request restarted at
  ``x - restart_margin`` from the incumbent's run (causality) and truncated at
  ``x + column_length`` (samples after it are taken from the incumbent: the column has
  decayed); nuisance columns are analytic;
- a projected Levenberg-Marquardt step (Marquardt scaling; the damping follows a trust
  radius with MINPACK's updates) on the free variables not held at a bound; its trial point
  is evaluated by a FULL run (no restart) and accepted if it lowers Phi;
- when the descent stalls, the twin-wire swap trial: each run of up to ``swap_block_length``
  consecutive free pairs exchanged, all in one batch of full runs; the best (or the union of
  the improving, non-overlapping swaps, if better) is kept if Phi drops, and the descent
  continues.

:func:`inverse.gn_run.identify_gn` runs the windows in order (each starting from the previous
estimate), then one Jacobian over all parameters at the solution for the joint Laplace
posterior.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.stats import chi2 as chi2_dist

from common.errors import UserError
from inverse.evaluator import EvalRequest, Evaluator, ForwardResult
from inverse.gn_continuation import continuation_cutoffs, low_passed_observations
from inverse.gn_parameters import GNParameters
from inverse.posterior import (
    BlockFit,
    MeasuredCurvature,
    WeakDirections,
    at_bound,
    block_fit,
    hessian_covariance,
    identifiability,
    laplace_covariance,
    weakest_directions,
    weakest_hessian_directions,
)
from inverse.replay import EvaluationCounts, ReplayingEvaluator
from inverse.residuals import ObservationSet
from inverse.store import Journal

__all__ = [
    "GN_REVISION",
    "GNConfig",
    "GNProblem",
    "GNResult",
    "JointPosterior",
    "WindowResult",
    "align_nuisances",
    "gn_result",
    "jacobian_at",
    "joint_posterior",
    "solve_window",
]


# the optimiser's revision, part of a run's resume key: a change of its logic that takes another
# path from the same config must not replay (and then contradict) an older run's journals
# 2: swaps after a crawling descent, a step budget per descent (session 5); 3: a new descent
# of a window starts at the damping of the last accepted step, not at lambda0 (session 6);
# 4: the damping follows a trust radius with MINPACK's updates (session 7); 5: multistart
# starts ranked by the Phi predicted after refitting the swapped candidate (session 8); 6: a
# descent whose damping has grown tries the Gauss-Newton step (lambda0) before it stops; 7:
# the multistart trigger looks at each data block's chi2, not at chi2 pooled over all blocks
GN_REVISION = 7


def _parabola_shrink(slope: float, phi0: float, phi1: float) -> float:
    """Length factor in [0.1, 0.5] of the next step after a poor one: the minimum of the
    parabola with value ``phi0`` and slope ``slope`` (< 0) at 0 and value ``phi1`` at 1."""
    if not np.isfinite(phi1):
        return 0.1
    curvature = phi1 - phi0 - slope
    if slope >= 0 or curvature <= 0:
        return 0.5
    return float(np.clip(-0.5 * slope / curvature, 0.1, 0.5))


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
        reparametrisation, :mod:`inverse.gn_ties`), window by window, then free every
        parameter: the force sees pair means far better than pair differences.
    cutoffs : Hz, frequency continuation: before the full-band fit, fit all data with the force
        records low-passed at each of these cutoffs in turn (increasing, each below the
        records' filter; :mod:`inverse.gn_continuation`); () = none. With pair_means_first,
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


@dataclass(frozen=True)
class GNProblem:
    """What is identified (parameters) from what (observations)."""

    parameters: GNParameters
    observations: ObservationSet


@dataclass
class WindowResult:
    """The outcome of one window.

    spans : spans of the window; free : indices of its parameters.
    theta : (n_parameters,) m, all parameters after the window; nuisance : (n_nuisance,).
    objective : Phi at the end; chi2 : data part of it.
    jacobian_w : (n_data, n_free + n_nuisance) whitened Jacobian at ``theta`` (free, nuisances).
    residual_w, difference : (n_data,) whitened and unwhitened ``predicted - observed``.
    covariance : Laplace covariance of (free parameters, nuisances).
    counts : evaluations made by this window.
    """

    spans: tuple[int, ...]
    free: np.ndarray
    theta: np.ndarray
    nuisance: np.ndarray
    objective: float
    chi2: float
    jacobian_w: np.ndarray
    residual_w: np.ndarray
    difference: np.ndarray
    covariance: np.ndarray
    iterations: int
    accepted_steps: int
    rejected_steps: int
    swap_trials: int
    swaps_accepted: int
    stop_reason: str
    counts: EvaluationCounts
    history: list[dict] = field(default_factory=list)
    curvature: MeasuredCurvature | None = None  # the measured posterior (GNConfig.curvature_*)
    # "static" (static data only, see GNConfig.static_first), "pairs" (pair means only, see
    # GNConfig.pair_means_first: theta is expanded to all parameters, the Jacobian and the
    # covariance are over the pair means) or "all"
    stage: str = "all"

    @property
    def accepted_fraction(self) -> float:
        n = self.accepted_steps + self.rejected_steps
        return self.accepted_steps / n if n else 1.0

    @property
    def fit_covariance(self) -> np.ndarray:
        """The covariance of the fit's degrees of freedom (:func:`fit_covariance`)."""
        return fit_covariance(self.covariance, self.curvature)


def fit_covariance(covariance: np.ndarray, curvature: MeasuredCurvature | None) -> np.ndarray:
    """The covariance whose ``J C J^T`` gives a fit's degrees of freedom: the Gauss-Newton
    (J^T J) one when the posterior's curvature was measured. The measured covariance is wider
    along weak directions, and its trace could exceed a block's size (chi2/nu of 3e16 on a run
    that missed its basin)."""
    return covariance if curvature is None else curvature.covariance_gauss_newton


@dataclass
class GNResult:
    """The identification: estimate, posterior of all parameters and nuisances, fit, counts."""

    names: tuple[str, ...]  # parameters then nuisances
    theta: np.ndarray
    nuisance: np.ndarray
    covariance: np.ndarray  # (n_parameters + n_nuisance)^2
    prior_std: np.ndarray  # (n_parameters + n_nuisance,)
    identifiability: np.ndarray
    weak: WeakDirections  # over the parameters (nuisances marginalised)
    fit: BlockFit
    block_names: tuple[str, ...]
    block_units: tuple[str, ...]
    at_bound: np.ndarray  # (n_parameters + n_nuisance,) bool
    windows: list[WindowResult]
    counts: EvaluationCounts
    objective: float
    stop_reason: str
    curvature: MeasuredCurvature | None = None  # None: the Gauss-Newton Laplace posterior

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def accepted_fraction(self) -> float:
        a = sum(w.accepted_steps for w in self.windows)
        n = a + sum(w.rejected_steps for w in self.windows)
        return a / n if n else 1.0


class _State:
    """An evaluated point: parameters, nuisances, the full run there and its residual."""

    def __init__(self, problem: GNProblem, theta, nuisance, result: ForwardResult):
        obs = problem.observations
        par = problem.parameters
        self.theta = np.asarray(theta, dtype=float)
        self.nuisance = np.asarray(nuisance, dtype=float)
        self.result = result
        self.residual_w = obs.residual(result, self.nuisance)
        self.chi2 = float(self.residual_w @ self.residual_w)
        prior = (self.theta - par.prior_mean) / par.prior_std
        q = _nuisance_prior(obs)
        nres = (self.nuisance - q[0]) / q[1]
        self.objective = self.chi2 + float(prior @ prior) + float(nres @ nres)


def _nuisance_prior(obs: ObservationSet) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(initial, prior std, lower, upper) of the nuisances."""
    q = obs.nuisances
    return (
        np.array([n.initial for n in q], dtype=float),
        np.array([n.prior_std for n in q], dtype=float),
        np.array([n.lower for n in q], dtype=float),
        np.array([n.upper for n in q], dtype=float),
    )


def _fill_truncated(res: ForwardResult, base: ForwardResult) -> ForwardResult:
    """``res`` with its NaN samples (after stop_x) taken from the incumbent's run ``base``."""

    def fill(a, b):
        a = np.asarray(a, dtype=float)
        if a.shape != np.shape(b):
            return a
        return np.where(np.isnan(a), b, a)

    obs = {k: fill(v, base.observables.get(k, v)) for k, v in res.observables.items()}
    return ForwardResult(fill(res.force, base.force), res.wall_time, res.info, obs)


class _Window:
    """The Levenberg-Marquardt loop of one window."""

    def __init__(
        self, problem: GNProblem, evaluator: ReplayingEvaluator, config: GNConfig, free: np.ndarray
    ):
        self.p = problem
        self.ev = evaluator
        self.cfg = config
        self.free = np.asarray(free, dtype=int)
        self.static = not problem.observations.dynamic
        par = problem.parameters
        q0, qs, qlo, qhi = _nuisance_prior(problem.observations)
        self.scale = np.concatenate([par.prior_std[self.free], qs])
        self.lo = np.concatenate([par.lower[self.free], qlo])
        self.hi = np.concatenate([par.upper[self.free], qhi])
        self.mean = np.concatenate([par.prior_mean[self.free], q0])

    # evaluations -------------------------------------------------------------------------
    def full_runs(self, thetas: list[np.ndarray], nuisances: list[np.ndarray]) -> list[_State]:
        reqs = [EvalRequest(np.array(t, dtype=float), static_only=self.static) for t in thetas]
        results = self.ev.map(reqs)
        return [_State(self.p, t, q, r) for t, q, r in zip(thetas, nuisances, results, strict=True)]

    def jacobian(self, s: _State, free: np.ndarray | None = None) -> np.ndarray:
        """(n_data, n_free + n_nuisance) whitened Jacobian at ``s``."""
        free = self.free if free is None else free
        par, obs, cfg = self.p.parameters, self.p.observations, self.cfg
        reqs, steps = [], []
        for i in free:
            h = cfg.fd_step if s.theta[i] + cfg.fd_step <= par.upper[i] else -cfg.fd_step
            th = s.theta.copy()
            th[i] += h
            restart = stop = None
            if not self.static:
                if cfg.restart_margin is not None:
                    x_at = par.x[i]
                    if cfg.restart_per == "span":
                        x_at = par.x[par.span == par.span[i]].min()
                    restart = float(x_at - cfg.restart_margin)
                if cfg.column_length is not None:
                    stop = float(par.x[i] + cfg.column_length)
            reqs.append(EvalRequest(th, restart, s.theta.copy(), stop, self.static, True))
            steps.append(h)
        results = self.ev.map(reqs) if reqs else []
        base = obs.predict(s.result, s.nuisance)
        cols = [
            (obs.predict(_fill_truncated(r, s.result), s.nuisance) - base) / h
            for r, h in zip(results, steps, strict=True)
        ]
        jt = np.column_stack(cols) if cols else np.zeros((obs.n_data, 0))
        jn = obs.nuisance_jacobian(s.result, s.nuisance)
        return obs.whiten(np.hstack([jt, jn]))

    # the step ----------------------------------------------------------------------------
    def z_of(self, s: _State) -> np.ndarray:
        return np.concatenate([s.theta[self.free], s.nuisance])

    def split(self, s: _State, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = s.theta.copy()
        th[self.free] = z[: self.free.size]
        return th, z[self.free.size :].copy()

    def _steps(self, s: _State, J: np.ndarray):
        """The projected LM step as a function of the damping ``lam``, for one state and
        Jacobian: ``at(lam) -> (dz, predicted decrease of Phi, slope)``, slope = dPhi/dalpha
        at alpha = 0 along ``dz`` (of the linear model; negative)."""
        z = self.z_of(s)
        A = np.vstack([J, np.diag(1.0 / self.scale)])
        b = np.concatenate([s.residual_w, (z - self.mean) / self.scale])
        g = A.T @ b
        H = A.T @ A
        tol = 1e-12 * (self.hi - self.lo)
        held = ((z <= self.lo + tol) & (g > 0)) | ((z >= self.hi - tol) & (g < 0))
        f = ~held
        Hf = H[np.ix_(f, f)]
        d = np.diag(np.diag(Hf))

        def at(lam: float) -> tuple[np.ndarray, float, float]:
            dz = np.zeros_like(z)
            if f.any():
                dz[f] = np.linalg.solve(Hf + lam * d, -g[f])
            if self.cfg.max_step is not None:
                longest = np.max(np.abs(dz) / self.scale)
                if longest > self.cfg.max_step:
                    dz *= self.cfg.max_step / longest
            dz = np.clip(z + dz, self.lo, self.hi) - z
            Adz = A @ dz
            predicted = float(b @ b - np.sum((b + Adz) ** 2))
            return dz, predicted, float(2.0 * b @ Adz)

        return at

    def length(self, dz: np.ndarray) -> float:
        """Step length in prior-std units (2-norm)."""
        return float(np.linalg.norm(dz / self.scale))

    def damping_for_length(self, steps, lam: float, target: float) -> float:
        """The damping whose step is ``target`` long (prior-std units): the trust radius of a
        Levenberg-Marquardt step, found by bisection in log(lambda) above ``lam``."""
        lo = max(lam, 1e-9)
        hi = lo
        for _ in range(60):
            hi *= 10.0
            if self.length(steps(hi)[0]) <= target:
                break
        for _ in range(40):
            mid = np.sqrt(lo * hi)
            if self.length(steps(mid)[0]) > target:
                lo = mid
            else:
                hi = mid
            if hi / lo < 1.05:
                break
        return hi

    # swap trial --------------------------------------------------------------------------
    def swap_trial(
        self, s: _State, J: np.ndarray | None = None
    ) -> tuple[_State | None, int, list[_State]]:
        """Best state among the twin-wire swaps (None if none lowers Phi by
        ``swap_min_decrease``), trials made, and every candidate, the mirror image first, then
        the most promising first (the starts of :meth:`multistart`).

        Promising: with the Jacobian ``J`` at ``s``, the lowest Phi predicted after one
        Levenberg-Marquardt step from the candidate, with the swapped pairs' columns of ``J``
        exchanged (the wires are alike: a swapped state's Jacobian is nearly the incumbent's,
        relabelled); without ``J``, the lowest Phi of the candidate itself. A swap that is right
        only once its neighbours are refitted raises Phi unrefitted: on ca220-small seed 6
        (positions 1-4 exchanged) the right block was start 6 by Phi, start 3 by the
        prediction (``benchmarks/gn_swap_rank.py``).

        Candidates: every run of up to ``swap_block_length`` consecutive free pairs (ordered
        by x) exchanged together, and all pairs exchanged (the mirror image). The force sees
        mostly the lower wire of a pair, so which wire is which can be wrong over a stretch of
        several positions; exchanging one pair of such a stretch alone does not lower Phi,
        exchanging the stretch does.
        """
        in_window = set(self.free.tolist())
        par = self.p.parameters
        pairs = sorted(
            ((i, j) for i, j in par.pairs if i in in_window and j in in_window),
            key=lambda p: par.x[p[0]],
        )
        differ = [abs(s.theta[i] - s.theta[j]) > self.cfg.swap_min_difference for i, j in pairs]
        blocks = [
            tuple(range(a, b))
            for a in range(len(pairs))
            for b in range(a + 1, min(len(pairs), a + self.cfg.swap_block_length) + 1)
            if any(differ[a:b])
        ]
        everything = tuple(range(len(pairs)))
        if any(differ) and everything not in blocks:  # the mirror image: always a candidate
            blocks.append(everything)
        if not blocks:
            return None, 0, []

        def swapped(ks) -> np.ndarray:
            th = s.theta.copy()
            for k in ks:
                i, j = pairs[k]
                th[i], th[j] = s.theta[j], s.theta[i]
            return th

        states = self.full_runs([swapped(b) for b in blocks], [s.nuisance] * len(blocks))
        n = len(states)
        # the starts of a multistart: the mirror image (all pairs exchanged; the force hardly
        # tells it from the right labelling once both are refitted), then the most promising
        mirror = [t for b, t in zip(blocks, states, strict=True) if b == everything]
        col = {int(f): c for c, f in enumerate(self.free)}

        def promise(b, t: _State) -> float:
            if J is None:
                return t.objective
            Jb = J.copy()
            for k in b:
                ci, cj = col[pairs[k][0]], col[pairs[k][1]]
                Jb[:, [ci, cj]] = J[:, [cj, ci]]
            return t.objective - self._steps(t, Jb)(self.cfg.lambda0)[1]

        ranked = mirror + [
            t
            for _, _, t in sorted(
                (promise(b, t), k, t)
                for k, (b, t) in enumerate(zip(blocks, states, strict=True))
                if b != everything
            )
        ]
        order = sorted(
            (k for k, t in enumerate(states) if t.objective < self.kept_below(s)),
            key=lambda k: states[k].objective,
        )
        if not order:
            return None, n, ranked
        best = states[order[0]]
        union, used = [], set()
        for k in order:  # the improving blocks that do not overlap, best first
            if used.isdisjoint(blocks[k]):
                union.append(k)
                used.update(blocks[k])
        if len(union) > 1:
            (u,) = self.full_runs([swapped(sorted(used))], [s.nuisance])
            n += 1
            if u.objective < best.objective:
                best = u
        return best, n, ranked

    def multistart(
        self, s: _State, starts: list[_State], stats: dict, lam0: float
    ) -> _State | None:
        """Short descents (``multistart_iterations`` steps, no swaps, damping from ``lam0``)
        from each of ``starts``; the best end point if it lowers Phi below ``s``'s, else None."""
        best = None
        for t in starts:
            stats["multistarts"] += 1
            J = self.jacobian(t)
            stats["iterations"] += 1
            lam = lam0
            for _ in range(self.cfg.multistart_iterations):
                u, lam, stalled = self.trial(t, J, lam, stats)
                if stalled:
                    break
                t = u
                J = self.jacobian(t)
                stats["iterations"] += 1
            if best is None or t.objective < best.objective:
                best = t
        return best if best is not None and best.objective < self.kept_below(s) else None

    def kept_below(self, s: _State) -> float:
        """Phi below which a swap or multistart end point replaces ``s``."""
        return s.objective - self.cfg.swap_min_decrease

    def polish(self, s: _State, J: np.ndarray, stats: dict) -> tuple[_State, np.ndarray]:
        """Parabolic moves along the weakest posterior directions, checked by full runs."""
        k = min(self.cfg.polish_directions, self.scale.size)
        for _ in range(self.cfg.polish_rounds if k else 0):
            cov = laplace_covariance(J, self.scale) / np.outer(self.scale, self.scale)
            lam, vec = np.linalg.eigh(cov)  # scaled variables: parameters and nuisances alike
            dirs = [self.scale * vec[:, -1 - d] * np.sqrt(lam[-1 - d]) for d in range(k)]
            z0 = self.z_of(s)
            probes = [np.clip(z0 + sg * d, self.lo, self.hi) for d in dirs for sg in (-1.0, 1.0)]
            states = self.full_runs(*zip(*[self.split(s, z) for z in probes], strict=True))
            stats["polish_runs"] += len(states)
            move = np.zeros_like(z0)
            for d, (lo, hi) in zip(dirs, zip(states[::2], states[1::2], strict=True), strict=True):
                a = 0.5 * (lo.objective + hi.objective) - s.objective
                b = 0.5 * (hi.objective - lo.objective)
                if a > 0 and np.isfinite(a + b):
                    move += float(np.clip(-b / (2.0 * a), -2.0, 2.0)) * d
            best = min(states, key=lambda t: t.objective)
            if np.any(move):
                (t,) = self.full_runs(*zip(self.split(s, np.clip(z0 + move, self.lo, self.hi))))
                stats["polish_runs"] += 1
                if t.objective < best.objective:
                    best = t
            if not best.objective < s.objective - self.cfg.chi2_tol:
                break
            stats["polish_moves"] += 1
            s = best
            J = self.jacobian(s)
            stats["iterations"] += 1
        return s, J

    def posterior(self, s: _State, J: np.ndarray) -> tuple[np.ndarray, MeasuredCurvature | None]:
        """Covariance of (free parameters, nuisances) at ``s``: the Laplace posterior with the
        Hessian of Phi measured in the span of the weakest directions (see GNConfig)."""
        cov_gn = laplace_covariance(J, self.scale)
        whole = self.scale.size <= self.cfg.hessian_max_variables
        k = self.scale.size if whole else self.cfg.curvature_directions
        if not k or self.static:
            return cov_gn, None
        z0 = self.z_of(s)
        room = np.minimum(self.hi - z0, z0 - self.lo)  # both probes inside the bounds
        inside = room > 1e-3 * (self.hi - self.lo)  # at a bound: flagged, not probed
        v, lam = weakest_hessian_directions(J, self.scale, k, among=inside)
        nominal = self.cfg.curvature_step / np.sqrt(lam)  # scaled units
        steps, probes = [], []
        for d in range(v.shape[1]):
            dz = self.scale * v[:, d]
            moving = np.abs(dz) > 0
            limit = float(np.min(room[moving] / np.abs(dz[moving]), initial=np.inf))
            steps.append(min(nominal[d], 0.999 * limit))
            probes += [z0 + steps[-1] * dz, z0 - steps[-1] * dz]
        states = self.full_runs(*zip(*[self.split(s, z) for z in probes], strict=True))
        steps = np.array(steps)
        probed = steps > 0.1 * nominal
        hv = np.zeros((self.scale.size, v.shape[1]))  # H v: central differences of the gradient
        for d in np.flatnonzero(probed):
            gp, gm = (self.half_gradient(t) for t in states[2 * d : 2 * d + 2])
            hv[:, d] = (gp - gm) / (2.0 * steps[d])
        cov, measured, lowest, floored = hessian_covariance(
            J, self.scale, v[:, probed], hv[:, probed], inside
        )
        full = lam.copy()
        full[probed] = measured
        method = "hessian" if whole else "directions"
        return cov, MeasuredCurvature(
            v, lam, full, steps * np.sqrt(lam), cov_gn, method, lowest, floored
        )

    def half_gradient(self, s: _State) -> np.ndarray:
        """Half the gradient of Phi at ``s`` in prior-scaled variables (one Jacobian batch)."""
        js = self.jacobian(s) * self.scale
        return js.T @ s.residual_w + (self.z_of(s) - self.mean) / self.scale

    def misfits(self, s: _State) -> bool:
        """Whether the data at ``s`` are misfit: some residual block, or all data pooled, has
        chi2 above ``multistart_chi2`` per point and above its 99.9 % quantile under noise
        alone (chi2 with the block's size as degrees of freedom).

        Per block, because a pooled chi2 hides one block's misfit behind another's good fit
        (ca220-small seed 4, misaligned record: force 2.12 per point, survey 0.87, pooled
        1.90 under the threshold of 2; the descent stopped with pair 8's wires exchanged). The
        quantile keeps a small block (4 survey points: chi2/n > 2 by noise alone 9 % of the
        time) from starting multistarts on noise.
        """
        obs = self.p.observations
        r2 = s.residual_w**2
        slices = [*obs.block_slices, slice(0, obs.n_data)]
        for b in slices:
            n = b.stop - b.start
            chi2 = float(r2[b].sum())
            if n and chi2 > self.cfg.multistart_chi2 * n and chi2 > chi2_dist.ppf(0.999, n):
                return True
        return False

    # the loop ----------------------------------------------------------------------------
    def enough(self, s: _State) -> float:
        """Smallest decrease of Phi worth another step at ``s``."""
        return max(self.cfg.ftol * s.objective, self.cfg.chi2_tol)

    def trial(self, s: _State, J: np.ndarray, lam: float, stats: dict):
        """Damped steps from ``s`` until one lowers Phi: ``(state, lam, stalled)``.

        ``stalled`` is None with an accepted state, else why no step was taken: ``"xtol"``
        (step too short), ``"ftol"`` (predicted decrease too small), ``"no_decrease"``
        (``max_rejections`` trial runs in a row did not lower Phi).

        The damping follows a trust radius, as MINPACK's ``lmder`` does (Moré 1978): after a
        step whose gain ratio rho (actual / predicted decrease) is at least 0.75 the radius
        doubles (lambda halves); between 0.25 and 0.75 it is kept; below 0.25, and after a
        rejected step, the next step is as long as the minimum of the parabola through Phi at
        0 (value and slope) and at the trial, between 0.1 and 0.5 of the step's length. The
        fixed growth of lambda after a rejection (x2, then x4, ...) took two rejections on
        average to reach a step the forward accepts (session 6).
        """
        steps = self._steps(s, J)
        for _ in range(self.cfg.max_rejections):
            dz, predicted, slope = steps(lam)
            if self.length(dz) < self.cfg.xtol:
                return s, lam, "xtol"
            if predicted < self.enough(s):
                return s, lam, "ftol"
            th, q = self.split(s, self.z_of(s) + dz)
            if np.array_equal(th, s.theta):  # only nuisances moved: no simulation needed
                t = _State(self.p, th, q, s.result)
            else:
                (t,) = self.full_runs([th], [q])
            rho = (s.objective - t.objective) / predicted
            stats["history"].append(
                {"objective": s.objective, "trial": t.objective, "lambda": lam, "rho": rho}
            )
            accepted = rho > 1e-4 and np.isfinite(t.objective)
            if accepted and rho >= 0.75:
                lam_next = 0.5 * lam
            elif accepted and rho >= 0.25:
                lam_next = lam
            else:
                shrink = _parabola_shrink(slope, s.objective, t.objective)
                lam_next = self.damping_for_length(steps, lam, shrink * self.length(dz))
            if accepted:
                stats["accepted"] += 1
                return t, lam_next, None
            stats["rejected"] += 1
            lam = lam_next
        return s, lam, "no_decrease"

    def solve(self, s: _State) -> tuple[_State, np.ndarray, dict]:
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
        J = self.jacobian(s)
        stats["iterations"] += 1
        lam = cfg.lambda0
        # the damping after the last accepted step: where a new descent of this window (after
        # a swap, from a multistart) begins; from lambda0 each began with 2-3 rejected trials
        lam_ok = cfg.lambda0
        swap_rounds = 0
        steps = 0  # accepted steps of the main descent (multistart descents not counted)
        while True:
            stalled = None
            while stalled is None:
                if steps >= cfg.max_iterations:
                    stalled = "max_iterations"
                    break
                t, lam, stalled = self.trial(s, J, lam, stats)
                if stalled and lam > cfg.lambda0:
                    # the trust radius had shrunk (after steps the linear model mispredicted):
                    # before stopping, one more trial from lambda0, the Gauss-Newton step
                    # (ca220-small seed 2 had stopped at Phi 2955 with lambda 3.75 after gains
                    # of 0.1; a fresh window solve from that point reached Phi 115)
                    t, lam, stalled = self.trial(s, J, cfg.lambda0, stats)
                if stalled:
                    break
                lam_ok = lam
                steps += 1
                decrease = s.objective - t.objective
                s = t
                J = self.jacobian(s)  # also the posterior's, if this is the solution
                stats["iterations"] += 1
                if decrease < self.enough(s) and lam <= cfg.lambda0:
                    stalled = "ftol"  # a small gain with a short step goes on to that trial
            reason = stalled
            # a descent that used its steps while the data are still misfit is crawling in a
            # wrong basin (twin wires exchanged): that is what the swaps are for
            crawling = reason == "max_iterations" and self.misfits(s)
            if not (
                cfg.swap_trials
                and swap_rounds < cfg.max_swap_rounds
                and (reason != "max_iterations" or crawling)
            ):
                break
            swap_rounds += 1
            swapped, n, ranked = self.swap_trial(s, J)
            stats["swap_trials"] += n
            if swapped is None and cfg.multistart_starts and self.misfits(s):
                swapped = self.multistart(s, ranked[: cfg.multistart_starts], stats, lam_ok)
            if swapped is None:
                break
            stats["swaps_accepted"] += 1
            s = swapped
            J = self.jacobian(s)
            stats["iterations"] += 1
            lam = lam_ok
            steps = 0  # a new descent from the swapped state, with its own step budget
        s, J = self.polish(s, J, stats)
        stats["stop_reason"] = reason
        return s, J, stats


def _as_replaying(evaluator: Evaluator, journal: Journal | None) -> ReplayingEvaluator:
    if isinstance(evaluator, ReplayingEvaluator) and journal is None:
        return evaluator
    return ReplayingEvaluator(evaluator, journal)


def _counts_since(ev: ReplayingEvaluator, before: dict) -> EvaluationCounts:
    now = ev.counts.to_dict()
    return EvaluationCounts(
        **{
            k: now[k] - before[k]
            for k in ("full_runs", "restarted_runs", "static_solves", "replayed")
        }
    )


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
    free = par.indices_of_spans(spans)
    if free.size == 0:
        raise UserError(f"window {tuple(spans)}: holds no parameter")
    ev = _as_replaying(evaluator, journal)
    before = ev.counts.to_dict()
    q = problem.observations.initial_nuisance() if nuisance is None else np.asarray(nuisance, float)
    win = _Window(problem, ev, cfg, free)
    (s,) = win.full_runs([par.clip(theta)], [q])
    if not np.isfinite(s.objective):
        raise UserError(f"window {tuple(spans)}: the start point's residual is not finite")
    s, J, st = win.solve(s)
    cov, curvature = win.posterior(s, J) if posterior else (laplace_covariance(J, win.scale), None)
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


@dataclass
class JointPosterior:
    """The posterior of all parameters and nuisances at ``theta`` (after several windows)."""

    jacobian_w: np.ndarray
    residual_w: np.ndarray
    difference: np.ndarray
    covariance: np.ndarray
    objective: float
    curvature: MeasuredCurvature | None

    @property
    def fit_covariance(self) -> np.ndarray:
        """The covariance of the fit's degrees of freedom (:func:`fit_covariance`)."""
        return fit_covariance(self.covariance, self.curvature)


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
    win = _Window(problem, _as_replaying(evaluator, None), cfg, np.arange(len(problem.parameters)))
    (s,) = win.full_runs([np.asarray(theta, dtype=float)], [np.asarray(nuisance, dtype=float)])
    J = win.jacobian(s)
    cov, curvature = win.posterior(s, J)
    obs = problem.observations
    difference = obs.predict(s.result, s.nuisance) - obs.observed
    return JointPosterior(J, s.residual_w, difference, cov, s.objective, curvature)


def align_nuisances(
    problem: GNProblem,
    evaluator: Evaluator,
    theta: np.ndarray,
    nuisance: np.ndarray,
    config: GNConfig | None = None,
) -> np.ndarray:
    """The records' nuisances fitted alone at ``theta`` (m), the geometry held (see
    ``GNConfig.align_first``): one full run; returns the nuisance vector."""
    cfg = replace(config or GNConfig(), swap_trials=False, multistart_starts=0, polish_directions=0)
    obs = problem.observations
    cuts = continuation_cutoffs(cfg.cutoffs, obs)
    if cuts:
        problem = GNProblem(problem.parameters, low_passed_observations(obs, cuts[0]))
    win = _Window(problem, _as_replaying(evaluator, None), cfg, np.zeros(0, dtype=int))
    (s,) = win.full_runs([np.asarray(theta, dtype=float)], [np.asarray(nuisance, dtype=float)])
    s, _, _ = win.solve(s)
    return s.nuisance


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
    win = _Window(problem, ev, cfg, free)
    (s,) = win.full_runs([np.asarray(theta, dtype=float)], [q])
    return win.jacobian(s), s.residual_w


def gn_result(
    problem: GNProblem,
    cfg: GNConfig,
    theta: np.ndarray,
    nuisance: np.ndarray,
    windows: list[WindowResult],
    at_solution: tuple,
    counts: EvaluationCounts,
    stop_reason: str,
    curvature: MeasuredCurvature | None = None,
) -> GNResult:
    """The :class:`GNResult` of a finished run (``identify_gn``, or its steps run one by one).

    at_solution : ``(J_w, residual_w, difference, covariance of the free variables, objective,
    free parameter indices)`` of the last window, or of the joint posterior after several.
    Parameters outside the free set (a single window narrower than the sector) are not
    estimated: their posterior is their prior.
    """
    J, residual_w, difference, cov_free, objective, free = at_solution
    par, obs = problem.parameters, problem.observations
    n_par, n_q = len(par), obs.n_nuisance
    _, qs, qlo, qhi = _nuisance_prior(obs)
    prior_std = np.concatenate([par.prior_std, qs])
    cov = np.diag(prior_std**2)
    idx = np.concatenate([free, n_par + np.arange(n_q)])
    cov[np.ix_(idx, idx)] = cov_free
    fit = block_fit(J, residual_w, difference, fit_covariance(cov_free, curvature),
                    obs.block_slices)  # fmt: skip
    if curvature is not None:  # its Gauss-Newton covariance over all quantities, as ``cov``
        cov_gn = np.diag(prior_std**2)
        cov_gn[np.ix_(idx, idx)] = curvature.covariance_gauss_newton
        curvature = replace(curvature, covariance_gauss_newton=cov_gn)
    weak = weakest_directions(cov[:n_par, :n_par], par.prior_std, cfg.n_weak_directions)
    bounds = at_bound(
        np.concatenate([theta, nuisance]),
        np.concatenate([par.lower, qlo]),
        np.concatenate([par.upper, qhi]),
    )
    return GNResult(
        tuple(par.names) + tuple(n.name for n in obs.nuisances),
        theta,
        nuisance,
        cov,
        prior_std,
        identifiability(cov, prior_std),
        weak,
        fit,
        tuple(b.name for b in obs.blocks),
        tuple(b.units for b in obs.blocks),
        bounds,
        windows,
        counts,
        objective,
        stop_reason,
        curvature,
    )
