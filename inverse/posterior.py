"""Laplace (Gauss-Newton) posterior at the solution: covariance, std, identifiability, weak
directions, chi2/nu per residual block and at-bound flags.

With the whitened data Jacobian ``J`` (n, p) and Gaussian prior std ``s`` (p,), the posterior
covariance of the linearised problem is ``C = (J^T J + diag(1/s^2))^-1``, computed from the SVD
of the stacked matrix ``[J; diag(1/s)]`` (no normal equations formed). The identifiability of
parameter k is ``1 - C_kk / s_k^2`` (0 = the data say nothing, 1 = fully determined). The weakest
directions are the eigenvectors of the prior-scaled covariance ``D^-1 C D^-1`` (``D = diag(s)``)
with the largest eigenvalues, returned as parameter patterns in m.

The effective number of parameters a block fits is the trace of its rows of the hat matrix
``H = J C J^T``; chi2/nu of a block uses ``nu = n_block - trace(H_block)``. For a linear-Gaussian
problem this makes ``E[chi2] = nu`` exactly, so chi2/nu far above 1 flags model error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BlockFit",
    "MeasuredCurvature",
    "WeakDirections",
    "at_bound",
    "block_fit",
    "hessian_covariance",
    "laplace_covariance",
    "weakest_hessian_directions",
    "identifiability",
    "weakest_directions",
]


def laplace_covariance(jacobian_w: np.ndarray, prior_std: np.ndarray) -> np.ndarray:
    """(p, p) posterior covariance (units of the parameters squared).

    jacobian_w : (n, p) whitened Jacobian (d residual / d parameter, 1/parameter unit).
    prior_std : (p,) prior std of each parameter.
    """
    J = np.asarray(jacobian_w, dtype=float)
    s = np.asarray(prior_std, dtype=float)
    M = np.vstack([J, np.diag(1.0 / s)])
    _, sv, vt = np.linalg.svd(M, full_matrices=False)
    cov = (vt.T / sv**2) @ vt
    return 0.5 * (cov + cov.T)


def weakest_hessian_directions(
    jacobian_w: np.ndarray, prior_std: np.ndarray, k: int, among: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` weakest directions of the Gauss-Newton Hessian in prior-scaled variables
    ``u = x / prior_std``: ``(V, lam)``, V (p, k) orthonormal columns, lam (k,) the curvature
    ``v^T (S J^T J S + I) v`` along each (1 = the prior's alone), smallest first. The posterior
    std along column v is ``1 / sqrt(lam)`` in u (``prior_std * v / sqrt(lam)`` in x).
    among : (p,) bool, the variables the directions may move (e.g. those not at a bound); the
    directions are those of the Hessian restricted to them, zero elsewhere."""
    js = np.asarray(jacobian_w, dtype=float) * np.asarray(prior_std, dtype=float)
    keep = np.ones(js.shape[1], bool) if among is None else np.asarray(among, dtype=bool)
    sub = js[:, keep]
    lam, vec = np.linalg.eigh(sub.T @ sub + np.eye(sub.shape[1]))
    k = max(0, min(int(k), lam.size))
    v = np.zeros((js.shape[1], k))
    v[keep] = vec[:, :k]
    return v, lam[:k]


@dataclass(frozen=True)
class MeasuredCurvature:
    """The curvature of Phi measured along the weakest Gauss-Newton directions.

    directions : (p, k) orthonormal, in prior-scaled variables (parameters then nuisances).
    gauss_newton, measured : (k,) curvature ``v^T H v`` (H = half the Hessian of Phi, scaled
        variables; 1 = the prior's alone) from ``J^T J`` and from the measured Hessian.
    step : (k,) the probe step in posterior std (GN) along each direction.
    covariance_gauss_newton : (p, p) the Laplace covariance from ``J^T J`` alone.
    method : ``directions`` (the Hessian in the span of the weakest directions) or ``hessian``
        (in every direction).
    min_eigenvalue : the lowest eigenvalue of the measured block ``sym(V^T H V)`` (scaled; 1 =
        the prior's alone). Negative: no quadratic fits Phi at the probe scale (a non-smooth
        forward, e.g. twin wires at one height, or not a minimum); the Laplace posterior does
        not hold there.
    prior_directions : how many eigen-directions of the assembled Hessian have at most the
        prior's curvature, so that the posterior there is the prior.
    """

    directions: np.ndarray
    gauss_newton: np.ndarray
    measured: np.ndarray
    step: np.ndarray
    covariance_gauss_newton: np.ndarray
    method: str = "directions"
    min_eigenvalue: float = float("nan")
    prior_directions: int = 0

    @property
    def ratio(self) -> np.ndarray:
        """(k,) measured / Gauss-Newton curvature (below 1: wider than GN's Laplace)."""
        return self.measured / self.gauss_newton


