"""SLEPc spectrum slicing (fem.eigensolver) on a pinned tensioned beam with a closed form."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from mpi4py import MPI

from fem.eigensolver import inertia_count, solve_gep
from fem.elements import tensioned_beam_local
from fem.errors import UserError

L, T, MASS, EI = 60.0, 12e3, 0.82, 139.5  # m, N, kg/m, N m^2


def pinned_beam(n_el: int, tension: float = T) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """K, M of a pinned-pinned tensioned beam in the vertical plane (w, beta DOFs)."""
    Ke, Me = tensioned_beam_local(1e7, EI, MASS, tension, L / n_el)
    idx = [2, 3, 7, 8]  # w1, beta1, w2, beta2
    ke, me = Ke[np.ix_(idx, idx)], Me[np.ix_(idx, idx)]
    nd = 2 * (n_el + 1)
    g = 2 * np.arange(n_el)[:, None] + np.arange(4)[None, :]
    rows = np.repeat(g, 4, axis=1).ravel()
    cols = np.tile(g, (1, 4)).ravel()
    K = sp.csr_matrix((np.tile(ke.ravel(), n_el), (rows, cols)), shape=(nd, nd))
    M = sp.csr_matrix((np.tile(me.ravel(), n_el), (rows, cols)), shape=(nd, nd))
    free = np.setdiff1d(np.arange(nd), [0, nd - 2])  # w = 0 at both ends
    return K[free][:, free].tocsr(), M[free][:, free].tocsr()


def analytic_hz(n: np.ndarray, tension: float = T) -> np.ndarray:
    """f_n of a pinned tensioned Euler-Bernoulli beam (Hz).

    f_n = (n / 2L) sqrt(T / m) sqrt(1 + n^2 pi^2 EI / (T L^2)), written so that T = 0 works.
    """
    k = n * np.pi / L
    return np.sqrt((tension * k**2 + EI * k**4) / MASS) / (2 * np.pi)


def frequency_errors(n_el: np.ndarray, tension: float, modes: np.ndarray) -> np.ndarray:
    """Mean relative error of the given modes on each mesh."""
    errs = []
    for ne in n_el:
        K, M = pinned_beam(int(ne), tension)
        f, _, _ = solve_gep(K, M, MPI.COMM_SELF, n_modes=int(modes.max()), keep_rows=[])
        fa = analytic_hz(modes, tension)
        errs.append(np.mean(np.abs(f[modes - 1] - fa) / fa))
    return np.array(errs)


def dense_hz(K: sp.spmatrix, M: sp.spmatrix) -> np.ndarray:
    lam = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True)
    return np.sqrt(lam) / (2 * np.pi)


@pytest.mark.mpi
def test_first_20_frequencies_match_closed_form():
    K, M = pinned_beam(240)
    f, _, info = solve_gep(K, M, MPI.COMM_WORLD, n_modes=20, keep_rows=[])
    fa = analytic_hz(np.arange(1, 21))
    assert info["n_modes"] == 20
    assert np.max(np.abs(f - fa) / fa) < 1e-3
    # the fine mesh is much better than the 0.1 % asked for: a regression guard
    assert np.max(np.abs(f - fa) / fa) < 1e-6


def test_frequency_convergence_rate_is_h4(record_property):
    """Hermite cubic beam: frequency error ~ h^4 (bending-dominated beam, T = 0)."""
    n_el = np.array([24, 48, 96, 192])
    errs = frequency_errors(n_el, 0.0, np.arange(6, 11))
    slope = np.polyfit(np.log(L / n_el), np.log(errs), 1)[0]
    record_property("frequency_convergence_rate_bending", float(slope))  # xdist sends plain types
    print(f"fitted frequency convergence rate (T = 0): {slope:.3f}, errors {errs}")
    assert abs(slope - 4.0) < 0.3


def test_tensioned_beam_rate_tends_to_h4(record_property):
    """With T = 12 kN the string part (error ~ h^6) dominates on coarse meshes; the bending
    part (~ h^4, weight pi^2 n^2 EI / (T L^2) ~ 0.3 %) takes over as h -> 0."""
    n_el = np.array([24, 48, 96, 192, 384])
    errs = frequency_errors(n_el, T, np.arange(6, 11))
    local = np.log2(errs[:-1] / errs[1:])
    record_property("frequency_convergence_rates_tensioned", local.tolist())
    print(f"local convergence rates (T = 12 kN): {np.round(local, 2)}")
    assert np.all(local > 3.7) and np.all(local < 6.3)
    assert local[-1] < local[0]  # tending from the string rate towards 4
    assert abs(local[-1] - 4.0) < 0.3


@pytest.mark.mpi
def test_matches_dense_eigh_and_is_mass_normalised():
    K, M = pinned_beam(300)
    n_modes = 150
    f, phi, info = solve_gep(K, M, MPI.COMM_WORLD, n_modes=n_modes, slice_size=40)
    ref = dense_hz(K, M)[:n_modes]
    assert info["n_slices"] >= 3
    assert np.max(np.abs(f - ref) / ref) < 1e-8
    assert phi.shape == (K.shape[0], n_modes)
    assert np.max(np.abs(phi.T @ (M @ phi) - np.eye(n_modes))) < 1e-8
    # K-orthogonality: Phi^T K Phi = diag(omega^2)
    omega2 = (2 * np.pi * f) ** 2
    assert np.max(np.abs(phi.T @ (K @ phi) - np.diag(omega2))) < 1e-8 * omega2.max()


@pytest.mark.mpi
def test_kept_rows_are_rows_of_the_full_shapes():
    K, M = pinned_beam(150)
    keep = np.arange(3, K.shape[0], 7)
    _, full, _ = solve_gep(K, M, MPI.COMM_WORLD, n_modes=30)
    f, part, _ = solve_gep(K, M, MPI.COMM_WORLD, n_modes=30, keep_rows=keep)
    assert part.shape == (keep.size, 30)
    sign = np.sign(np.sum(part * full[keep], axis=0))  # sign convention uses kept rows
    np.testing.assert_allclose(part, full[keep] * sign, atol=1e-8)


@pytest.mark.mpi
def test_count_below_f_max_equals_inertia_count():
    K, M = pinned_beam(200)
    f_max = 150.0  # Hz
    f, _, info = solve_gep(K, M, MPI.COMM_WORLD, f_max=f_max, keep_rows=[])
    count = inertia_count(K, M, (2 * np.pi * f_max) ** 2, MPI.COMM_SELF)
    ref = dense_hz(K, M)
    assert len(f) == count == np.sum(ref < f_max) == info["inertia_below_hi"]
    assert f.max() < f_max
    assert np.max(np.abs(f - ref[:count]) / ref[:count]) < 1e-8


@pytest.mark.mpi
def test_two_ranks_give_the_serial_reference():
    comm = MPI.COMM_WORLD
    K, M = pinned_beam(200)
    f, _, info = solve_gep(K, M, comm, n_modes=120, slice_size=25)
    ref = dense_hz(K, M)[:120]
    assert info["n_groups"] == comm.Get_size()
    assert np.max(np.abs(f - ref) / ref) < 1e-10
    # every rank holds the same result
    assert np.array_equal(comm.bcast(f, root=0), f)
    if comm.Get_size() > 1:
        assert len({s["group"] for s in info["slices"]}) == comm.Get_size()


@pytest.mark.mpi
def test_double_eigenvalues_are_all_found():
    """Two identical uncoupled beams: every eigenvalue is double and must appear twice."""
    K1, M1 = pinned_beam(80)
    K = sp.block_diag([K1, K1]).tocsr()
    M = sp.block_diag([M1, M1]).tocsr()
    f, phi, _ = solve_gep(K, M, MPI.COMM_WORLD, n_modes=41, slice_size=10)
    ref = np.repeat(dense_hz(K1, M1)[:21], 2)[:41]
    assert len(f) == 41
    assert np.max(np.abs(f - ref) / ref) < 1e-8
    assert np.max(np.abs(phi.T @ (M @ phi) - np.eye(41))) < 1e-8


def test_mumps_factor_agrees():
    K, M = pinned_beam(100)
    f, _, info = solve_gep(K, M, MPI.COMM_SELF, n_modes=40, factor="mumps")
    assert info["factor"] == "mumps"
    ref = dense_hz(K, M)[:40]
    assert np.max(np.abs(f - ref) / ref) < 1e-8


def test_bad_arguments_raise_user_error():
    K, M = pinned_beam(10)
    with pytest.raises(UserError, match="n_modes"):
        solve_gep(K, M, MPI.COMM_SELF, n_modes=10_000)
    with pytest.raises(UserError, match="f_max"):
        solve_gep(K, M, MPI.COMM_SELF, f_max=-1.0)
    with pytest.raises(UserError, match="keep_rows"):
        solve_gep(K, M, MPI.COMM_SELF, n_modes=3, keep_rows=np.array([5, 2]))


def test_a_missing_mode_is_an_error(monkeypatch):
    """The count found in a slice is checked against the inertia count."""
    import fem.eigensolver as es

    real = es._solve_slice

    def lossy(*args, **kwargs):
        lam, rows, stats = real(*args, **kwargs)
        return lam[1:], rows[1:], stats  # the solver "misses" one eigenpair

    monkeypatch.setattr(es, "_solve_slice", lossy)
    K, M = pinned_beam(60)
    with pytest.raises(es.EigenSolveError, match="inertia count"):
        solve_gep(K, M, MPI.COMM_SELF, n_modes=20)
