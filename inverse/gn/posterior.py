"""The posterior of a window at its solution: the Laplace covariance, with the Hessian of Phi
measured in the span of the weakest directions (central differences of the gradient)."""

from __future__ import annotations

import numpy as np

from inverse.gn.state import State, WindowBase
from inverse.posterior import (
    MeasuredCurvature,
    hessian_covariance,
    laplace_covariance,
    weakest_hessian_directions,
)

__all__ = ["WindowPosterior", "fit_covariance"]


def fit_covariance(covariance: np.ndarray, curvature: MeasuredCurvature | None) -> np.ndarray:
    """The covariance whose ``J C J^T`` gives a fit's degrees of freedom: the Gauss-Newton
    (J^T J) one when the posterior's curvature was measured. The measured covariance is wider
    along weak directions, and its trace could exceed a block's size (chi2/nu of 3e16 on a run
    that missed its basin)."""
    return covariance if curvature is None else curvature.covariance_gauss_newton


class WindowPosterior(WindowBase):
    """The covariance of a window's free parameters and nuisances at a state."""

    def posterior(self, s: State, J: np.ndarray) -> tuple[np.ndarray, MeasuredCurvature | None]:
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
        block = v[:, probed].T @ hv[:, probed]  # V^T H V: all the covariance takes of H v
        cov, measured, lowest, floored = hessian_covariance(
            J, self.scale, v[:, probed], block, inside
        )
        full = lam.copy()
        full[probed] = measured
        method = "hessian" if whole else "directions"
        return cov, MeasuredCurvature(
            v, lam, full, steps * np.sqrt(lam), cov_gn, method, lowest, floored
        )

    def half_gradient(self, s: State) -> np.ndarray:
        """Half the gradient of Phi at ``s`` in prior-scaled variables (one Jacobian batch)."""
        js = self.jacobian(s) * self.scale
        return js.T @ s.residual_w + (self.z_of(s) - self.mean) / self.scale
