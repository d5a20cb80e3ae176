"""Laplace posterior: covariance, identifiability, weakest directions, chi2/nu, bounds."""

from __future__ import annotations

import numpy as np

from inverse.posterior import (
    at_bound,
    block_fit,
    hessian_covariance,
    identifiability,
    laplace_covariance,
    weakest_directions,
    weakest_hessian_directions,
)


def test_covariance_equals_inverse_of_the_regularised_normal_matrix():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(40, 6)) * np.array([1e3, 1e2, 10, 1, 0.1, 0.0])
    s = np.array([0.0125, 0.0125, 0.025, 0.025, 0.01, 0.02])
    cov = laplace_covariance(J, s)
    np.testing.assert_allclose(cov, np.linalg.inv(J.T @ J + np.diag(1 / s**2)), rtol=1e-9)
    ident = identifiability(cov, s)
    assert abs(ident[-1]) < 1e-12  # zero column: prior only
    assert ident[0] > 0.999


def test_weakest_direction_of_a_sum_only_problem_is_the_difference():
    # the data determine w1 + w2 (to 0.1 mm) and nothing of w1 - w2
    J = np.array([[1.0, 1.0]]) / 1e-4
    s = np.array([0.0125, 0.0125])
    cov = laplace_covariance(J, s)
    weak = weakest_directions(cov, s, 2)
    np.testing.assert_allclose(np.abs(weak.pattern[0]), [2**-0.5, 2**-0.5], atol=1e-9)
    assert weak.pattern[0, 0] * weak.pattern[0, 1] < 0
    assert abs(weak.prior_fraction[0] - 1) < 1e-9
    np.testing.assert_allclose(weak.posterior_std[0], 0.0125, rtol=1e-9)
    # the sum direction: std of (w1 + w2)/sqrt(2) = 1e-4 / sqrt(2) (prior negligible)
    np.testing.assert_allclose(weak.posterior_std[1], 1e-4 / 2**0.5, rtol=1e-3)


def test_chi2_per_block_has_nu_as_its_mean_for_a_linear_gaussian_problem():
    rng = np.random.default_rng(1)
    n1, n2, p = 60, 15, 8
    J = rng.normal(size=(n1 + n2, p)) * 3.0
    J[n1:] *= 10  # the second block determines the parameters more strongly
    s = np.full(p, 1.0)
    cov = laplace_covariance(J, s)
    blocks = (slice(0, n1), slice(n1, n1 + n2))
    chi2 = []
    for _ in range(2000):
        theta = rng.normal(size=p) * s
        y = J @ theta + rng.normal(size=n1 + n2)
        est = cov @ J.T @ y
        r = J @ est - y
        fit = block_fit(J, r, r, cov, blocks)
        chi2.append(fit.chi2)
    mean = np.mean(chi2, axis=0)
    np.testing.assert_allclose(mean, fit.nu, rtol=0.03)
    assert fit.nu[1] < n2 - 4  # the strong block fits most of the parameters
    np.testing.assert_array_equal(fit.n, [n1, n2])


def test_at_bound_flags():
    flags = at_bound([0.025, 0.02499999, 0.0, -0.025, -0.02], [-0.025] * 5, [0.025] * 5)
    assert flags.tolist() == [True, True, False, True, False]


def _jacobian(seed: int, n_rows: int, column_scales) -> tuple[np.ndarray, np.ndarray]:
    """A whitened random Jacobian with columns of the given sizes, and a 12.5 mm prior std."""
    scales = np.asarray(column_scales, dtype=float)
    j = np.random.default_rng(seed).normal(size=(n_rows, scales.size)) * scales
    return j, np.full(scales.size, 0.0125)


def test_weak_directions_among_some_variables_leave_the_others_still():
    J, s = _jacobian(1, 20, [1e4, 1e3, 1e2, 10.0])
    among = np.array([True, True, False, True])
    v, lam = weakest_hessian_directions(J, s, 2, among=among)
    assert np.all(v[2] == 0.0)
    np.testing.assert_allclose(v.T @ v, np.eye(2), atol=1e-12)
    js = (J * s)[:, among]
    w = np.linalg.eigvalsh(js.T @ js + np.eye(3))
    np.testing.assert_allclose(lam, w[:2], rtol=1e-12)


