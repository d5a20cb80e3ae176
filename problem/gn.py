"""Gauss-Newton identification of a catenary: all data (force records, contact height,
surveys) in one weighted least-squares objective with a Gaussian prior, and its posterior.

:func:`build_gn` turns an :class:`~problem.spec.IdentificationSpec` (algorithm ``GN``) into the
:class:`inverse.gn.state.GNProblem`, the forward factory (which also returns the survey
values of the static state) and the truth when the records are synthetic; :func:`run_gn` runs
:func:`inverse.gn.run.identify_gn` and writes ``identify.nc`` (estimate, posterior std
and covariance, identifiability, weakest directions, chi2/nu per block, at-bound flags).

Global parameters (:mod:`problem.calibration`): those of ``spec.calibrate`` are estimated with
the geometry (the optimiser's vector: the geometry, then their relative deviations); with
``bias``, every other global parameter of the case gets its linearised bias of the geometry
(:mod:`problem.global_bias`). ``identify.nc`` keeps the geometry on ``parameter`` and puts the
calibrated values on ``calibrated`` and the bias on ``(parameter, global_parameter)``
(:mod:`problem.global_result`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from fem.signal import lowpass
from fem.time_grid import time_grid
from inverse.gn.config import GN_REVISION, GNConfig
from inverse.gn.dataset import gn_dataset
from inverse.gn.parameters import GNParameters
from inverse.gn.run import StepRunner, identify_gn
from inverse.gn.state import GNProblem
from inverse.io import write_dataset_atomic
from inverse.misfit import chi2_limit_per_nu, misfit_warnings
from inverse.mpi_evaluator import ForwardFactory
from inverse.record_observation import RecordObservation
from inverse.reference import load_reference, read_record
from inverse.replay import COUNT_KINDS
from inverse.residuals import ObservationSet
from inverse.store import run_key
from inverse.survey import SurveyObservation, read_survey
from problem.calibration import (
    GlobalParameter,
    calibrated_parameters,
    global_names_of,
    parse_calibrate,
    record_global_value,
)
from problem.forward import (
    SPEED_TOLERANCE_KMH,
    force_key,
    height_key,
    record_profile,
    sample_grid,
    speed_grid,
)
from problem.identification import identification_layout
from problem.record_header import RecordHeader, read_record_header
from problem.setup import shared_setup
from problem.spec import IdentificationSpec

__all__ = [
    "BatchLog",
    "GNSetup",
    "build_gn",
    "check_records_agree",
    "check_spans_covered",
    "gn_journal",
    "gn_run_config",
    "portable_spec",
    "record_noise_std",
    "record_operator",
    "run_gn",
    "write_gn_result",
]

DEFAULT_FORCE_STD_N = 1.0  # N, raw noise std of a record that does not say


@dataclass
class GNSetup:
    """A Gauss-Newton identification ready to run (rank 0)."""

    spec: IdentificationSpec
    problem: GNProblem
    layout: object  # inverse.layout.ParameterLayout
    forward_factory: ForwardFactory
    truth: np.ndarray | None
    key: str
    calibrated: tuple[GlobalParameter, ...] = ()  # estimated with the geometry
    biased: tuple[GlobalParameter, ...] = ()  # the others, for the linearised bias


def record_noise_std(header: RecordHeader, given: float | None) -> float:
    """Raw noise std (N): ``given``, else the record's ``noise_std_N`` if > 0, else 1 N."""
    if given is not None:
        if not given > 0:
            raise UserError(f"--force-std: must be > 0 N, got {given}")
        return float(given)
    stated = header.noise_std
    return DEFAULT_FORCE_STD_N if stated is None else stated


def record_operator(model_filter, ref) -> tuple:
    """(noise filter, further filter of the simulated force or None) of a record: the raw
    noise goes through what the comparison applies — the model's filter ``model_filter(signal,
    dt)``, and for a record filtered by another filter that filter too, which the simulated
    force then also gets (:mod:`inverse.record_filter`)."""
    further = ref.simulated_filter
    if further is None:
        return model_filter, None
    return (lambda s, dt: further.apply(model_filter(s, dt), dt)), further.apply


