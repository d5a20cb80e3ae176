"""Modal basis of ca220-small: SLEPc vs scipy, row access, and the netCDF cache."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse.linalg as spla
from mpi4py import MPI

from common.errors import UserError
from fem import modal_basis as mb
from fem.assembly import linearised_operators
from fem.static import solve_static, zero_deviations

N_MODES = 60


@pytest.fixture(scope="module")
def nominal(small):
    model, design = small
    return model, design, solve_static(model, design, None, MPI.COMM_SELF)


@pytest.fixture()
def shared_dir(tmp_path):
    """A folder that every rank sees (rank 0's tmp_path)."""
    return MPI.COMM_WORLD.bcast(str(tmp_path) if MPI.COMM_WORLD.Get_rank() == 0 else None)


def _ref_hz(K, M, k):
    lam = spla.eigsh(K, k=k, M=M, sigma=-1.0, which="LM", return_eigenvectors=False)
    return np.sort(np.sqrt(lam)) / (2 * np.pi)


@pytest.mark.mpi
def test_frequencies_match_scipy_shift_invert(nominal):
    model, _, static = nominal
    basis = mb.compute_modal_basis(model, static, MPI.COMM_WORLD, n_modes=100)
    K, M = linearised_operators(model, static)
    ref = _ref_hz(K, M, 100)
    assert basis.n_modes == 100
    assert np.all(np.diff(basis.frequency_hz) >= 0)
    assert np.max(np.abs(basis.frequency_hz - ref) / ref) < 1e-8
    assert np.array_equal(basis.dof, model.dynamic_dofs())
    assert basis.shapes.shape == (len(basis.dof), 100)
    # the first catenary modes of a 60 m span system lie around 1 Hz
    assert 0.3 < basis.frequency_hz[0] < 3.0


@pytest.mark.mpi
def test_rows_are_mass_normalised_eigenvectors(nominal):
    """Kept rows equal scipy's M-normalised eigenvectors (up to sign) for isolated modes."""
    model, _, static = nominal
    basis = mb.compute_modal_basis(model, static, MPI.COMM_WORLD, n_modes=N_MODES)
    K, M = linearised_operators(model, static)
    lam, vec = spla.eigsh(K, k=N_MODES, M=M, sigma=-1.0, which="LM")
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    vec /= np.sqrt(np.einsum("ij,ij->j", vec, M @ vec))
    gap = np.minimum(np.diff(lam, prepend=-np.inf)[:-1], np.diff(lam)) / lam[:-1]
    isolated = np.flatnonzero(gap > 1e-3)
    assert len(isolated) >= 5
    for j in isolated:
        ref = vec[basis.dof, j]
        got = basis.shapes[:, j]
        sign = np.sign(ref @ got)
        assert np.max(np.abs(got - sign * ref)) < 1e-6 * np.max(np.abs(ref))


def test_rows_truncated_nbytes(nominal):
    model, _, static = nominal
    basis = mb.compute_modal_basis(model, static, MPI.COMM_SELF, n_modes=20)
    dofs = basis.dof[[5, 0, 17]]
    np.testing.assert_array_equal(basis.rows(dofs), basis.shapes[[5, 0, 17]])
    missing = np.setdiff1d(np.arange(model.n_dof), basis.dof)[:1]
    with pytest.raises(KeyError):
        basis.rows(np.concatenate([dofs, missing]))
    t = basis.truncated(7)
    assert t.n_modes == 7 and t.shapes.shape == (len(basis.dof), 7)
    np.testing.assert_array_equal(t.frequency_hz, basis.frequency_hz[:7])
    assert t.fingerprint != basis.fingerprint
    assert basis.nbytes == basis.shapes.nbytes + basis.dof.nbytes + basis.frequency_hz.nbytes
    assert basis.nbytes >= len(basis.dof) * 20 * 8


@pytest.mark.mpi
def test_cache_second_call_is_a_load(nominal, shared_dir):
    model, _, static = nominal
    comm = MPI.COMM_WORLD
    n0 = mb.solve_count()
    a = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and a.info["source"] == "solve"
    b = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and b.info["source"] == "cache"
    assert b.fingerprint == a.fingerprint
    np.testing.assert_array_equal(a.frequency_hz, b.frequency_hz)
    np.testing.assert_array_equal(a.shapes, b.shapes)
    np.testing.assert_array_equal(a.dof, b.dof)
    assert isinstance(b.shapes, np.memmap) and not b.shapes.flags.writeable
    files = sorted(f for f in os.listdir(shared_dir) if not f.endswith(".verified"))
    # no temporary left behind
    assert files == [f"basis-v2-{a.fingerprint}.nc", f"basis-v2-{a.fingerprint}.shapes.npy"]
    # a different request is a different file
    c = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES - 10, cache_dir=shared_dir)
    assert c.info["source"] == "solve" and c.fingerprint != a.fingerprint


