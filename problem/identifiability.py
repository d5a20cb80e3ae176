"""What each measurement would tell, before anyone measures: linearised identifiability at a
geometry for several observation sets, and the greedy data worth of further survey points.

Nothing is identified. At the geometry (the design, or an as-built one) the forward is run once
per record speed and the whitened Jacobians are formed once (one batch through the evaluator,
:func:`inverse.gn.window.jacobian_at`): one force (and contact-height) block per speed, from
the same runs, and one survey block over the union of all survey points (static solves). Every
observation set then takes its rows from these blocks, and its Laplace posterior is
``C = (J^T J + diag(1/s^2))^-1`` over the parameters and the nuisances of its records
(:func:`inverse.posterior.laplace_covariance`; nuisances marginalised).

Observation sets are written ``force@192+contact_height+survey:masts+midspan``: tokens joined by
``+`` from :data:`TOKEN_HELP`. Data worth (:func:`inverse.data_worth.greedy_data_worth`): the
candidate survey points (e.g. ``every:2``) that lower the summed dropper posterior variance of a
base set most, one at a time.
"""

from __future__ import annotations

import functools
import re
import time
from dataclasses import dataclass

import numpy as np

from common.errors import UserError
from fem.signal import lowpass
from fem.time_grid import time_grid
from inverse.data_worth import greedy_data_worth
from inverse.evaluator import EvalRequest
from inverse.gn.config import GNConfig
from inverse.gn.parameters import GNParameters
from inverse.gn.state import GNProblem
from inverse.gn.window import jacobian_at
from inverse.mpi_evaluator import ForwardFactory
from inverse.posterior import identifiability, laplace_covariance
from inverse.record_observation import NUISANCE_DEFAULTS, RecordObservation
from inverse.residuals import ObservationSet
from inverse.survey import Survey, SurveyObservation, survey_plan
from problem.forward import force_key, height_key, sample_grid, speed_grid
from problem.identification import identification_layout
from problem.setup import shared_setup
from problem.spec import ForwardSpec

__all__ = [
    "GROUPS",
    "IdentifiabilityResult",
    "ObservationSetSpec",
    "build_identifiability",
    "identifiability_dataset",
    "parse_observation_set",
    "run_identifiability",
]

GROUPS = ("L_d", "H_mw", "H_sa", "Y_sa")
SPEED_RANGE_KMH = (0.0, 500.0)  # the case schema's simulation.speed_kmh: (0, 500]
SURVEY_PLANS = ("masts", "midspan", "droppers", "every:DX")
TOKEN_HELP = (
    "force@V (V km/h in (0, 500]), contact_height[@V], survey:masts, survey:midspan (or "
    "midspan), survey:droppers, survey:every:DX"
)
# Jacobian columns on the FE forward: one restart position per span (the forward keeps one
# incumbent state per restart position), one span before it (docs/performance.md: restart error)
FE_JACOBIAN = {"column_margin": 60.0}


@dataclass(frozen=True)
class ObservationSetSpec:
    """One observation set: force speeds (km/h), contact-height speeds (km/h), survey plans."""

    label: str
    force_kmh: tuple[float, ...]
    height_kmh: tuple[float, ...]
    surveys: tuple[str, ...]


