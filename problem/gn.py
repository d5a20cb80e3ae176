"""Gauss-Newton identification of a catenary: all data (force records, contact height,
surveys) in one weighted least-squares objective with a Gaussian prior, and its posterior.

:func:`build_gn` turns an :class:`~problem.spec.IdentificationSpec` (algorithm ``GN``) into the
:class:`inverse.gauss_newton.GNProblem`, the forward factory (which also returns the survey
values of the static state) and the truth when the records are synthetic; :func:`run_gn` runs
:func:`inverse.gauss_newton.identify_gn` and writes ``identify.nc`` (estimate, posterior std
and covariance, identifiability, weakest directions, chi2/nu per block, at-bound flags).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fem.signal import lowpass
from fem.time_grid import time_grid
from inverse.errors import UserError
from inverse.gauss_newton import GNConfig, GNProblem, identify_gn
from inverse.gn_dataset import gn_dataset
from inverse.gn_parameters import GNParameters
from inverse.io import write_dataset_atomic
from inverse.mpi_evaluator import ForwardFactory
from inverse.record_observation import RecordObservation
from inverse.reference import load_reference
from inverse.residuals import ObservationSet
from inverse.store import run_key
from inverse.survey import SurveyObservation, read_survey
from problem.forward import sample_grid
from problem.identification import identification_layout, true_theta_of
from problem.setup import shared_setup
from problem.spec import IdentificationSpec

__all__ = ["FE_GN_DEFAULTS", "GNSetup", "build_gn", "record_noise_std", "run_gn"]

DEFAULT_FORCE_STD_N = 1.0  # N, raw noise std of a record that does not say

# [gn] defaults of the finite-element forward (docs/gauss-newton.md, "On the FE model"), under
# the user's [gn] table: full-run Jacobian columns (restarts 5-30 m before a dropper are 10-200 %
# off there), frequency continuation 2 -> 5 -> 10 Hz before the 20 Hz fit, and short descents
# from the mirror image and the best swap candidates while chi2 per data point stays above 3,
# up to 6 swap rounds (the right basin from the design with a sparse survey); at the end, moves
# along the 4 weakest posterior directions checked by full runs (the descent stops short there:
# the forward is not smooth below the 0.2 mm finite-difference step).
FE_GN_DEFAULTS = {
    "restart_margin": None,
    "cutoffs": [2.0, 5.0, 10.0],
    "multistart_starts": 3,
    "max_iterations": 15,
    "max_swap_rounds": 6,
    "polish_directions": 4,
    "polish_rounds": 3,
}


@dataclass
class GNSetup:
    """A Gauss-Newton identification ready to run (rank 0)."""

    spec: IdentificationSpec
    problem: GNProblem
    layout: object  # inverse.layout.ParameterLayout
    forward_factory: ForwardFactory
    truth: np.ndarray | None
    key: str


def record_noise_std(path: str, given: float | None) -> float:
    """Raw noise std (N): ``given``, else the record's ``noise_std_N`` if > 0, else 1 N."""
    if given is not None:
        if not given > 0:
            raise UserError(f"--force-std: must be > 0 N, got {given}")
        return float(given)
    if str(path).endswith(".nc"):
        import xarray as xr

        try:
            with xr.open_dataset(path) as ds:
                v = float(ds.attrs.get("noise_std_N", 0.0))
        except (OSError, ValueError):
            v = 0.0
        if v > 0:
            return v
    return DEFAULT_FORCE_STD_N


def _contact_height(path: str, grid: np.ndarray):
    """The record's ``contact_height`` trace on the grid (m) and its std, or (None, None)."""
    if not str(path).endswith(".nc"):
        return None, None
    import xarray as xr

    with xr.open_dataset(path) as ds:
        if "contact_height" not in ds:
            return None, None
        da = ds["contact_height"]
        if "std" not in da.attrs:
            raise UserError(f"{path}: contact_height: needs a 'std' attribute (m)")
        x = ds[da.dims[0]].values if da.dims[0] == "x" else ds["x"].values
        return np.interp(grid, x, da.values), float(da.attrs["std"])