@pytest.mark.mpi
def test_changed_geometry_or_case_invalidates(small, nominal, shared_dir):
    from fem.model import discretize
    from fem.static import form_find

    model, design, static = nominal
    comm = MPI.COMM_WORLD
    a = mb.compute_modal_basis(model, static, comm, n_modes=30, cache_dir=shared_dir)
    dev = zero_deviations(model)
    dev = replace(dev, dropper=dev.dropper + 0.01 * (np.arange(len(dev.dropper)) % 3 == 0))
    moved = solve_static(model, design, dev, MPI.COMM_SELF)
    n0 = mb.solve_count()
    b = mb.compute_modal_basis(model, moved, comm, n_modes=30, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and b.fingerprint != a.fingerprint
    assert not np.allclose(a.frequency_hz, b.frequency_hz, rtol=1e-9, atol=0)
    # a changed case (contact-wire tension +5 %) is another model: fingerprint and modes change
    contact = model.case.contact
    case2 = replace(model.case, contact=replace(contact, tension=1.05 * contact.tension))
    model2 = discretize(case2, model.element_size)
    static2 = solve_static(model2, form_find(model2, MPI.COMM_SELF), None, MPI.COMM_SELF)
    c = mb.compute_modal_basis(model2, static2, comm, n_modes=30, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 2 and c.info["source"] == "solve"
    assert c.fingerprint not in (a.fingerprint, b.fingerprint)


# Also under mpirun -n 2: rank 0 damages the cache files *in place* while the other rank runs;
# the ranks must still take one decision (compute_modal_basis validates collectively).
@pytest.mark.mpi
@pytest.mark.parametrize("damage", ["truncate", "corrupt", "stale", "header", "metadata"])
def test_damaged_file_is_rebuilt(nominal, shared_dir, damage):
    model, _, static = nominal
    comm = MPI.COMM_WORLD
    a = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    freq_a, shapes_a = a.frequency_hz.copy(), np.array(a.shapes)
    del a  # its memory map must not be read once the file is damaged
    comm.Barrier()  # (truncating a file that another process still reads is a SIGBUS there)
    fp = mb.basis_fingerprint(model, static, n_modes=N_MODES)
    meta = mb.cache_path(shared_dir, fp)
    npy = mb.shapes_path(meta)
    if comm.Get_rank() == 0:
        data = npy.read_bytes()
        if damage == "truncate":
            npy.write_bytes(data[: len(data) // 2])
        elif damage == "corrupt":
            # one value of the stored shapes changed in place (valid file, wrong numbers)
            i = len(data) // 2
            npy.write_bytes(data[:i] + bytes([data[i] ^ 0x10]) + data[i + 1 :])
        elif damage == "header":
            npy.write_bytes(data.replace(b"'<f8'", b"'<f4'", 1))
        elif damage == "metadata":
            import netCDF4

            with netCDF4.Dataset(meta, "a") as ds:
                ds["frequency_hz"][3] = ds["frequency_hz"][3] * 1.001
        else:
            other = mb.compute_modal_basis(model, static, MPI.COMM_SELF, n_modes=N_MODES - 1)
            import shutil

            # another basis's files under this basis's names
            o_meta = mb.save_cached_basis(other, os.path.join(shared_dir, "other"))
            shutil.copyfile(o_meta, meta)
            shutil.copyfile(mb.shapes_path(o_meta), npy)
    comm.Barrier()
    with pytest.raises(ValueError):
        mb.load_cached_basis(shared_dir, fp)
    comm.Barrier()
    n0 = mb.solve_count()
    b = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and b.info["source"] == "solve"
    if comm.Get_rank() == 0:
        assert any(w in b.info["cache_status"] for w in ("mismatch", "expected", "stale"))
    np.testing.assert_allclose(b.frequency_hz, freq_a, rtol=1e-10)
    np.testing.assert_allclose(np.abs(b.shapes), np.abs(shapes_a), atol=1e-8)
    c = mb.load_cached_basis(shared_dir, fp, verify="full")  # valid again
    np.testing.assert_array_equal(c.shapes, b.shapes)


@pytest.mark.mpi
def test_ranks_take_one_decision_when_a_rank_cannot_open_the_cache(
    nominal, shared_dir, monkeypatch
):
    """Rank 0 verified the files but another rank cannot open them (damaged in between,
    injected here): every rank rebuilds, none returns a basis while another raises."""
    comm = MPI.COMM_WORLD
    if comm.Get_size() < 2:
        pytest.skip("needs mpirun -n 2")
    model, _, static = nominal
    mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    real = mb.load_cached_basis
    failures = iter([True])  # the first open on rank 1 fails, later ones succeed

    def flaky(*args, **kwargs):
        if next(failures, False):
            raise ValueError("injected: cannot open")
        return real(*args, **kwargs)

    if comm.Get_rank() == 1:
        monkeypatch.setattr(mb, "load_cached_basis", flaky)
    n0 = mb.solve_count()
    b = mb.compute_modal_basis(model, static, comm, n_modes=N_MODES, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and b.info["source"] == "solve"
    assert b.info["cache_status"] == "injected: cannot open"
    assert comm.allgather(b.info["source"]) == ["solve"] * comm.Get_size()


@pytest.mark.mpi
def test_format_1_cache_file_is_an_error_saying_to_rebuild(nominal, shared_dir):
    """A cache file of the old format (no longer read) stops every rank with one line; once
    deleted, the basis is solved and cached in format 2."""
    model, _, static = nominal
    comm = MPI.COMM_WORLD
    a = mb.compute_modal_basis(model, static, MPI.COMM_SELF, n_modes=25)  # no cache
    old = os.path.join(shared_dir, f"modes-{a.fingerprint}.nc")
    if comm.Get_rank() == 0:
        mb.save_basis(a, old)
    comm.Barrier()
    n0 = mb.solve_count()
    with pytest.raises(UserError, match=r"modes-.*\.nc: basis cache of format 1, no longer read: "
                       r"delete it to rebuild$") as err:  # fmt: skip
        mb.compute_modal_basis(model, static, comm, n_modes=25, cache_dir=shared_dir)
    assert "\n" not in str(err.value) and mb.solve_count() == n0
    comm.Barrier()
    if comm.Get_rank() == 0:
        os.remove(old)
    comm.Barrier()
    b = mb.compute_modal_basis(model, static, comm, n_modes=25, cache_dir=shared_dir)
    assert mb.solve_count() == n0 + 1 and b.info["format"] == mb.CACHE_FORMAT
    np.testing.assert_allclose(b.frequency_hz, a.frequency_hz, rtol=1e-8)


def test_float32_rows_cached_beside_the_basis(nominal, tmp_path):
    model, _, static = nominal
    basis = mb.compute_modal_basis(model, static, MPI.COMM_SELF, n_modes=20, cache_dir=tmp_path)
    rows = np.array([0, 3, 17, 40, 41])
    expect = basis.shapes[rows].astype(np.float32)
    a = mb.cached_rows32(basis, rows)
    assert isinstance(a, np.memmap) and a.dtype == np.float32
    np.testing.assert_array_equal(a, expect)
    (path,) = [p for p in tmp_path.iterdir() if p.name.endswith(".npy") and ".rows32-" in p.name]
    data = path.read_bytes()
    i = len(data) - 7  # a byte of the last row
    path.write_bytes(data[:i] + bytes([data[i] ^ 0x40]) + data[i + 1 :])
    b = mb.cached_rows32(basis, rows)  # detected and rewritten
    np.testing.assert_array_equal(b, expect)
    np.testing.assert_array_equal(mb.cached_rows32(basis, rows[:3]), expect[:3])  # other rows
    plain = mb.compute_modal_basis(model, static, MPI.COMM_SELF, n_modes=20)
    assert mb.cached_rows32(plain, rows) is None  # not in a cache: the caller copies