def parse_observation_set(text: str, case_kmh: float, option: str = "--observables"):
    """The :class:`ObservationSetSpec` of ``text`` (``force@192+survey:masts+midspan``)."""
    force, height, surveys = [], [], []
    tokens = [t.strip() for t in str(text).split("+")]
    if not text or any(not t for t in tokens):
        raise UserError(f"{option}: {text!r}: empty item; allowed items: {TOKEN_HELP}")
    for tok in tokens:
        m = re.fullmatch(r"(force|contact_height)(?:@(.+))?", tok)
        if m:
            kind, v = m.group(1), m.group(2)
            if v is None:
                kmh = force[0] if kind == "contact_height" and force else case_kmh
            else:
                try:
                    kmh = float(v.removesuffix("kmh").removesuffix("km/h"))
                except ValueError:
                    kmh = float("nan")
            if not SPEED_RANGE_KMH[0] < kmh <= SPEED_RANGE_KMH[1]:
                raise UserError(
                    f"{option}: {tok!r} in {text!r}: speed must be a number of km/h in "
                    f"(0, 500], got {v!r}"
                )
            (force if kind == "force" else height).append(kmh)
            continue
        plan = tok[len("survey:") :] if tok.startswith("survey:") else tok
        if plan in ("masts", "midspan", "droppers") or (
            plan.startswith("every:") and tok.startswith("survey:")
        ):
            if plan.startswith("every:"):
                try:
                    ok = float(plan[6:]) > 0
                except ValueError:
                    ok = False
                if not ok:
                    raise UserError(
                        f"{option}: {tok!r} in {text!r}: survey:every:DX needs DX > 0 m"
                    )
            surveys.append(plan)
            continue
        if tok.startswith("survey:"):
            raise UserError(
                f"{option}: {tok!r} in {text!r}: unknown survey plan {plan!r}; allowed "
                f"survey plans: {', '.join(SURVEY_PLANS)}"
            )
        raise UserError(f"{option}: {tok!r} in {text!r}: unknown item; allowed: {TOKEN_HELP}")
    return ObservationSetSpec(
        str(text), tuple(dict.fromkeys(force)), tuple(dict.fromkeys(height)), tuple(surveys)
    )


def plan_points(plan: str, setup) -> list[tuple[float, str, str]]:
    """``(x, wire, quantity)`` survey points of ``plan`` over the case's analysis sector."""
    case = setup.case
    a0, a1 = case.simulation.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    masts = case.mast_x[a0 - 1 : a1]
    dropper_x = [p.x for p in setup.layout_full.parameters if p.kind == "L_d"]
    if plan == "midspan":
        at_masts = set(survey_plan("masts", masts, dropper_x, sector))
        return [p for p in survey_plan("masts+midspan", masts, dropper_x, sector)
                if p not in at_masts]  # fmt: skip
    return survey_plan(plan, masts, dropper_x, sector)


@dataclass
class IdentifiabilityResult:
    """Posterior per observation set and the data-worth ranking.

    names, kinds, x : the parameters (x in m); prior_std : (p,) m.
    sets : labels; posterior_std, identifiability : (n_sets, p) (m, 1).
    worth_points : the ranked candidate points ``(x, wire, quantity)``; worth_value : m, their
    value at the geometry; worth_reduction : m^2 summed dropper variance each pick removes;
    worth_target_variance : (n_picks + 1,) m^2; worth_base : the label of the base set.
    counts : simulations and static solves of the Jacobian batch, its wall time (s), and each
        column's wall time (s) and restart position (m, NaN = full run).
    """

    names: tuple[str, ...]
    kinds: np.ndarray
    x: np.ndarray
    prior_std: np.ndarray
    sets: tuple[str, ...]
    posterior_std: np.ndarray
    identifiability: np.ndarray
    worth_points: list
    worth_value: np.ndarray
    worth_reduction: np.ndarray
    worth_target_variance: np.ndarray
    worth_base: str | None
    counts: dict
    geometry: str
    case: str
    noise: dict

    def table(self) -> str:
        """Per set and group: mean posterior std (mm) and parameters with identifiability
        >= 0.5; then the data-worth picks."""
        lines = [f"identifiability at {self.geometry} ({len(self.names)} parameters):"]
        present = [g for g in GROUPS if np.any(self.kinds == g)]
        head = f"  {'observation set':<42}" + "".join(
            f"  {g + ' std (mm)':>13} {'>=0.5':>9}" for g in present
        )
        lines.append(head)
        for k, label in enumerate(self.sets):
            row = f"  {label:<42}"
            for g in present:
                sel = self.kinds == g
                n_ok = int(np.sum(self.identifiability[k, sel] >= 0.5))
                row += f"  {1e3 * self.posterior_std[k, sel].mean():13.3f} "
                row += f"{f'{n_ok}/{int(sel.sum())}':>9}"
            lines.append(row)
        if self.worth_points:
            t0 = self.worth_target_variance[0]
            lines.append(
                f"  data worth on {self.worth_base}: summed dropper variance "
                f"{1e6 * t0:.4g} mm^2; next survey points (std {1e3 * self.noise['survey']:g} mm):"
            )
            lines.append(f"  {'#':>4} {'x (m)':>9} {'wire':<9} {'quantity':<8} "
                         f"{'removes (mm^2)':>14} {'left (mm^2)':>12}")  # fmt: skip
            left = self.worth_target_variance[1:]
            for i, (p, r) in enumerate(zip(self.worth_points, self.worth_reduction, strict=True)):
                lines.append(f"  {i + 1:>4} {p[0]:9.2f} {p[1]:<9} {p[2]:<8} "
                             f"{1e6 * r:14.4g} {1e6 * left[i]:12.4g}")  # fmt: skip
        c = self.counts
        lines.append(
            f"  Jacobian batch: {c['simulations']} simulations ({c['restarted_runs']} restarted), "
            f"{c['static_solves']} static-only solves, {c['jacobian_wall_s']:.1f} s"
        )
        return "\n".join(lines)