def _cutoffs(ref) -> tuple[float, ...]:
    """The record's own cutoff (Hz) when it is filtered, else none."""
    return () if ref.record_filter is None else (ref.record_filter.cutoff_hz,)


def check_records_agree(records: list[tuple[str, float, str | None]]) -> None:
    """Refuse records of different catenaries: ``(path, speed km/h, geometry fingerprint or
    None)`` each; two fingerprints that differ (at the same speed or not) are an error, and so
    are two records with the same file name (their nuisances would share a name)."""
    seen: dict[str, str] = {}
    for path, _, _ in records:
        name = Path(path).name
        if name in seen:
            raise UserError(
                f"--reference: {path} and {seen[name]} have the same file name (rename one: "
                "the file name labels the record's nuisances and chi2)"
            )
        seen[name] = path
    known = [(p, v, g) for p, v, g in records if g is not None]
    for p, v, g in known[1:]:
        p0, v0, g0 = known[0]
        if g != g0:
            same = "at the same speed" if abs(v - v0) <= SPEED_TOLERANCE_KMH else "at"
            raise UserError(
                f"--reference: {p} ({v:g} km/h) and {p0} ({v0:g} km/h) {same} record different "
                f"geometries (geometry_fingerprint {g[:12]} vs {g0[:12]}): records fitted "
                "together must be of one catenary"
            )


def check_spans_covered(source: str, data_x: np.ndarray, spans, mast_x) -> None:
    """Refuse a record whose data points (x, m) do not cover the identified spans (to within
    one data spacing at either end)."""
    s0, s1 = spans
    x0, x1 = float(mast_x[s0 - 1]), float(mast_x[s1])
    data_x = np.asarray(data_x, dtype=float)
    tol = float(np.median(np.diff(data_x))) if data_x.size > 1 else 0.0
    data_range = (float(data_x[0]), float(data_x[-1]))
    if data_range[0] > x0 + tol or data_range[1] < x1 - tol:
        raise UserError(
            f"{source}: sector: the record's data cover x {data_range[0]:.2f}..{data_range[1]:.2f}"
            f" m, not the identified spans {s0}..{s1} (x {x0:.2f}..{x1:.2f} m): choose --spans "
            "inside the record's sector"
        )


