"""The outcome of a window and of a whole run: estimate, posterior, fit per block, counts."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from inverse.gn.config import GNConfig
from inverse.gn.posterior import fit_covariance
from inverse.gn.state import GNProblem, nuisance_prior
from inverse.posterior import (
    BlockFit,
    MeasuredCurvature,
    WeakDirections,
    at_bound,
    block_fit,
    identifiability,
    weakest_directions,
)
from inverse.replay import EvaluationCounts

__all__ = ["N_WEAK_DIRECTIONS", "GNResult", "JointPosterior", "WindowResult", "gn_result"]

# weakest posterior directions a result reports (patterns a user can look at)
N_WEAK_DIRECTIONS = 5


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
    # the record of each step run (inverse.gn.run.GNRun.run_step): stage, counts, the counts
    # and wall time of each phase (descent, swaps, multistart, polish, posterior), chi2/nu
    # before and after; the stage table of the result file
    steps: list[dict] = field(default_factory=list)
    # the whitened Jacobian at the solution, (n_data, free parameters then nuisances), and the
    # indices of those free parameters: what a linearised sensitivity of the estimate needs
    jacobian_w: np.ndarray | None = None
    free: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def accepted_fraction(self) -> float:
        a = sum(w.accepted_steps for w in self.windows)
        n = a + sum(w.rejected_steps for w in self.windows)
        return a / n if n else 1.0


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
    _, qs, qlo, qhi = nuisance_prior(obs)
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
    weak = weakest_directions(cov[:n_par, :n_par], par.prior_std, N_WEAK_DIRECTIONS)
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
        jacobian_w=np.asarray(J, dtype=float),
        free=np.asarray(free, dtype=int),
    )