@dataclass
class IdentifiabilitySetup:
    """What the Jacobian batch needs (rank 0): parameters, sets, speeds, survey points."""

    spec: ForwardSpec
    setup: object
    layout: object
    parameters: GNParameters
    theta_full: np.ndarray
    theta: np.ndarray
    sets: list[ObservationSetSpec]
    speeds: list[float]
    points: list[tuple[float, str, str]]
    worth_candidates: list[tuple[float, str, str]]
    factory: ForwardFactory
    geometry: str


def build_identifiability(
    spec: ForwardSpec,
    theta_full: np.ndarray,
    sets: list[str],
    *,
    spans: tuple[int, int] | None = None,
    parameters: str = "all",
    worth_candidates: str | None = None,
    geometry: str = "the design",
) -> IdentifiabilitySetup:
    """Parse the sets, collect the speeds and the union of survey points, build the factory.

    parameters : ``all`` (droppers and masts of the spans) or ``droppers``."""
    setup = shared_setup(spec)
    case = setup.case
    case_kmh = float(case.simulation.speed_kmh)
    if parameters not in ("all", "droppers"):
        raise UserError(f"--parameters: must be all or droppers, got {parameters!r}")
    layout = identification_layout(case, "A1" if parameters == "all" else "A4", spans)
    parsed = [parse_observation_set(s, case_kmh) for s in sets]
    if not parsed:
        raise UserError(f"--observables: give at least one observation set ({TOKEN_HELP})")
    speeds = list(dict.fromkeys(v for s in parsed for v in (*s.force_kmh, *s.height_kmh)))
    points: list = []
    for plan in dict.fromkeys(p for s in parsed for p in s.surveys):
        points += plan_points(plan, setup)
    cand: list = []
    if worth_candidates:
        plan = worth_candidates.removeprefix("survey:")
        if not (plan in ("masts", "midspan", "droppers") or plan.startswith("every:")):
            raise UserError(
                f"--worth-candidates: unknown survey plan {worth_candidates!r}; allowed: "
                f"{', '.join(SURVEY_PLANS)}"
            )
        cand = plan_points(plan, setup)
        points += cand
    points = list(dict.fromkeys(points))
    theta_full = np.asarray(theta_full, dtype=float)
    theta = theta_full[[setup.layout_full.names.index(n) for n in layout.names]]
    factory = ForwardFactory(
        "problem.forward:make_forward",
        {
            "spec": spec.to_dict(),
            "names": list(layout.names),
            "survey_points": points,
            "speeds_kmh": speeds or None,
            "base_theta": theta_full.tolist(),
        },
    )
    return IdentifiabilitySetup(
        spec, setup, layout, GNParameters.from_layout(layout), theta_full, theta, parsed,
        speeds, points, cand, factory, geometry,
    )  # fmt: skip


