"""The report of an identification result (``identify.nc``, BO or GN): its tables, and the
wire heights of the along-track figure (:mod:`catenary.plot_report` draws it).

:func:`read_result` reads either kind into one :class:`IdentificationResult` (both files use
one set of names: estimate, true_value, error, lower_bound, upper_bound, n_simulations; GN adds
the posterior); :func:`report_text` prints the per-group table (RMS error, mean posterior std,
coverage of the 95 % intervals), the data blocks' chi2/nu with the misfit flag and the counts;
:func:`contact_wire_heights` solves the static heights of each wire along the track for the
design, the estimate, the truth and :func:`posterior_samples` (the 95 % band).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import UserError
from inverse.io import read_dataset
from inverse.misfit import chi2_limit_per_nu
from inverse.replay import COUNT_KINDS

__all__ = [
    "IdentificationResult",
    "contact_wire_heights",
    "group_rows",
    "posterior_samples",
    "read_result",
    "read_truth",
    "report_text",
]

GROUPS = ("L_d", "H_mw", "H_sa", "Y_sa")
Z95 = 1.959964  # two-sided 95 % quantile of the normal distribution


@dataclass
class IdentificationResult:
    """An identification as read from its file (lengths in m, forces in N)."""

    path: str
    algorithm: str  # "GN" or A1..A5
    case: str  # the case name or file
    names: list[str]
    x: np.ndarray  # (n,) m, parameter positions
    estimate: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    std: np.ndarray | None  # posterior std (GN), None for BO
    truth: np.ndarray | None
    blocks: list[dict] = field(default_factory=list)  # name, units, chi2_per_nu, limit, misfit
    counts: dict[str, int] = field(default_factory=dict)
    error_history: tuple[np.ndarray, np.ndarray] | None = None  # (simulations, ErrorFc N)
    force: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # x, measured, fitted (N)
    survey: list[tuple[float, str, str, float, float]] = field(default_factory=list)
    sector: tuple[float, float] | None = None
    steps: list[dict] = field(default_factory=list)  # GN: label, stage, chi2, counts, phases
    # GN: calibrated global parameters (name, units, estimate, std, prior, identifiability,
    # true value or None) and the largest dropper shift of each uncalibrated one's bias (name,
    # units, m per prior std, the parameter it moves most)
    globals_: list[dict] = field(default_factory=list)
    bias: list[dict] = field(default_factory=list)

    @property
    def groups(self) -> np.ndarray:
        return np.array([n.split(".")[0] for n in self.names])

    @property
    def error(self) -> np.ndarray | None:
        return None if self.truth is None else self.estimate - self.truth


def read_truth(path: str, names: list[str]) -> np.ndarray:
    """The true values (m) of ``names`` in a synthetic reference's ``true_parameters``."""
    ref = read_dataset(path)
    if "true_parameters" not in ref:
        raise UserError(f"{path}: true_parameters: missing (not a synthetic reference)")
    table = dict(zip((str(n) for n in ref.parameter.values), ref.true_parameters.values,
                     strict=True))  # fmt: skip
    missing = [n for n in names if n not in table]
    if missing:
        raise UserError(f"{path}: parameter {missing[0]} missing ({len(missing)} in all)")
    return np.array([float(table[n]) for n in names])


def read_result(path: str | Path, truth: str | None = None) -> IdentificationResult:
    """Read a BO (``catenary_kind = identify``) or GN (``identify-gn``) result; ``truth``: a
    synthetic reference whose ``true_parameters`` the estimate is compared with (else the
    file's own true values, when it has them)."""
    path = str(path)
    ds = read_dataset(path)
    kind = ds.attrs.get("catenary_kind", "")
    if kind not in ("identify", "identify-gn"):
        raise UserError(
            f"{path}: attribute catenary_kind: {kind!r} is not an identification result "
            "('identify' or 'identify-gn', written by catenary identify)"
        )
    names = [str(n) for n in ds.parameter.values]
    gn = kind == "identify-gn"
    res = IdentificationResult(
        path=path,
        algorithm="GN" if gn else str(ds.attrs.get("algorithm", "BO")),
        case=str(ds.attrs.get("case", "")),
        names=names,
        x=np.asarray(ds["parameter_x"].values, dtype=float),
        estimate=ds.estimate.values.astype(float),
        lower=ds.lower_bound.values.astype(float),
        upper=ds.upper_bound.values.astype(float),
        std=ds.posterior_std.values.astype(float) if "posterior_std" in ds else None,
        truth=read_truth(truth, names) if truth else (
            ds.true_value.values.astype(float) if "true_value" in ds else None),
    )  # fmt: skip
    if gn:
        _read_gn(ds, res)
    else:
        _read_bo(ds, res)
    return res