def hessian_covariance(
    jacobian_w: np.ndarray,
    prior_std: np.ndarray,
    directions: np.ndarray,
    block: np.ndarray,
    among: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """(p, p) covariance from the measured Hessian of Phi in the span of ``directions``.

    directions : (p, k) orthonormal (scaled variables), zero outside ``among``; block : (k, k)
    the measured ``V^T H V`` (H half the Hessian of Phi, scaled). Among the variables
    ``among`` (default all) H is ``V sym(V^T H V) V^T`` in that span and Gauss-Newton's outside
    it and across, with eigenvalues floored at 1 (the prior's: never wider than the prior).

    A variable outside ``among`` (at a bound, not probed) keeps its Gauss-Newton variance and
    correlations: the covariance is Gauss-Newton's plus, on the ``among`` block, the change the
    measured curvature makes to the covariance conditional on the others held (``C_meas|b -
    C_GN|b``). Conditioning alone would narrow the variables coupled to the held one (a twin
    wire's partner: 0.08 against 0.21 mm on ca220-small span 3 with the head mass calibrated),
    and mixing J^T J's cross terms with a measured block can make H indefinite. Positive
    definite whenever the measured block is: the result is at least ``C_meas|b`` on the block.
    Returns (covariance, measured ``v^T H v``, the lowest eigenvalue of the measured block, the
    number of eigenvalues floored at the prior's)."""
    s = np.asarray(prior_std, dtype=float)
    js = np.asarray(jacobian_w, dtype=float) * s
    h = js.T @ js + np.eye(s.size)
    keep = np.ones(s.size, bool) if among is None else np.asarray(among, dtype=bool)
    v = np.asarray(directions, dtype=float)[keep]
    m = np.asarray(block, dtype=float)
    m = 0.5 * (m + m.T)
    hk = h[np.ix_(keep, keep)]
    q = v @ v.T
    out = np.eye(q.shape[0]) - q  # the complement keeps Gauss-Newton's blocks
    hk = out @ hk @ out + out @ hk @ q + q @ hk @ out + v @ m @ v.T
    w, u = np.linalg.eigh(0.5 * (hk + hk.T))
    measured = (u / np.maximum(w, 1.0)) @ u.T
    if keep.all():
        cov = measured
    else:
        cov = np.linalg.inv(h)
        cov[np.ix_(keep, keep)] += measured - np.linalg.inv(h[np.ix_(keep, keep)])
    lowest = float(np.linalg.eigvalsh(m)[0]) if m.size else float("nan")
    return s[:, None] * cov * s[None, :], np.diag(m).copy(), lowest, int(np.sum(w <= 1.0))


def identifiability(covariance: np.ndarray, prior_std: np.ndarray) -> np.ndarray:
    """(p,) ``1 - var_post / var_prior`` (dimensionless, in [0, 1])."""
    return 1.0 - np.diag(covariance) / np.asarray(prior_std, dtype=float) ** 2


@dataclass(frozen=True)
class WeakDirections:
    """The least determined parameter combinations.

    pattern : (k, p) unit vectors in parameter space (m per unit of the pattern's amplitude).
    posterior_std : (k,) m, posterior std of the amplitude along each pattern.
    prior_fraction : (k,) posterior / prior std along the pattern in the prior-scaled metric
        (1 = not determined at all by the data).
    """

    pattern: np.ndarray
    posterior_std: np.ndarray
    prior_fraction: np.ndarray


def weakest_directions(covariance: np.ndarray, prior_std: np.ndarray, k: int) -> WeakDirections:
    """The ``k`` weakest directions (largest posterior/prior variance ratio first)."""
    s = np.asarray(prior_std, dtype=float)
    c = covariance / np.outer(s, s)
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    order = np.argsort(w)[::-1][: max(0, min(k, w.size))]
    patterns = (s[:, None] * v[:, order]).T
    patterns /= np.linalg.norm(patterns, axis=1, keepdims=True)
    # a sign convention, so that patterns are reproducible: largest entry positive
    sign = np.sign(patterns[np.arange(len(order)), np.argmax(np.abs(patterns), axis=1)])
    patterns *= sign[:, None]
    std = np.sqrt(np.einsum("ki,ij,kj->k", patterns, covariance, patterns))
    return WeakDirections(patterns, std, np.sqrt(np.clip(w[order], 0.0, None)))


@dataclass(frozen=True)
class BlockFit:
    """Fit statistics of the residual blocks (one entry per block).

    chi2 : whitened sum of squares; nu : effective degrees of freedom (n - fitted);
    rms : RMS of ``predicted - observed`` in the block's units; n : data points.
    """

    chi2: np.ndarray
    nu: np.ndarray
    rms: np.ndarray
    n: np.ndarray

    @property
    def chi2_per_nu(self) -> np.ndarray:
        return self.chi2 / np.maximum(self.nu, 1e-12)


def block_fit(
    jacobian_w: np.ndarray,
    residual_w: np.ndarray,
    difference: np.ndarray,
    covariance: np.ndarray,
    block_slices,
) -> BlockFit:
    """chi2, nu, RMS per block at the solution.

    jacobian_w : (n, p) whitened Jacobian of all estimated quantities; residual_w : (n,)
    whitened residual; difference : (n,) unwhitened ``predicted - observed``; covariance : (p, p)
    posterior covariance of the same quantities; block_slices : rows of each block.
    """
    JC = jacobian_w @ covariance
    hat_diag = np.einsum("ij,ij->i", JC, jacobian_w)
    chi2, nu, rms, n = [], [], [], []
    for s in block_slices:
        r = residual_w[s]
        chi2.append(float(r @ r))
        nu.append(float((s.stop - s.start) - hat_diag[s].sum()))
        rms.append(float(np.sqrt(np.mean(difference[s] ** 2))))
        n.append(s.stop - s.start)
    return BlockFit(np.array(chi2), np.array(nu), np.array(rms), np.array(n))


def at_bound(theta, lower, upper, rel_tol: float = 1e-3) -> np.ndarray:
    """(p,) True where ``theta`` is within ``rel_tol`` of the range from a bound."""
    theta, lower, upper = (np.asarray(a, dtype=float) for a in (theta, lower, upper))
    tol = rel_tol * (upper - lower)
    return (theta <= lower + tol) | (theta >= upper - tol)