def _records(ident: IdentifiabilitySetup, result, noise: dict, nuisances) -> list:
    """One :class:`RecordObservation` per speed: the forward's own force (and contact height)
    at the geometry as the 'record' (only the Jacobian matters)."""
    setup = ident.setup
    case = setup.case
    sim = case.simulation
    case_kmh = float(sim.speed_kmh)
    a0, a1 = sim.analysis_masts
    sector = (float(case.mast_x[a0 - 1]), float(case.mast_x[a1 - 1]))
    filt = functools.partial(lowpass, cutoff_hz=sim.filter_cutoff_hz)
    out = []
    for v in ident.speeds:
        key, hkey = force_key(v, case_kmh), height_key(v, case_kmh)
        grid = sample_grid(setup) if key == "force" else speed_grid(setup, v)
        force = result.force if key == "force" else result.observables[key]
        out.append(
            RecordObservation(
                f"{v:g}kmh",
                grid,
                grid,
                np.asarray(force),
                sector,
                v / 3.6,
                sim.time_step,
                noise["force"],
                filt,
                cutoff_hz=sim.filter_cutoff_hz,
                contact_height=np.asarray(result.observables[hkey]),
                contact_height_std=noise["contact_height"],
                estimate=nuisances,
                key=key,
                height_key=hkey,
            )  # fmt: skip
        )
    return out


