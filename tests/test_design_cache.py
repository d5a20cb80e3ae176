"""The form-found design cached on disk (ca220-small): equal to form-finding, damage found.

Runs serially and under ``mpirun -n 2`` (rank 0 reads and checks the file, every rank uses
its decision).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from mpi4py import MPI

from fem import static as st
from fem.design_cache import design_path, save_design
from fem.model import discretize

pytestmark = pytest.mark.mpi


@pytest.fixture()
def shared_dir(tmp_path):
    """A folder that every rank sees (rank 0's tmp_path)."""
    return MPI.COMM_WORLD.bcast(str(tmp_path) if MPI.COMM_WORLD.Get_rank() == 0 else None)


def _assert_same(a: st.Design, b: st.Design) -> None:
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.dropper_length, b.dropper_length)
    np.testing.assert_array_equal(a.hinge_offset, b.hinge_offset)
    assert a.report == b.report and a.provenance == b.provenance


def test_cached_design_equals_form_finding(small, shared_dir):
    model, serial = small
    comm = MPI.COMM_WORLD
    path = design_path(shared_dir, model)
    first = st.form_find(model, comm, cache_dir=shared_dir)  # computes and writes
    assert path.exists()
    again = st.form_find(model, comm, cache_dir=shared_dir)  # reads
    _assert_same(again, first)
    if comm.Get_size() == 1:
        _assert_same(first, serial)  # the cache changes nothing
    else:  # another rank count rounds differently; the ranks still agree bit for bit
        np.testing.assert_allclose(first.u, serial.u, atol=1e-9)
        assert comm.allgather(first.u.tobytes()) == [first.u.tobytes()] * comm.Get_size()
    assert float(np.ptp(first.dropper_length)) > 0.1  # m: a real design, not zeros
    # another discretisation is another file
    assert design_path(shared_dir, discretize(model.case, 2.0)) != path


@pytest.mark.parametrize("damage", ["truncate", "flip", "stale", "other_model"])
def test_damaged_design_file_is_detected_and_rebuilt(small, shared_dir, damage):
    model, _ = small
    comm = MPI.COMM_WORLD
    good = st.form_find(model, comm, cache_dir=shared_dir)
    path = design_path(shared_dir, model)
    if comm.Get_rank() == 0:  # in place, while the other ranks run
        data = path.read_bytes()
        if damage == "truncate":
            path.write_bytes(data[: len(data) // 2])
        elif damage == "flip":  # a byte of u (the zip is stored, not compressed)
            i = data.index(b"u.npy") + 2048
            path.write_bytes(data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1 :])
        elif damage == "stale":  # valid file and checksum, not a design of this code
            u = good.u.copy()
            u[len(u) // 2] += 1e-4
            save_design(path, model, dataclasses.replace(good, u=u))
        else:  # the design of another model under this name
            other = discretize(model.case, 2.0)
            save_design(path, other, st.form_find(other, MPI.COMM_SELF))
        with pytest.raises(ValueError, match=str(path)):
            st.load_cached_design(path, model)
    comm.Barrier()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = st.form_find(model, comm, cache_dir=shared_dir)
    if comm.Get_rank() == 0:
        assert any("form-finding again" in str(w.message) for w in caught)
    # recomputed: bit for bit serially; MUMPS on 2 ranks rounds differently run to run (5e-14)
    np.testing.assert_allclose(again.u, good.u, rtol=0, atol=0 if comm.Get_size() == 1 else 1e-9)
    _assert_same(st.load_cached_design(path, model), again)  # and replaced by a valid file
