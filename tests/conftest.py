"""Shared fixtures: built-in cases, models and designs (cached per session), MPI communicator."""

from __future__ import annotations

import functools
import os
import sys

import pytest

from tests.support.shared_dirs import built_once, shared_dir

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


def pytest_collection_modifyitems(config, items):
    """Groups for ``pytest -n 2 --dist loadgroup``: every test of a module that uses the Slurm
    cluster runs on one worker (one node, its jobs would queue behind each other), and so does
    every test of a module with a module-scoped fixture (built once, not once per worker).
    Under xdist the tests are reordered (the Makefile turns off xdist's own reordering by group
    size, ``--no-loadscope-reorder``, so that this order holds): the Slurm group, then the
    groups with a slow test and the slow tests, then the rest, so that the long units start
    first and the short ones fill both workers at the end."""
    slurm = {it.module.__name__ for it in items if it.get_closest_marker("cluster") is not None}
    for it in items:
        if it.get_closest_marker("xdist_group") is not None:
            continue
        module = it.module.__name__
        if module in slurm:
            it.add_marker(pytest.mark.xdist_group("slurm"))
            continue
        defs = getattr(it, "_fixtureinfo", None)
        scopes = {d.scope for ds in (defs.name2fixturedefs.values() if defs else ()) for d in ds}
        if "module" in scopes:
            it.add_marker(pytest.mark.xdist_group(module))
    if os.environ.get("PYTEST_XDIST_WORKER"):

        def group(it):
            m = it.get_closest_marker("xdist_group")
            return None if m is None else (m.args[0] if m.args else m.kwargs.get("name"))

        slow = {group(it) for it in items if it.get_closest_marker("slow") is not None}

        def rank(it):
            g = group(it)
            if g == "slurm":
                return 0
            slow_test = it.get_closest_marker("slow") is not None
            return 1 if slow_test or (g is not None and g in slow) else 2

        items.sort(key=rank)  # stable: a group's tests stay in their order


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


@pytest.fixture(scope="session")
def dense(tmp_path_factory):
    """ca220-small on a 2 m mesh with its complete modal basis (tests/support/dense_small.py);
    the dense eigenpairs are solved once per run and read by every process."""
    from tests.support.dense_small import dense_small

    return dense_small(built_once(tmp_path_factory, "dense-small", dense_small))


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
def basis_cache(tmp_path_factory):
    """A modal-basis cache folder shared by the FE tests of a run (and its xdist workers); bases
    are content-addressed and written atomically. Tests of the cache itself use their own."""
    return shared_dir(tmp_path_factory, "basis-cache")


def _synth_fe_reference(d, cache, seed: int = 3) -> None:
    from catenary.cli import main

    argv = ["synth", "ca220-small", "--seed", str(seed), "--dropper-spans", "3:3"]
    argv += ["--f-max", str(FE_F_MAX_HZ), "--cache-dir", str(cache)]
    argv += ["--out", str(d / "reference.nc")]
    assert main(argv) == 0


@pytest.fixture(scope="session")
def fe_reference(tmp_path_factory, basis_cache):
    """(folder, basis cache, reference.nc) of a seeded as-built ca220-small (span 3 droppers).
    One per process (xdist worker, MPI rank), not shared: a test compares it bit for bit with a
    synth in the same process, and a record synthesised in another process may differ in the
    last bits (4.4e-10 N measured between a first run and a later one). Under mpirun each rank
    keeps its own basis cache too."""
    from mpi4py import MPI

    d = tmp_path_factory.mktemp("fe-reference")
    cache = d / "cache" if MPI.COMM_WORLD.Get_size() > 1 else basis_cache
    _synth_fe_reference(d, cache)
    return d, cache, d / "reference.nc"


@pytest.fixture(scope="session")
def fe_tiny_direct(tmp_path_factory, fe_reference):
    """(result, identify.nc) of the direct serial A4 identification of ``fe_reference``
    (``FE_TINY_CONFIG``, 9 evaluations), run once per process, the process of its record: the
    run that the flow, two-rank, deployment and Slurm runs of that budget are compared with."""
    from inverse.evaluator import SerialEvaluator
    from problem.identification import build_problem, identify_problem

    _, cache, ref = fe_reference
    problem = build_problem(fe_spec(cache, ref))
    out = tmp_path_factory.mktemp("fe-tiny-direct") / "direct.nc"
    ev = SerialEvaluator(problem.forward_factory.build())
    return identify_problem(problem, ev, FE_TINY_CONFIG, str(out), max_evaluations=9), out


@pytest.fixture(scope="session")
def second_reference(tmp_path_factory, basis_cache):
    """reference.nc of a second as-built ca220-small (seed 4, span 3 droppers), in the cache of
    ``fe_reference``: synthesised once per run. Serial runs only (not under mpirun)."""
    d = built_once(tmp_path_factory, "fe-reference-seed4",
                   lambda d: _synth_fe_reference(d, basis_cache, seed=4))  # fmt: skip
    return d / "reference.nc"


@pytest.fixture(scope="session")
def two_a4_line(tmp_path_factory, basis_cache, fe_reference, second_reference):
    """(manifest, forward options, line.nc of ``catenary line``) of the two-section line of
    tests/support/line_fe.py on the records of seeds 3 and 4, built once per run: the line tests
    run it their own way and compare with this direct run. Every process reads the same record
    files (those of the process that built it)."""
    from catenary.cli import main
    from tests.support.line_fe import two_a4_sections

    opts = {"f_max": FE_F_MAX_HZ, "cache_dir": str(basis_cache)}

    def build(d):
        manifest = two_a4_sections(fe_reference[2], second_reference, d)
        argv = ["line", str(manifest), "--out", str(d / "direct.nc"), "--f-max", str(FE_F_MAX_HZ)]
        assert main([*argv, "--cache-dir", str(basis_cache)]) == 0

    d = built_once(tmp_path_factory, "two-a4-line", build)
    return d / "line.toml", opts, d / "direct.nc"


def fe_spec(cache, ref, algorithm: str = "A4", spans=(3, 3)) -> dict:
    """The IdentificationSpec dict of the small FE identification on ``ref``."""
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    fwd = ForwardSpec("ca220-small", f_max=FE_F_MAX_HZ, cache_dir=str(cache))
    return IdentificationSpec(fwd, (Observation("force", str(ref)),), algorithm, spans).to_dict()