def run_identifiability(
    ident: IdentifiabilitySetup,
    evaluator,
    *,
    force_std: float = 2.0,
    survey_std: float = 2e-3,
    contact_height_std: float = 1e-3,
    nuisances: tuple[str, ...] = ("offset", "shift", "stretch"),
    worth_base: str | None = None,
    worth_picks: int = 20,
    gn_config: dict | None = None,
) -> IdentifiabilityResult:
    """Jacobians once at the geometry, then the posterior of every set and the data worth.

    force_std : N, raw force noise; survey_std, contact_height_std : m."""
    for name, v in (("--force-std", force_std), ("--survey-std", survey_std),
                    ("--contact-height-std", contact_height_std)):  # fmt: skip
        if not v > 0:
            raise UserError(f"{name}: must be > 0, got {v}")
    bad = set(nuisances) - set(NUISANCE_DEFAULTS)
    if bad:
        raise UserError(
            f"--nuisances: unknown {sorted(bad)}; allowed: {', '.join(NUISANCE_DEFAULTS)}"
        )
    noise = {"force": force_std, "survey": survey_std, "contact_height": contact_height_std}
    par = ident.parameters
    cfg = GNConfig.from_dict({**FE_JACOBIAN, **(gn_config or {})})
    observations = []
    n_sim = n_restart = n_static = 0
    full_wall = float("nan")
    if ident.speeds:
        (r0,) = evaluator.map([EvalRequest(ident.theta.copy())])
        n_sim += 1
        full_wall = float(r0.wall_time)
        observations += _records(ident, r0, noise, nuisances)
    if ident.points:
        pts = ident.points
        sv = Survey(
            "union", np.array([p[0] for p in pts]), tuple(p[1] for p in pts),
            tuple(p[2] for p in pts), np.zeros(len(pts)), np.full(len(pts), survey_std),
        )  # fmt: skip
        observations.append(SurveyObservation(sv))
    obs = ObservationSet(observations)
    counter = _Counting(evaluator)
    t0 = time.perf_counter()
    J, _ = jacobian_at(GNProblem(par, obs), counter, ident.theta, None, cfg)
    wall = time.perf_counter() - t0
    if obs.dynamic:
        n_sim += counter.n_requests
        n_restart += counter.n_restarted
    else:
        n_static += counter.n_requests
    p = len(par)
    # rows and nuisance columns of each block
    rows: dict = {}
    ncols: dict = {}
    col, b = p, 0
    for o in observations:
        if isinstance(o, RecordObservation):
            v = ident.speeds[observations.index(o)]
            s_force, s_height = obs.block_slices[b], obs.block_slices[b + 1]
            rows[("force", v)] = np.arange(s_force.start, s_force.stop)
            rows[("height", v)] = np.arange(s_height.start, s_height.stop)
            ncols[v] = np.arange(col, col + len(o.nuisances))
            col += len(o.nuisances)
        b += len(o.blocks)
    if ident.points:
        s_sv = obs.block_slices[-1]
        point_row = {pt: s_sv.start + i for i, pt in enumerate(ident.points)}
    q_std = np.array([q.prior_std for q in obs.nuisances], dtype=float)
    prior_all = np.concatenate([par.prior_std, q_std])
    setup = ident.setup
    post_std, ident_idx, covs = [], [], {}
    for s in ident.sets:
        r, c = [], [np.arange(p)]
        for v in s.force_kmh:
            r.append(rows[("force", v)])
        for v in s.height_kmh:
            r.append(rows[("height", v)])
        for v in dict.fromkeys((*s.force_kmh, *s.height_kmh)):
            c.append(ncols[v])
        for plan in s.surveys:
            r.append(np.array([point_row[pt] for pt in plan_points(plan, setup)], dtype=int))
        r = np.unique(np.concatenate(r)) if r else np.zeros(0, dtype=int)
        c = np.concatenate(c)
        cov = laplace_covariance(J[np.ix_(r, c)], prior_all[c])
        covs[s.label] = (cov, c)
        post_std.append(np.sqrt(np.diag(cov)[:p]))
        ident_idx.append(identifiability(cov[:p, :p], par.prior_std))
    kinds = np.array([pp.kind for pp in ident.layout.parameters])
    worth_points, worth_value = [], np.zeros(0)
    red, tv, base_label = np.zeros(0), np.zeros(0), None
    if ident.worth_candidates:
        base_label = worth_base if worth_base is not None else ident.sets[0].label
        if base_label not in covs:
            raise UserError(
                f"--worth-base: {base_label!r} is not one of the --observables sets "
                f"({', '.join(covs)})"
            )
        cov, c = covs[base_label]
        cand_rows = np.array([point_row[pt] for pt in ident.worth_candidates], dtype=int)
        G = J[np.ix_(cand_rows, c)]
        dw = greedy_data_worth(cov, G, np.flatnonzero(kinds == "L_d"), worth_picks)
        worth_points = [ident.worth_candidates[k] for k in dw.order]
        from problem.surveys import survey_values

        state = setup.static_state(ident.theta_full, _self_comm())
        worth_value = survey_values(setup.model, state, worth_points)
        n_static += 1
        red, tv = dw.variance_reduction, dw.target_variance
    return IdentifiabilityResult(
        tuple(par.names), kinds, par.x.copy(), par.prior_std.copy(),
        tuple(s.label for s in ident.sets), np.array(post_std), np.array(ident_idx),
        worth_points, np.asarray(worth_value), red, tv, base_label,
        {"simulations": n_sim, "restarted_runs": n_restart, "static_solves": n_static,
         "jacobian_wall_s": wall, "full_run_wall_s": full_wall,
         "contact_start_x_m": float(time_grid(setup.case).x_start),
         "column_wall_s": np.array(counter.column_wall),
         "column_restart_x": np.array(counter.column_restart_x)},
        ident.geometry, setup.case.name, noise,
    )  # fmt: skip


def _self_comm():
    from mpi4py import MPI

    return MPI.COMM_SELF


class _Counting:
    """An evaluator that counts the requests of its batches (and the restarted ones)."""

    def __init__(self, evaluator):
        self.evaluator = evaluator
        self.n_requests = 0
        self.n_restarted = 0
        self.batch_sizes: list[int] = []
        self.column_wall: list[float] = []  # s, each request of the largest batch
        self.column_restart_x: list[float] = []  # m (NaN: a full run)

    def map(self, requests):
        requests = list(requests)
        self.batch_sizes.append(len(requests))
        out = self.evaluator.map(requests)
        self.n_requests += len(requests)
        self.n_restarted += sum(int(r.info.get("restarted", 0)) for r in out)
        if len(requests) >= max(self.batch_sizes):
            self.column_wall = [float(r.wall_time) for r in out]
            self.column_restart_x = [np.nan if q.restart_x is None else float(q.restart_x)
                                     for q in requests]  # fmt: skip
        return out


