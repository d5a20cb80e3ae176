"""``mpirun -n 2 catenary identify ... --algorithm GN --mpi`` on the finite-element model equals
the serial run (ca220-small, span 3's 16 droppers, force + survey at every dropper, 2 iterations),
and the Jacobian columns of an iteration go out as one batch shared by the ranks.

Run it with ``mpirun -n 2 python -m pytest -m mpi -p no:cacheprovider
tests/test_identify_gn_fe_mpi.py``; on one rank the "MPI" run is serial and the test still holds.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from mpi4py import MPI

from catenary.cli import build_parser, main
from catenary.commands.identify import identification_spec, identify_config, run_identify
from tests.conftest import FE_F_MAX_HZ

pytestmark = [pytest.mark.mpi, pytest.mark.slow]


def test_gn_on_two_ranks_equals_serial(tmp_path_factory, request):
    comm = MPI.COMM_WORLD
    base = comm.bcast(str(tmp_path_factory.mktemp("gn-mpi")) if comm.rank == 0 else None)
    # one process: the run's shared basis cache; under mpirun each rank's base folder differs
    cache = str(request.getfixturevalue("basis_cache")) if comm.size == 1 else f"{base}/cache"
    common = ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", cache]
    ref = f"{base}/ref.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3", "--noise-std", "2"]
    argv += ["--survey", "droppers", "--survey-std", "1e-3", "--out", ref, *common]
    assert main(argv) == 0  # collective; rank 0 writes
    cfg = f"{base}/gn.toml"
    if comm.rank == 0:
        with open(cfg, "w") as f:
            f.write(
                "[gn]\ncolumn_margin = 60.0\nmax_iterations = 2\n"
                "cutoffs = []\nmultistart_starts = 0\npolish_directions = 0\n"  # FE stages off
            )
    comm.barrier()
    argv = ["identify", "ca220-small", "--reference", ref, "--survey", f"{base}/ref.survey.csv"]
    argv += ["--algorithm", "GN", "--spans", "3:3", "--config", cfg, *common]
    assert main([*argv, "--mpi", "--out", f"{base}/mpi.nc"]) == 0
    comm.barrier()
    if comm.rank != 0:
        return
    args = build_parser().parse_args([*argv, "--out", f"{base}/serial.nc"])
    run_identify(identification_spec(args), identify_config(args), args.out, MPI.COMM_SELF)
    par = xr.load_dataset(f"{base}/mpi.nc")
    ser = xr.load_dataset(f"{base}/serial.nc")
    for name in ("estimate", "posterior_std", "posterior_covariance", "nuisance_estimate",
                 "chi2", "identifiability"):  # fmt: skip
        a, b = par[name].values, ser[name].values
        scale = max(float(np.max(np.abs(b))), 1e-300)
        assert np.max(np.abs(a - b)) <= 1e-9 * scale, name
    assert int(par.n_simulations) == int(ser.n_simulations)
    # the 16 Jacobian columns of an iteration: one batch, shared by the ranks
    assert int(par.attrs["largest_batch"]) >= 16
    per_rank = np.atleast_1d(par.attrs["evaluations_per_rank"])
    assert per_rank.size == comm.size
    if comm.size > 1:
        assert np.all(per_rank >= int(par.attrs["largest_batch"]) // comm.size)