def build_gn(
    spec: IdentificationSpec | dict,
    *,
    force_std: float | None = None,
    survey_std: float | None = None,
    estimate_nuisances: tuple[str, ...] = ("offset", "shift", "stretch"),
) -> GNSetup:
    """The GN problem of ``spec``: every force record (with its nuisances) and every survey."""
    spec = IdentificationSpec.from_dict(spec)
    setup = shared_setup(spec.forward)
    case = setup.case
    sim = case.simulation
    layout = identification_layout(case, "A4", spec.spans)  # droppers of the sector
    grid = sample_grid(setup)
    a0, a1 = sim.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    filt = functools.partial(lowpass, cutoff_hz=sim.filter_cutoff_hz)
    observations = []
    truth = None
    for rec in spec.records:
        ref = load_reference(
            rec.path, grid, sector, sim.speed_kmh, speed_kmh=rec.speed_kmh,
            x_at_t0=time_grid(case).x_start,
        )  # fmt: skip
        ch, ch_std = _contact_height(rec.path, grid)
        observations.append(
            RecordObservation(
                Path(rec.path).name,
                grid,
                ref.x,
                ref.force,
                sector,
                ref.speed,
                sim.time_step,
                record_noise_std(rec.path, rec.std if rec.std is not None else force_std),
                filt,
                cutoff_hz=sim.filter_cutoff_hz,
                contact_height=ch,
                contact_height_std=ch_std,
                estimate=estimate_nuisances,
            )  # fmt: skip
        )
        if truth is None:
            truth = true_theta_of(rec.path, layout)
    points = []
    x_range = (float(case.mast_x[0]), float(case.mast_x[-1]))
    for obs in spec.observations:
        if obs.kind != "survey":
            continue
        std = obs.std if obs.std is not None else survey_std
        sv = read_survey(obs.path, default_std=std, x_range=x_range)
        points += sv.points()
        observations.append(SurveyObservation(sv))
    if not observations:
        raise UserError("identify GN: needs a force record (--reference) or a survey (--survey)")
    if sum(isinstance(o, SurveyObservation) for o in observations) > 1:
        raise UserError("identify GN: give one survey file (merge several into one)")
    factory = ForwardFactory(
        "problem.forward:make_forward",
        {"spec": spec.forward.to_dict(), "names": list(layout.names), "survey_points": points},
    )
    problem = GNProblem(GNParameters.from_layout(layout), ObservationSet(observations))
    key = run_key(
        case=setup.fingerprint, spec=spec.to_dict(), force_std=force_std, survey_std=survey_std,
        nuisances=list(estimate_nuisances),
    )  # fmt: skip
    return GNSetup(spec, problem, layout, factory, truth, key)


def run_gn(gn: GNSetup, evaluator, config: dict | None, out: str):
    """Run Gauss-Newton and write ``out``; returns the :class:`inverse.gauss_newton.GNResult`."""
    cfg = GNConfig.from_dict({**FE_GN_DEFAULTS, **(config or {}).get("gn", {})})
    out = Path(out)
    journal_dir = out.with_name(f"{out.stem}.gn-journal")
    key = run_key(base=gn.key, config=cfg.to_dict())
    result = identify_gn(gn.problem, evaluator, config=cfg, journal_dir=journal_dir, key=key)
    from inverse.identify import software_version

    ds = gn_dataset(result, gn.problem, truth=gn.truth)
    ds.attrs.update(
        Conventions="CF-1.8", catenary_kind="identify-gn", algorithm="GN",
        case=gn.layout.case_name, software_version=software_version(), run_key=key,
        config=str(cfg.to_dict()), spec=gn.spec.to_json(),
    )  # fmt: skip
    write_dataset_atomic(ds, out)
    return result