def identifiability_dataset(res: IdentifiabilityResult):
    """The result as an xarray.Dataset (``catenary_kind = "identifiability"``), with units."""
    import xarray as xr

    from common.version import software_version

    ds = xr.Dataset(
        {
            "posterior_std": (("observation_set", "parameter"), res.posterior_std,
                              {"units": "m", "long_name": "linearised posterior std"}),
            "identifiability": (("observation_set", "parameter"), res.identifiability,
                                {"units": "1", "long_name": "1 - var_post / var_prior"}),
            "prior_std": ("parameter", res.prior_std, {"units": "m"}),
        },
        coords={
            "parameter": ("parameter", np.array(res.names)),
            "parameter_kind": ("parameter", res.kinds.astype(str)),
            "parameter_x": ("parameter", res.x, {"units": "m", "long_name": "x along track"}),
            "observation_set": ("observation_set", np.array(res.sets)),
        },
    )  # fmt: skip
    groups = [g for g in GROUPS if np.any(res.kinds == g)]
    mean = np.array([[res.posterior_std[k, res.kinds == g].mean() for g in groups]
                     for k in range(len(res.sets))])  # fmt: skip
    count = np.array([[int(np.sum(res.identifiability[k, res.kinds == g] >= 0.5))
                       for g in groups] for k in range(len(res.sets))])  # fmt: skip
    ds = ds.assign_coords(group=("group", np.array(groups)))
    ds["group_mean_posterior_std"] = (("observation_set", "group"), mean, {"units": "m"})
    ds["group_n_identifiable"] = (
        ("observation_set", "group"), count,
        {"units": "1", "long_name": "parameters with identifiability >= 0.5"},
    )  # fmt: skip
    if res.worth_points:
        ds["worth_x"] = ("pick", np.array([p[0] for p in res.worth_points]), {"units": "m"})
        ds["worth_wire"] = ("pick", np.array([p[1] for p in res.worth_points]))
        ds["worth_quantity"] = ("pick", np.array([p[2] for p in res.worth_points]))
        ds["worth_value"] = ("pick", res.worth_value,
                             {"units": "m", "long_name": "value at the geometry"})  # fmt: skip
        ds["worth_variance_reduction"] = (
            "pick", res.worth_reduction,
            {"units": "m2", "long_name": "summed dropper posterior variance the pick removes"},
        )  # fmt: skip
        ds["worth_target_variance"] = (
            "pick_edge", res.worth_target_variance,
            {"units": "m2", "long_name": "summed dropper variance before each pick, and after"},
        )  # fmt: skip
        ds.attrs["worth_base"] = res.worth_base
    ds["column_wall_time"] = (
        "column",
        res.counts["column_wall_s"],
        {"units": "s", "long_name": "wall time of each Jacobian column"},
    )
    ds["column_restart_x"] = (
        "column",
        res.counts["column_restart_x"],
        {"units": "m", "long_name": "restart position (NaN: full run)"},
    )
    ds.attrs.update(
        Conventions="CF-1.8", catenary_kind="identifiability", case=res.case,
        geometry=res.geometry, software_version=software_version(),
        force_std_N=res.noise["force"], survey_std_m=res.noise["survey"],
        contact_height_std_m=res.noise["contact_height"],
        n_simulations=res.counts["simulations"], n_restarted_runs=res.counts["restarted_runs"],
        n_static_solves=res.counts["static_solves"],
        jacobian_wall_s=res.counts["jacobian_wall_s"],
        full_run_wall_s=res.counts["full_run_wall_s"],
        contact_start_x_m=res.counts["contact_start_x_m"],
    )  # fmt: skip
    return ds
