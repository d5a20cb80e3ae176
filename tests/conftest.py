"""Shared fixtures: built-in cases, models and designs (cached per session), MPI communicator."""

from __future__ import annotations

import functools
import os
import sys

import pytest

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
# the ephemeral server (flow tests, also in mpirun children) may start slowly on a loaded machine
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")

# a cheap identification config for the toy forward (flow and MPI tests)
FAST_TOY_CONFIG = {
    "bo": {
        "n_calls": 8,
        "batch_size": 4,
        "n_initial_points": 4,
        "n_points": 200,
        "gp_restarts": 0,
        "acq_func": "EI",
    },
    "schedule": {"max_inner": 1},
}


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Under ``mpirun -n 2``, a failing MPI test aborts the job: its other rank waits in a
    collective or in the evaluator's loop and would hang until the pytest timeout."""
    outcome = yield
    report = outcome.get_result()
    if report.failed and item.get_closest_marker("mpi") is not None:
        from mpi4py import MPI

        world = MPI.COMM_WORLD
        if world.Get_size() > 1:
            sys.stderr.write(
                f"\nrank {world.Get_rank()}: {item.nodeid} failed ({report.when}), aborting "
                f"the MPI job\n{report.longreprtext}\n"
            )
            sys.stderr.flush()
            world.Abort(1)


@pytest.fixture(scope="session")
def comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


@functools.cache
def small_model(element_size: float | None = None):
    """The ca220-small case discretised (default element size) and form-found on COMM_SELF."""
    from mpi4py import MPI

    from fem.case import load_case
    from fem.model import discretize
    from fem.static import form_find

    case = load_case("ca220-small")
    model = discretize(case, element_size)
    return model, form_find(model, MPI.COMM_SELF)


@pytest.fixture(scope="session")
def small():
    return small_model()


# a small finite-element identification: ca220-small, span 3's 16 droppers, modes below 20 Hz
FE_F_MAX_HZ = 20.0
FE_TINY_CONFIG = {
    "seed": 0,
    "bo": {
        "n_calls": 4,
        "batch_size": 2,
        "n_initial_points": 2,
        "n_points": 200,
        "gp_restarts": 0,
        "acq_func": "EI",
    },
    "schedule": {"max_inner": 1},
}


@pytest.fixture(scope="session")
def fe_reference(tmp_path_factory):
    """(folder, basis cache, reference.nc) of a seeded as-built ca220-small (span 3 droppers)."""
    from catenary.cli import main

    d = tmp_path_factory.mktemp("fe-reference")
    cache = d / "cache"
    ref = d / "reference.nc"
    argv = ["synth", "ca220-small", "--seed", "3", "--dropper-spans", "3:3"]
    argv += ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache), "--out", str(ref)]
    assert main(argv) == 0
    return d, cache, ref


def fe_spec(cache, ref, algorithm: str = "A4", spans=(3, 3)) -> dict:
    """The IdentificationSpec dict of the small FE identification on ``ref``."""
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    fwd = ForwardSpec("ca220-small", f_max=FE_F_MAX_HZ, cache_dir=str(cache))
    return IdentificationSpec(fwd, (Observation("force", str(ref)),), algorithm, spans).to_dict()