def _count(ds, name: str, i: int) -> int:
    """Entry ``i`` of a count variable; 0 where a result file predates that kind (carried)."""
    return int(ds[name].values[i]) if name in ds else 0


def _read_gn(ds, res: IdentificationResult) -> None:
    nu = ds.nu.values
    limit = ds.chi2_per_nu_limit.values if "chi2_per_nu_limit" in ds else chi2_limit_per_nu(nu)
    for i, name in enumerate(str(b) for b in ds.block.values):
        c = float(ds.chi2_per_nu.values[i])
        res.blocks.append(
            {"name": name, "units": str(ds.block_units.values[i]), "chi2_per_nu": c,
             "limit": float(limit[i]), "misfit": bool(c > limit[i]),
             "rms": float(ds.residual_rms.values[i])}
        )  # fmt: skip
    res.counts = {
        k[2:]: int(ds[k].values) for k in ds.data_vars if k.startswith("n_") and ds[k].ndim == 0
    }
    if "step_label" in ds:
        keys = COUNT_KINDS
        for i in range(ds.sizes["step"]):
            phases = {}
            if "phase_step" in ds:
                for j in np.flatnonzero(ds.phase_step.values == i):
                    phases[str(ds.phase_name.values[j])] = {
                        **{k: _count(ds, f"phase_{k}", j) for k in keys},
                        "wall_time": float(ds.phase_wall_time.values[j]),
                    }
            res.steps.append(
                {"label": str(ds.step_label.values[i]), "stage": str(ds.step_stage.values[i]),
                 "chi2_before": float(ds.step_chi2_before.values[i]),
                 "chi2_after": float(ds.step_chi2_after.values[i]),
                 "wall_time": float(ds.step_wall_time.values[i]),
                 **{k: _count(ds, f"step_{k}", i) for k in keys}, "phases": phases}
            )  # fmt: skip
    _read_globals(ds, res)
    spec = json.loads(ds.attrs.get("spec", "{}") or "{}")
    res.case = str(spec.get("forward", {}).get("case", res.case))
    if "data_block" in ds:
        blk = ds.data_block.values
        for i, b in enumerate(res.blocks):
            sel = blk == i
            if b["name"].startswith("force:") and res.force is None:
                res.force = (ds.data_x.values[sel], ds.data_observed.values[sel],
                             ds.data_predicted.values[sel])  # fmt: skip
    for o in spec.get("observations", []):
        if o.get("kind") == "survey" and Path(o.get("path", "")).exists():
            from inverse.survey import read_survey

            sv = read_survey(o["path"], default_std=o.get("std") or 0.002)
            res.survey = [
                (float(sv.x[k]), str(sv.wire[k]), str(sv.quantity[k]), float(sv.value[k]),
                 float(sv.std[k]))
                for k in range(len(sv.x))
            ]  # fmt: skip


