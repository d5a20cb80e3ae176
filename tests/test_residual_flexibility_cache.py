"""The residual flexibility cached on disk beside the basis (ca220-small, 60 modes)."""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from fem import modal_basis as mb
from fem import modal_system as msys
from fem.static import solve_static

N_MODES = 60


@pytest.fixture()
def cached(small, tmp_path):
    model, design = small
    static = solve_static(model, design, None, MPI.COMM_SELF)
    basis = mb.compute_modal_basis(
        model, static, MPI.COMM_SELF, n_modes=N_MODES, cache_dir=tmp_path
    )
    msys._RF_CACHE.clear()
    return model, static, basis, tmp_path


def _rf_files(folder):
    return sorted(p for p in folder.iterdir() if ".rf-" in p.name)


def _assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        for name in x.__dataclass_fields__:
            u, v = getattr(x, name), getattr(y, name)
            if isinstance(u, np.ndarray):
                np.testing.assert_array_equal(u, v, err_msg=name)
            else:
                assert u == v, name


def test_cached_equals_recomputed(cached):
    model, static, basis, folder = cached
    assert _rf_files(folder) == []
    first = msys.contact_residual_flexibility(model, static, basis, 40)
    (path,) = _rf_files(folder)
    msys._RF_CACHE.clear()  # a new process: only the disk cache is left
    loaded = msys.contact_residual_flexibility(model, static, basis, 40)
    recomputed = msys._compute_residual_flexibility(model, static, basis, 40, 5.0)
    _assert_same(loaded, recomputed)
    _assert_same(first, recomputed)
    assert np.abs(loaded[0].block).max() > 1e-7  # m/N: not trivially zero
    # another mode count or band is another file, not a misread
    msys.contact_residual_flexibility(model, static, basis, 30)
    msys.contact_residual_flexibility(model, static, basis, 40, band=3.0)
    assert len(_rf_files(folder)) == 3 and path in _rf_files(folder)


@pytest.mark.parametrize("damage", ["truncate", "flip", "stale"])
def test_damaged_file_is_detected_and_rebuilt(cached, damage):
    model, static, basis, folder = cached
    good = msys.contact_residual_flexibility(model, static, basis, 40)
    (path,) = _rf_files(folder)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":  # a byte inside the block array (zip stored, not compressed)
        i = data.index(b"rf_block.npy") + 4096
        path.write_bytes(data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1 :])
    else:  # another mode count's file under this name
        msys.contact_residual_flexibility(model, static, basis, 30)
        other = next(p for p in _rf_files(folder) if p != path)
        other.replace(path)
    key = msys.residual_flexibility_key(model, static, basis, 40, 5.0)
    with pytest.raises(ValueError):
        from fem.residual_flexibility import load_residual_flexibility

        load_residual_flexibility(path, key)
    msys._RF_CACHE.clear()
    with pytest.warns(UserWarning, match="recomputing"):
        again = msys.contact_residual_flexibility(model, static, basis, 40)
    _assert_same(again, good)
    msys._RF_CACHE.clear()
    _assert_same(msys.contact_residual_flexibility(model, static, basis, 40), good)  # rewritten
