"""The identification problem of a catenary: layout, reference on the forward's grid, forward.

:func:`build_problem` (rank 0) turns an :class:`~problem.spec.IdentificationSpec` into a
:class:`Problem`; the problem's forward factory is a picklable reference to
:func:`problem.forward.make_forward` that every MPI rank calls once. No Prefect here: worker
ranks import this module.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from common.errors import UserError
from fem.case import Case
from fem.time_grid import time_grid
from inverse.bo.schedules import ALGORITHMS
from inverse.layout import ParameterLayout
from inverse.mpi_evaluator import ForwardFactory
from inverse.reference import Reference, load_reference
from problem.forward import record_profile, sample_grid
from problem.parameters import layout_for
from problem.record_header import read_record_header
from problem.setup import shared_setup
from problem.spec import IdentificationSpec

__all__ = [
    "Problem",
    "build_problem",
    "check_problem",
    "identification_layout",
]


@dataclass(frozen=True)
class Problem:
    """An identification problem.

    spec : what it was built from. case : the :class:`fem.case.Case`; layout : the identified
    parameters. reference : reference force on the forward's grid (N).
    forward_factory : how every rank builds its forward (``EvalRequest -> ForwardResult``).
    grid_x : (n,) sample positions of the forward (m); sector : analysis sector (m).
    speed : m/s; case_fingerprint : identifies the forward model for resume.
    true_theta : true parameters (m) when known (synthetic reference).
    """

    spec: IdentificationSpec
    case: Case
    layout: ParameterLayout
    reference: Reference
    forward_factory: ForwardFactory
    grid_x: np.ndarray
    sector: tuple[float, float]
    speed: float
    case_fingerprint: str
    true_theta: np.ndarray | None = None


def identification_layout(
    case: Case, algorithm: str, spans: tuple[int, int] | None = None
) -> ParameterLayout:
    """The variables: the paper's identified sector (droppers only for A4/A5)."""
    layout = layout_for(case, identified_only=True)
    s0, s1 = spans if spans is not None else case.identified_spans
    keep = []
    for p in layout.parameters:
        if p.kind == "L_d":
            if s0 <= p.span <= s1:
                keep.append(p.name)
        elif algorithm.upper() not in ("A4", "A5") and s0 <= p.mast <= s1:
            keep.append(p.name)
    if not keep:
        raise UserError(f"--spans: no parameters in spans {s0}..{s1}")
    return layout.subset(keep)


def build_problem(spec: IdentificationSpec | dict) -> Problem:
    """The identification problem of ``spec`` (rank 0; builds the setup on COMM_SELF)."""
    spec = IdentificationSpec.from_dict(spec)
    if spec.algorithm not in ALGORITHMS:
        raise UserError(f"--algorithm: {spec.algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    records = spec.records
    if len(records) != 1:
        raise UserError(
            f"identification: the BO algorithms take exactly one force record, got {len(records)}"
        )
    setup = shared_setup(spec.forward)
    c = setup.case
    sim = c.simulation
    layout = identification_layout(c, spec.algorithm, spec.spans)
    sector = (
        float(c.mast_x[sim.analysis_masts[0] - 1]),
        float(c.mast_x[sim.analysis_masts[1] - 1]),
    )
    grid = sample_grid(setup)
    rec = records[0]
    header = read_record_header(rec.path)
    for why in (setup.case_mismatch(header), setup.basis_mismatch(header)):
        if why is not None:
            warnings.warn(why, UserWarning, stacklevel=2)
    ref = load_reference(
        rec.path, grid, sector, sim.speed_kmh, speed_kmh=rec.speed_kmh,
        x_at_t0=time_grid(c).x_start, cutoff_hz=sim.filter_cutoff_hz,
    )  # fmt: skip
    profile = record_profile(ref, c)
    factory = ForwardFactory(
        "problem.forward:make_forward",
        {"spec": spec.forward.to_dict(), "names": list(layout.names),
         **({"speed_profile": profile} if profile is not None else {})},
    )  # fmt: skip
    problem = Problem(
        spec=spec,
        case=c,
        layout=layout,
        reference=ref,
        forward_factory=factory,
        grid_x=grid,
        sector=sector,
        speed=sim.speed_kmh / 3.6,
        case_fingerprint=setup.fingerprint + ("" if spec.forward.restart else ":norestart"),
        true_theta=header.true_theta(layout),
    )
    check_problem(problem)
    return problem


def check_problem(problem: Problem) -> None:
    """Refuse a problem whose reference does not cover its analysis sector."""
    ref = problem.reference
    if ref.x.shape != ref.force.shape:
        raise UserError(f"{ref.source}: force and grid differ in shape")
    x0, x1 = ref.sector
    inside = (ref.x >= x0) & (ref.x <= x1)
    if not inside.any():
        raise UserError(f"{ref.source}: no samples in the analysis sector {x0:.2f}..{x1:.2f} m")
    if not np.all(np.isfinite(ref.force[inside])):
        raise UserError(
            f"{ref.source}: contact_force: NaN inside the analysis sector {x0:.2f}..{x1:.2f} m "
            "(the record must cover the sector)"
        )


DEFAULT_RESTART_MARGIN_M = 60.0  # m: one span; a closer restart costs more than it saves


def identify_problem(
    problem: Problem,
    evaluator,
    config: dict,
    out: str,
    *,
    max_evaluations: int | None = None,
    on_subproblem=None,
    unit_runner=None,
):
    """Run :func:`inverse.bo.identify.identify` on ``problem`` with ``evaluator``; the result
    carries ``max_abs_error_m`` when the truth is known (synthetic reference)."""
    from inverse.bo.identify import identify

    config = dict(config or {})
    config.setdefault("restart_margin", DEFAULT_RESTART_MARGIN_M)
    result = identify(
        problem.layout, evaluator, problem.reference, problem.spec.algorithm, config, out,
        case_fingerprint=problem.case_fingerprint, true_theta=problem.true_theta,
        on_subproblem=on_subproblem, max_evaluations=max_evaluations, unit_runner=unit_runner,
    )  # fmt: skip
    result.max_abs_error_m = (
        None
        if problem.true_theta is None
        else float(np.max(np.abs(result.best_theta - problem.true_theta)))
    )
    return result