def _read_globals(ds, res: IdentificationResult) -> None:
    """The calibrated global parameters and the linearised bias of a GN result, if any."""
    if "global_estimate" in ds:
        for i, name in enumerate(str(n) for n in ds.calibrated.values):
            t = ds.global_true_value.values[i] if "global_true_value" in ds else np.nan
            res.globals_.append(
                {"name": name, "units": str(ds.calibrated_units.values[i]),
                 "estimate": float(ds.global_estimate.values[i]),
                 "std": float(ds.global_posterior_std.values[i]),
                 "prior": float(ds.global_prior_value.values[i]),
                 "prior_std": float(ds.global_prior_std.values[i]),
                 "identifiability": float(ds.global_identifiability.values[i]),
                 "truth": float(t) if np.isfinite(t) else None}
            )  # fmt: skip
    if "linearised_bias" in ds:
        b = np.abs(ds.linearised_bias.values)
        droppers = np.array([str(n).startswith("L_d.") for n in ds.parameter.values])
        if droppers.any():
            b = np.where(droppers[:, None], b, 0.0)
        for j, name in enumerate(str(n) for n in ds.global_parameter.values):
            i = int(np.argmax(b[:, j]))
            res.bias.append(
                {"name": name, "shift": float(b[i, j]),
                 "parameter": str(ds.parameter.values[i]),
                 "rel_std": float(ds.global_parameter_rel_std.values[j])}
            )  # fmt: skip


def _read_bo(ds, res: IdentificationResult) -> None:
    res.counts = {"simulations": int(ds.n_simulations)}
    sims = np.cumsum(ds.subproblem_n_simulations.values)
    errors = ds.subproblem_global_error.values
    res.error_history = (
        np.concatenate([[1], 1 + sims]).astype(float),
        np.concatenate([[float(ds.initial_error)], errors]),
    )
    x = ds.x.values
    res.sector = (float(ds.attrs.get("sector_x0", x[0])), float(ds.attrs.get("sector_x1", x[-1])))
    m = (x >= res.sector[0]) & (x <= res.sector[1])
    res.force = (x[m], ds.reference_force.values[m], ds.best_force.values[m])


@dataclass(frozen=True)
class GroupRow:
    """One parameter group's figures (mm; counts)."""

    group: str
    n: int
    rms_error: float | None
    max_error: float | None
    mean_std: float | None
    inside_95: int | None
    at_bound: int


def group_rows(res: IdentificationResult) -> list[GroupRow]:
    """Per group present (L_d, H_mw, H_sa, Y_sa): RMS and largest error (with a truth), mean
    posterior std and the truths inside the 95 % intervals (GN with a truth), estimates at a
    bound (within 1e-6 m)."""
    rows = []
    err = res.error
    for g in GROUPS:
        sel = res.groups == g
        if not sel.any():
            continue
        bound = (res.estimate[sel] <= res.lower[sel] + 1e-6) | (
            res.estimate[sel] >= res.upper[sel] - 1e-6
        )
        e = None if err is None else err[sel]
        s = None if res.std is None else res.std[sel]
        rows.append(
            GroupRow(
                g, int(sel.sum()),
                None if e is None else 1e3 * float(np.sqrt(np.mean(e**2))),
                None if e is None else 1e3 * float(np.max(np.abs(e))),
                None if s is None else 1e3 * float(np.mean(s)),
                None if e is None or s is None else int(np.sum(np.abs(e) <= Z95 * s)),
                int(bound.sum()),
            )
        )  # fmt: skip
    return rows