def build_gn(
    spec: IdentificationSpec | dict,
    *,
    force_std: float | None = None,
    survey_std: float | None = None,
    estimate_nuisances: tuple[str, ...] = ("offset", "shift", "stretch"),
    bias: bool = False,
) -> GNSetup:
    """The GN problem of ``spec``: every force record (with its nuisances) and every survey,
    the geometry and the global parameters of ``spec.calibrate``; ``bias``: the forward also
    takes the case's other global parameters (for :func:`problem.global_bias.linearised_bias`)."""
    spec = IdentificationSpec.from_dict(spec)
    setup = shared_setup(spec.forward)
    case = setup.case
    calibrated = parse_calibrate(list(spec.calibrate), case)
    biased = ()
    if bias:
        names = {g.name for g in calibrated}
        biased = parse_calibrate([n for n in global_names_of(case) if n not in names], case,
                                 "--bias")  # fmt: skip
    sim = case.simulation
    brackets = spec.parameters == "all"  # else the droppers of the sector
    layout = identification_layout(case, "A1" if brackets else "A4", spec.spans)
    grid = sample_grid(setup)
    a0, a1 = sim.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    filt = functools.partial(lowpass, cutoff_hz=sim.filter_cutoff_hz)
    observations = []
    truth = None
    record_values: dict = {}
    case_kmh = float(sim.speed_kmh)
    speeds: list[float] = []  # km/h the forward simulates (one per distinct record speed)
    spans = spec.spans if spec.spans is not None else case.identified_spans
    seen = []
    profile = None  # the force record's speed profile (problem.forward.record_profile)
    for rec in spec.records:
        raw = read_record(rec.path, rec.speed_kmh)
        header = read_record_header(rec.path)
        for why in (setup.case_mismatch(header), setup.basis_mismatch(header)):
            if why is not None:
                warnings.warn(why, UserWarning, stacklevel=2)
        v = case_kmh if raw.speed is None else 3.6 * raw.speed
        if not 0.0 < v <= 500.0:
            raise UserError(f"{rec.path}: speed: {v:g} km/h outside the allowed (0, 500] km/h")
        v = next((u for u in speeds if abs(u - v) <= SPEED_TOLERANCE_KMH), v)
        if v not in speeds:
            speeds.append(v)
        seen.append((rec.path, v, header.geometry()))
        key = force_key(v, case_kmh)
        rec_grid = grid if key == "force" else speed_grid(setup, v)
        ref = load_reference(
            rec.path, rec_grid, sector, v, speed_kmh=rec.speed_kmh,
            x_at_t0=time_grid(case).x_start, record=raw, cutoff_hz=sim.filter_cutoff_hz,
        )  # fmt: skip
        if ref.profile is not None:
            if key != "force" or profile is not None:
                raise UserError(
                    f"{rec.path}: speed: a record at varying speed must be the one force record "
                    f"at the case speed {case_kmh:g} km/h (nominal)"
                )
            profile = record_profile(ref, case)
        noise_filter, simulated = record_operator(filt, ref)
        ch, ch_std = header.contact_height_on(rec_grid)
        obs = RecordObservation(
            Path(rec.path).name,
            rec_grid,
            ref.x,
            ref.force,
            sector,
            ref.speed,
            sim.time_step,
            record_noise_std(header, rec.std if rec.std is not None else force_std),
            noise_filter,
            cutoff_hz=min((sim.filter_cutoff_hz, *_cutoffs(ref))),
            contact_height=ch,
            contact_height_std=ch_std,
            estimate=estimate_nuisances,
            key=key,
            height_key=height_key(v, case_kmh),
            noise_dt=None if abs(ref.record_dt - sim.time_step) <= 1e-9 * sim.time_step
            else ref.record_dt,
            simulated_filter=simulated,
        )  # fmt: skip
        check_spans_covered(rec.path, obs.blocks[0].x, spans, case.mast_x)
        observations.append(obs)
        if truth is None:
            truth = header.true_theta(layout)
            record_values = _stated_case_values(header)
    check_records_agree(seen)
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
        {
            "spec": spec.forward.to_dict(),
            "names": list(layout.names),
            "survey_points": points,
            "speeds_kmh": speeds if speeds and speeds != [case_kmh] else None,
            **({"speed_profile": profile} if profile is not None else {}),
            **({"global_names": [g.name for g in (*calibrated, *biased)]}
               if calibrated or biased else {}),
        },
    )  # fmt: skip
    parameters = calibrated_parameters(GNParameters.from_layout(layout), calibrated, sector[0])
    problem = GNProblem(parameters, ObservationSet(observations))
    if truth is not None and calibrated:  # the record's values, as relative deviations
        stated = [record_global_value(record_values, g.name) for g in calibrated]
        rel = [
            np.nan if v is None else v / g.value - 1.0
            for g, v in zip(calibrated, stated, strict=True)
        ]
        truth = np.concatenate([truth, rel])
    key = run_key(
        case=setup.fingerprint, spec=portable_spec(spec), force_std=force_std,
        survey_std=survey_std, nuisances=list(estimate_nuisances),
    )  # fmt: skip
    return GNSetup(spec, problem, layout, factory, truth, key, calibrated, biased)


def _stated_case_values(header: RecordHeader) -> dict:
    """The ``case_values`` a synthetic record states (empty for a measured record)."""
    try:
        return dict(json.loads(str(header.attrs.get("case_values") or "{}")))
    except ValueError:
        return {}


