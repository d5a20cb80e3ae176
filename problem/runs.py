"""Runs of one geometry, as files: a simulation (``run.nc``) and a synthetic reference.

One implementation for the CLI and the flows, so every run file has the same variables and
attributes (``catenary_kind = "run"``, ``case``, ``speed_kmh``, ...) and opens with
``catenary plot``.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from common.errors import UserError
from common.version import software_version
from fem.case import case_values
from fem.dynamics import simulate
from fem.run_settings import RunSettings
from fem.signal import lowpass
from fem.speed_profile import SpeedProfile
from problem.parameters import DROPPER_DRAWS, as_built_reference
from problem.record_header import geometry_fingerprint
from problem.setup import ForwardSetup

__all__ = [
    "parse_range",
    "simulate_geometry",
    "synthesise",
    "synthetic_survey",
    "add_contact_height",
]


def parse_range(text: str | None, option: str = "--spans") -> tuple[int, int] | None:
    """``"8:18"`` -> (8, 18); None stays None; anything else is a UserError naming ``option``."""
    if text is None:
        return None
    try:
        a, b = (int(v) for v in str(text).split(":"))
    except ValueError:
        raise UserError(f"{option}: expected FIRST:LAST (e.g. 8:18), got {text!r}") from None
    if a > b:
        raise UserError(f"{option}: FIRST must be <= LAST, got {text!r}")
    return a, b


def _label(ds: xr.Dataset, setup: ForwardSetup, **attrs) -> xr.Dataset:
    if "contact_force_filtered" in ds:  # the filter, as a record states it (inverse.reference)
        ds.contact_force_filtered.attrs.update(
            lowpass_hz=float(setup.case.simulation.filter_cutoff_hz),
            lowpass_kind="butterworth-zero-phase",
            lowpass_order=4,
        )
    ds.attrs.update(
        catenary_kind="run",
        case=setup.case.name,
        case_values=json.dumps(case_values(setup.case), sort_keys=True),
        speed_kmh=float(ds.attrs.get("speed_kmh", setup.case.simulation.speed_kmh)),
        software_version=software_version(),
        Conventions="CF-1.8",
        **attrs,
    )
    return ds


def simulate_geometry(
    setup: ForwardSetup,
    theta_full: np.ndarray,
    comm,
    *,
    speed_kmh: float | None = None,
    speed_profile: SpeedProfile | None = None,
) -> xr.Dataset | None:
    """Static solve (collective on ``comm``) and dynamics (rank 0) of a full-layout geometry
    vector (m), at ``speed_kmh`` or along ``speed_profile`` (``speed_kmh`` then nominal).
    Returns the run dataset on rank 0, None on the other ranks."""
    static = setup.static_state(theta_full, comm)
    if comm.Get_rank() != 0:
        return None
    settings = RunSettings(speed_kmh=speed_kmh, speed_profile=speed_profile, n_modes=setup.n_modes)
    ds = simulate(setup.model, static, setup.basis, settings, basis_static=setup.nominal)
    if speed_kmh is not None:
        ds.attrs["speed_kmh"] = float(speed_kmh)
    return _label(ds, setup)


def _keep(text: str, option: str, everything: str, nothing: str | None = None):
    """'all' -> None (keep all), 'none' -> (1, 0) (keep none), 'A:B' -> (A, B)."""
    if text in (everything, "all"):
        return None
    if nothing is not None and text == nothing:
        return (1, 0)
    return parse_range(text, option)


def synthesise(
    setup: ForwardSetup,
    comm,
    *,
    seed: int,
    noise_std: float = 0.0,
    dropper_spans: str = "identified",
    bracket_masts: str = "all",
    dropper_draw: str = "independent",
    speed_kmh: float | None = None,
    speed_profile: SpeedProfile | None = None,
) -> xr.Dataset | None:
    """The as-built reference run: Table 3 brackets + seeded dropper deviations (+ noise).

    Returns the run dataset on rank 0 of ``comm``, None on the other ranks.

    seed : seed of the dropper draw (>= 0); the noise uses ``seed + 1_000_003``.
    noise_std : std of Gaussian noise added to the raw force before filtering (N, >= 0).
    dropper_spans : 'identified', 'all' or 'FIRST:LAST' spans with dropper deviations.
    bracket_masts : 'all' (Table 3 as printed), 'none' or 'FIRST:LAST' masts that keep their
        Table 3 deviations (a reduced sector without unidentified deviations elsewhere).
    dropper_draw : 'independent' (one draw per dropper) or 'paired' (one per position, both
        wires alike); see :func:`problem.parameters.as_built_reference`.
    speed_kmh : km/h of the run (default: the case's). The record carries
        ``geometry_fingerprint`` (:func:`geometry_fingerprint` of its truth).
    speed_profile : v(x) that drives the run (``speed_kmh`` is then its nominal speed); the
        record carries it as its ``time`` and ``x`` and a ``speed`` variable (m/s per sample).
    """
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise UserError(f"--seed: must be an integer >= 0, got {seed!r}")
    if not noise_std >= 0:
        raise UserError(f"--noise-std: must be >= 0 N, got {noise_std}")
    if dropper_draw not in DROPPER_DRAWS:
        raise UserError(f"--dropper-draw: must be one of {DROPPER_DRAWS}, got {dropper_draw!r}")
    case = setup.case
    if dropper_spans == "identified":
        spans = case.identified_spans
    else:
        spans = _keep(dropper_spans, "--dropper-spans", "all")
    masts = _keep(bracket_masts, "--bracket-masts", "all", "none")
    theta = as_built_reference(case, int(seed), dropper_spans="all", dropper_draw=dropper_draw)
    # keep the deviations of the chosen spans (droppers) and masts (brackets) only
    for i, p in enumerate(setup.layout_full.parameters):
        keep, at = (spans, p.span) if p.kind == "L_d" else (masts, p.mast)
        if keep is not None and not keep[0] <= at <= keep[1]:
            theta[i] = 0.0
    ds = simulate_geometry(setup, theta, comm, speed_kmh=speed_kmh, speed_profile=speed_profile)
    if ds is None:
        return None
    if noise_std > 0:
        rng = np.random.default_rng(int(seed) + 1_000_003)
        raw = ds.contact_force.values + rng.normal(0.0, noise_std, ds.sizes["time"])
        ds["contact_force"] = ("time", raw, ds.contact_force.attrs)
        dt = float(ds.attrs["time_step_s"])
        ff = lowpass(raw, dt, case.simulation.filter_cutoff_hz)
        ds["contact_force_filtered"] = ("time", ff, ds.contact_force_filtered.attrs)
    ds = ds.assign_coords(parameter=("parameter", np.array(setup.layout_full.names)))
    ds["true_parameters"] = xr.DataArray(
        theta, dims="parameter", attrs={"units": "m", "long_name": "true geometry deviations"}
    )
    ds.attrs.update(
        reference_seed=int(seed),
        dropper_draw=dropper_draw,
        dropper_spans=str(dropper_spans),
        bracket_masts=str(bracket_masts),
        noise_std_N=float(noise_std),
        geometry_fingerprint=geometry_fingerprint(case.name, setup.layout_full.names, theta),
        title=f"synthetic as-built reference of case {case.name}",
    )
    return ds


def synthetic_survey(
    setup: ForwardSetup, theta_full: np.ndarray, plan: str, std: float, seed: int, source: str,
    *, noise: bool = True,
):  # fmt: skip
    """The survey of the geometry ``theta_full`` at the points of ``plan`` (``droppers``,
    ``masts``, ``masts+midspan``, ``every:DX``) over the analysis sector, with seeded Gaussian
    noise of ``std`` (m; the noise uses ``seed + 2_000_003``; ``noise=False``: exact values,
    ``std`` only as the weight). Returns an :class:`inverse.survey.Survey`."""
    from mpi4py import MPI

    from inverse.survey import noisy_survey, survey_plan
    from problem.surveys import survey_values

    case = setup.case
    a0, a1 = case.simulation.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    dropper_x = [p.x for p in setup.layout_full.parameters if p.kind == "L_d"]
    points = survey_plan(plan, case.mast_x[a0 - 1 : a1], dropper_x, sector)
    if not points:
        raise UserError(f"--survey: {plan!r} gives no point in the sector {sector} m")
    state = setup.static_state(theta_full, MPI.COMM_SELF)
    values = survey_values(setup.model, state, points)
    sv = noisy_survey(source, points, values, std, int(seed) + 2_000_003)
    if not noise:  # the exact values; std stays as the weight
        sv = type(sv)(sv.source, sv.x, sv.wire, sv.quantity, values, sv.std)
    return sv


def add_contact_height(ds: xr.Dataset, std: float, seed: int) -> xr.Dataset:
    """Add ``contact_height`` (m, on ``time``/``x``): the height of the contact wire under the
    pantograph (the lower one, which the head touches) as a measuring pantograph records it,
    with seeded Gaussian noise of ``std`` (m; stored as its ``std`` attribute)."""
    if not std > 0:
        raise UserError(f"--contact-height-std: must be > 0 m, got {std}")
    z = np.min(ds.wire_height_at_contact.values, axis=1)
    z = z + np.random.default_rng(int(seed) + 3_000_017).normal(0.0, std, z.size)
    ds["contact_height"] = (
        "time", z, {"units": "m", "std": float(std),
                    "long_name": "contact wire height under the pantograph (measured)"},
    )  # fmt: skip
    return ds