def _cell(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def report_text(res: IdentificationResult) -> str:
    """The report's tables as text."""
    lines = [f"{res.path}: {res.algorithm} on {res.case}, {len(res.names)} parameters"]
    lines.append(
        f"  {'group':<6}{'n':>5}{'RMS err (mm)':>14}{'max err (mm)':>14}{'mean std (mm)':>15}"
        f"{'inside 95 %':>13}{'at bound':>10}"
    )
    for r in group_rows(res):
        inside = "-" if r.inside_95 is None else f"{r.inside_95}/{r.n}"
        lines.append(
            f"  {r.group:<6}{r.n:>5}{_cell(r.rms_error, '.3f'):>14}{_cell(r.max_error, '.3f'):>14}"
            f"{_cell(r.mean_std, '.3f'):>15}{inside:>13}{r.at_bound:>10}"
        )
    if res.truth is None:
        lines.append("  (no truth: give the synthetic reference with --truth for the errors)")
    if res.globals_:
        lines.append(
            f"  {'global':<18}{'estimate':>12}{'std':>11}{'case':>12}{'identif.':>10}"
            f"{'record':>12}  units"
        )
        for g in res.globals_:
            true = "-" if g["truth"] is None else f"{g['truth']:.6g}"
            lines.append(
                f"  {g['name']:<18}{g['estimate']:>12.6g}{g['std']:>11.3g}{g['prior']:>12.6g}"
                f"{g['identifiability']:>10.2f}{true:>12}  {g['units']}"
            )
    if res.bias:
        lines.append("  linearised bias: largest dropper shift per prior std of a global parameter")
        for b in sorted(res.bias, key=lambda b: -b["shift"]):
            lines.append(
                f"  {b['name']:<18}(+{100 * b['rel_std']:.0f} %) {1e3 * b['shift']:8.3f} mm "
                f"at {b['parameter']}"
            )
    for b in res.blocks:
        flag = "  MISFIT" if b["misfit"] else ""
        lines.append(
            f"  block {b['name']}: chi2/nu {b['chi2_per_nu']:.3g} (99.9 % limit "
            f"{b['limit']:.3g}), residual RMS {b['rms']:.4g} {b['units']}{flag}"
        )
    if res.steps:
        lines.append(
            f"  {'step':<24}{'phase':<12}{'full':>6}{'restarted':>10}{'static':>8}"
            f"{'replayed':>9}{'carried':>8}{'wall (s)':>10}{'chi2 before':>13}{'chi2 after':>12}"
        )
        for r in res.steps:
            lines.append(
                f"  {r['label'][:23]:<24}{'(all)':<12}{r['full_runs']:>6}{r['restarted_runs']:>10}"
                f"{r['static_solves']:>8}{r['replayed']:>9}{r['carried']:>8}{r['wall_time']:>10.1f}"
                f"{r['chi2_before']:>13.5g}{r['chi2_after']:>12.5g}"
            )
            for ph, c in r["phases"].items():
                lines.append(
                    f"  {'':<24}{ph:<12}{c['full_runs']:>6}{c['restarted_runs']:>10}"
                    f"{c['static_solves']:>8}{c['replayed']:>9}{c['carried']:>8}"
                    f"{c['wall_time']:>10.1f}"
                )
    if res.error_history is not None:
        sims, err = res.error_history
        lines.append(f"  ErrorFc {err[0]:.3f} -> {err[-1]:.4f} N in {int(sims[-1])} simulations")
    if res.counts:
        lines.append("  counts: " + ", ".join(f"{k} {v}" for k, v in res.counts.items()))
    return "\n".join(lines)


def contact_wire_heights(
    case_name: str, names: list[str], thetas: list[np.ndarray], x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(len(thetas), 2, len(x)) static contact-wire heights (m) of each wire at ``x`` (m) for
    each geometry (the values of ``names``, m; the other parameters at the design), and the
    mast positions (m). One static solve per geometry, on this process."""
    from mpi4py import MPI

    from fem.case import load_case
    from fem.mesh import CONTACT_A, CONTACT_B
    from fem.model import discretize, wire_height_at
    from fem.static import form_find, solve_static
    from problem.parameters import layout_for, to_deviations

    case = load_case(case_name)
    model = discretize(case)
    design = form_find(model, MPI.COMM_SELF)
    layout = layout_for(case)
    index = {n: i for i, n in enumerate(layout.names)}
    out = np.empty((len(thetas), 2, x.size))
    for k, theta in enumerate(thetas):
        full = layout.zeros()
        for n, v in zip(names, theta, strict=True):
            full[index[n]] = v
        state = solve_static(model, design, to_deviations(case, layout, full), MPI.COMM_SELF)
        for w, wire in enumerate((CONTACT_A, CONTACT_B)):
            out[k, w] = wire_height_at(model, state.u, wire, x)
    return out, np.asarray(case.mast_x, dtype=float)


def posterior_samples(res: IdentificationResult, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` geometries (m) drawn from the Gaussian posterior of a GN result, clipped to the
    bounds; none for a BO result (no posterior)."""
    if res.std is None or n <= 0:
        return []
    import xarray as xr

    with xr.open_dataset(res.path) as ds:
        cov = ds.posterior_covariance.values
    draws = np.random.default_rng(seed).multivariate_normal(res.estimate, cov, size=n,
                                                             method="eigh")  # fmt: skip
    return list(np.clip(draws, res.lower, res.upper))