def test_hessian_covariance_is_the_inverse_of_the_measured_hessian():
    J, s = _jacobian(2, 25, [3e4, 1e4, 3e3, 1e3])
    rng = np.random.default_rng(12)
    v, _ = weakest_hessian_directions(J, s, 4)
    js = J * s
    h_gn = js.T @ js + np.eye(4)
    cov, m, _, _ = hessian_covariance(J, s, v, v.T @ h_gn @ v)  # measured = Gauss-Newton's: Laplace
    np.testing.assert_allclose(cov, laplace_covariance(J, s), rtol=1e-8, atol=1e-16)
    e = rng.normal(size=(4, 4))
    h = h_gn + 0.3 * np.min(np.linalg.eigvalsh(h_gn)) * (e + e.T) / 4  # a residual-curvature term
    cov, m, _, _ = hessian_covariance(J, s, v, v.T @ h @ v)
    np.testing.assert_allclose(cov / np.outer(s, s), np.linalg.inv(h), rtol=1e-8)
    np.testing.assert_allclose(m, np.einsum("ik,ij,jk->k", v, h, v), rtol=1e-12)
    # in the span of two directions only: the complement and the cross terms stay Gauss-Newton's
    cov2, *_ = hessian_covariance(J, s, v[:, :2], v[:, :2].T @ h @ v[:, :2])
    q = v[:, :2] @ v[:, :2].T
    want = h_gn - q @ h_gn @ q + q @ h @ q
    np.testing.assert_allclose(cov2 / np.outer(s, s), np.linalg.inv(want), rtol=1e-8)


def test_an_indefinite_measured_hessian_is_reported_and_floored_at_the_prior():
    J, s = _jacobian(3, 25, [3e4, 1e4, 3e3, 1e3])
    v, _ = weakest_hessian_directions(J, s, 4)
    js = J * s
    w, u = np.linalg.eigh(js.T @ js + np.eye(4))
    w[1] = -5.0  # gradient differences across a kink: no quadratic fits Phi there
    h = (u * w) @ u.T
    cov, _, lowest, floored = hessian_covariance(J, s, v, v.T @ h @ v)
    assert abs(lowest + 5.0) < 1e-8 and floored == 1
    scaled = cov / np.outer(s, s)
    assert abs(u[:, 1] @ scaled @ u[:, 1] - 1.0) < 1e-10  # the prior's variance there
    _, _, lowest, floored = hessian_covariance(J, s, v, v.T @ (js.T @ js + np.eye(4)) @ v)
    assert lowest > 1.0 and floored == 0


def test_a_variable_at_a_bound_keeps_its_gauss_newton_variance_and_correlations():
    J, s = _jacobian(5, 25, [3e4, 1e4, 3e3, 1e3])
    J[:, 3] = J[:, 2] + 0.05 * J[:, 3]  # the held variable strongly coupled to the third one
    among = np.array([True, True, True, False])
    v, _ = weakest_hessian_directions(J, s, 3, among=among)
    js = J * s
    h = js.T @ js + np.eye(4)
    cov, *_ = hessian_covariance(J, s, v, 0.5 * (v.T @ h @ v), among)  # half the curvature inside
    gn = laplace_covariance(J, s)
    # the held variable: Gauss-Newton's variance and its correlations, as if not held
    assert abs(cov[3, 3] - gn[3, 3]) < 1e-12 * gn[3, 3]
    np.testing.assert_allclose(cov[3, :3], gn[3, :3], rtol=1e-8)
    # the others: Gauss-Newton's plus the measured change of their conditional covariance
    cond_gn = np.linalg.inv(h[:3, :3]) * 0.0125**2
    want = gn[:3, :3] + 2.0 * cond_gn - cond_gn  # halved curvature: conditional doubled
    np.testing.assert_allclose(cov[:3, :3], want, rtol=1e-8)
    # a lower measured curvature never narrows: not even the held variable's partner, which a
    # posterior conditional on the bound would pin (its variance there is cond_gn's)
    assert np.all(np.diag(cov) >= np.diag(gn) * (1 - 1e-12))
    assert cov[2, 2] > 10.0 * cond_gn[2, 2]
    assert np.all(np.linalg.eigvalsh(cov / np.outer(s, s)) > 0)