def portable_spec(spec: IdentificationSpec) -> dict:
    """``spec`` as its run key sees it: each data file by its name (it labels the record's
    nuisances and chi2) and the sha256 of its bytes, not by its path; no case path, basis cache
    or basis file (the setup's fingerprint holds the model and basis). A work folder moved or
    copied elsewhere so replays its journals, and an edited record starts afresh."""
    d = spec.to_dict()
    for k in ("case", "cache_dir", "modes_file"):
        d["forward"].pop(k, None)
    files = []
    for o in d.pop("observations"):
        path = Path(o.pop("path"))
        files.append(
            {**o, "name": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
        )
    d["observations"] = files
    return d


class BatchLog:
    """An evaluator that passes batches on and logs their sizes (and, from an MPI evaluator,
    the evaluations of each rank): how the work was shared, for ``identify.nc``."""

    def __init__(self, evaluator):
        self.evaluator = evaluator
        self.batch_sizes: list[int] = []

    def map(self, requests):
        requests = list(requests)
        self.batch_sizes.append(len(requests))
        return self.evaluator.map(requests)

    @property
    def per_rank(self) -> list[int]:
        """Evaluations done by each rank (one entry for a serial evaluator)."""
        ranks = getattr(self.evaluator, "rank_simulations", None)
        return list(ranks) if ranks is not None else [sum(self.batch_sizes)]


def gn_run_config(config: dict | None) -> GNConfig:
    """The :class:`~inverse.gn.config.GNConfig` of an identification config: its ``gn``
    table over the defaults (every path takes these)."""
    return GNConfig.from_dict((config or {}).get("gn", {}))


def gn_journal(gn: GNSetup, cfg: GNConfig, out: str | Path) -> tuple[Path, str]:
    """(journal folder beside ``out``, run key) of a GN run: the windows' journals live there."""
    out = Path(out)
    key = run_key(base=gn.key, config=cfg.to_dict(), revision=GN_REVISION)
    return out.with_name(f"{out.stem}.gn-journal"), key


def write_gn_result(
    gn: GNSetup,
    result,
    cfg: GNConfig,
    key: str,
    out: str | Path,
    log: BatchLog | None = None,
    bias: np.ndarray | None = None,
) -> None:
    """Write the GN result file ``out`` (``catenary_kind = identify-gn``) atomically; with the
    evaluator's ``log``, also how the evaluations went out: batch count, largest batch (a
    Jacobian: all columns of an iteration in one batch) and the evaluations of each rank;
    ``bias``: the linearised bias of each of ``gn.biased`` (m per prior std)."""
    from common.version import software_version
    from problem.global_result import split_globals

    ds = gn_dataset(result, gn.problem, truth=gn.truth)
    ds = split_globals(ds, gn.calibrated)
    limit = chi2_limit_per_nu(result.fit.nu)
    ds["chi2_per_nu_limit"] = (
        "block", limit, {"units": "1", "long_name": "99.9 % quantile of chi2/nu under noise alone"},
    )  # fmt: skip
    ds["misfit"] = (
        "block", (result.fit.chi2_per_nu > limit).astype(np.int8),
        {"units": "1", "long_name": "chi2/nu above its 99.9 % quantile (1 = misfit)"},
    )  # fmt: skip
    misfit = result.fit.chi2_per_nu > limit
    birge = float(np.sum(result.fit.chi2) / max(float(np.sum(result.fit.nu)), 1e-12))
    scale = np.sqrt(max(1.0, birge)) if misfit.any() else 1.0
    ds["posterior_std_inflated"] = (
        "parameter", ds.posterior_std.values * scale,
        {"units": "m", "long_name": "posterior std times sqrt(chi2/nu of all data) when a block "
                                    "is misfit (else the posterior std)"},
    )  # fmt: skip
    if "global_posterior_std" in ds:
        ds["global_posterior_std_inflated"] = (
            "calibrated", ds.global_posterior_std.values * scale,
            {"units": "see calibrated_units", "long_name": "global_posterior_std inflated as "
                                                           "posterior_std_inflated"},
        )  # fmt: skip
    if bias is not None:
        from problem.global_result import add_bias

        add_bias(ds, gn.biased, bias[: len(gn.layout)])
    _add_data_points(ds, gn.problem.observations, result)
    _add_stage_table(ds, result.steps)
    for line in misfit_warnings(result.block_names, result.fit.chi2, result.fit.nu):
        warnings.warn(f"identify: {line}", UserWarning, stacklevel=2)
    ds.attrs.update(
        Conventions="CF-1.8", catenary_kind="identify-gn", algorithm="GN",
        case=gn.layout.case_name, software_version=software_version(), run_key=key,
        config=str(cfg.to_dict()), spec=gn.spec.to_json(),
    )  # fmt: skip
    if log is not None:
        ds.attrs.update(
            n_batches=len(log.batch_sizes), largest_batch=max(log.batch_sizes, default=0),
            evaluations_per_rank=np.array(log.per_rank, dtype=np.int64),
        )  # fmt: skip
    write_dataset_atomic(ds, Path(out))


def _add_stage_table(ds, steps: list[dict]) -> None:
    """Where the evaluations went: per step (``step``: label, stage, chi2 of all data before
    and after, wall time in s, counts) and per phase of each step (``step_phase``: descent,
    swaps, multistart, polish, posterior; counts and wall time of its evaluations)."""
    if not steps:
        return
    one = {"units": "1"}
    ds["step_label"] = ("step", [str(r["label"]) for r in steps])
    ds["step_stage"] = ("step", [str(r["stage"]) for r in steps])
    ds["step_chi2_before"] = ("step", [float(r["before"]["chi2"]) for r in steps], one)
    ds["step_chi2_after"] = ("step", [float(r["after"]["chi2"]) for r in steps], one)
    ds["step_wall_time"] = ("step", [float(r["wall_time"]) for r in steps], {"units": "s"})
    for k in COUNT_KINDS:
        ds[f"step_{k}"] = ("step", np.array([int(r["counts"][k]) for r in steps]), one)
    rows = [(i, ph, c) for i, r in enumerate(steps) for ph, c in r.get("phases", {}).items()]
    if not rows:
        return
    ds["phase_step"] = ("step_phase", np.array([i for i, _, _ in rows], np.int32), one)
    ds["phase_name"] = ("step_phase", [ph for _, ph, _ in rows])
    ds["phase_wall_time"] = ("step_phase", [float(c["wall_time"]) for *_, c in rows],
                             {"units": "s"})  # fmt: skip
    for k in COUNT_KINDS:
        ds[f"phase_{k}"] = ("step_phase", np.array([int(c[k]) for *_, c in rows]), one)


def _add_data_points(ds, observations, result) -> None:
    """The data points of every block at the solution (``datum``: block index, x in m,
    observed and predicted values in the block's units), for the report's along-track figure;
    left out when the last window saw other data points (a low-passed stage)."""
    if not result.windows:
        return
    difference = np.asarray(result.windows[-1].difference, dtype=float)
    if difference.shape != (observations.n_data,):
        return
    observed = observations.observed
    block = np.concatenate(
        [np.full(b.size, i, dtype=np.int32) for i, b in enumerate(observations.blocks)]
    )
    ds["data_block"] = ("datum", block, {"units": "1", "long_name": "index on block"})
    ds["data_x"] = ("datum", np.concatenate([b.x for b in observations.blocks]), {"units": "m"})
    ds["data_observed"] = ("datum", observed, {"units": "see block_units"})
    ds["data_predicted"] = ("datum", observed + difference, {"units": "see block_units"})


def run_gn(
    gn: GNSetup, evaluator, config: dict | None, out: str, step_runner: StepRunner | None = None
):
    """Run Gauss-Newton and write ``out``; returns the :class:`inverse.gn.results.GNResult`.

    step_runner : the step hook of :func:`inverse.gn.run.identify_gn` (the Prefect flow makes
    each step a task run); the journals are those of every run of ``gn`` with this config.
    """
    from problem.global_bias import PaddedEvaluator, linearised_bias

    cfg = gn_run_config(config)
    journal_dir, key = gn_journal(gn, cfg, out)
    log = BatchLog(evaluator)
    padded = PaddedEvaluator(log, len(gn.biased))
    result = identify_gn(gn.problem, padded, config=cfg, journal_dir=journal_dir, key=key,
                         step_runner=step_runner)  # fmt: skip
    bias = None
    if gn.biased:
        bias = linearised_bias(gn.problem, log, result, [g.rel_std for g in gn.biased])
    write_gn_result(gn, result, cfg, key, out, log, bias)
    return result
