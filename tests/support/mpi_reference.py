"""fe_reference's record made on the ranks of an ``mpirun``: the shared fixtures live in one
process, so an MPI test makes its own copy in a folder that rank 0 creates."""

from __future__ import annotations

from tests.conftest import FE_F_MAX_HZ


def seed3_record_on_ranks(comm, tmp_path_factory, prefix: str) -> tuple[str, str]:
    """(basis cache, reference.nc) of the ca220-small record with span 3's droppers drawn with
    seed 3 (fe_reference's), synthesised collectively; every rank gets the same paths."""
    from catenary.cli import main

    base = comm.bcast(str(tmp_path_factory.mktemp(prefix)) if comm.rank == 0 else None)
    cache, ref = f"{base}/cache", f"{base}/ref.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3"]
    argv += ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", cache, "--out", ref]
    assert main(argv) == 0  # collective; rank 0 writes
    comm.barrier()
    return cache, ref
