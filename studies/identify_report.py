"""Per parameter group (L_d, H_mw, H_sa, Y_sa): the figures of an identification against its
truth, from ``identify.nc`` files (GN or BO) of a synthetic reference.

    python -m studies.identify_report gn-ds2.nc [a4.nc ...] [--truth ref.nc] [--stages]

Prints, per file and group: RMS error (mm), mean posterior std (mm), how many truths lie inside
the 95 % intervals (GN: parameters with identifiability >= 0.5 and not at a bound), the number
at a bound, beside the design's RMS error (every estimate 0: not identifying at all); then the
RMS errors of the dropper pairs' means and half-differences, chi2/nu per data block and the
simulation counts; for BO, ErrorFc before and after. BO results carry no truth: ``--truth``
names the synthetic reference whose ``true_parameters`` they are compared with.

``--stages`` (GN) adds the per-group RMS error at the end of each stage (static, each
continuation cutoff, the full band), read from the run's journals beside the file
(``<stem>.gn-journal``): a window's first evaluation is at its start, which is where the window
before it ended. With ``--reference ref.nc`` (the record the run fitted, on the model's time
grid) it adds the force misfit there: RMS (N) over the analysis sector of the simulated force
low-passed like the record minus the record's filtered force (the paper's ErrorFc).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import xarray as xr

from inverse.gn.parameters import pair_mean_and_difference, twin_pairs
from problem.report import read_truth

GROUPS = ("L_d", "H_mw", "H_sa", "Y_sa")


def _kind(name: str) -> str:
    return name.split(".")[0]


def _groups(names: list[str]) -> dict[str, np.ndarray]:
    """The boolean mask of each parameter group present in ``names``, in GROUPS order."""
    masks = {g: np.array([_kind(n) == g for n in names]) for g in GROUPS}
    return {g: m for g, m in masks.items() if m.any()}


def _truth(ds: xr.Dataset, path: str, names: list[str], truth_file: str | None) -> np.ndarray:
    """True values of ``names``: the file's ``true_value`` (GN), else the synthetic reference's
    ``true_parameters`` (``--truth ref.nc``; BO results do not carry them)."""
    if "true_value" in ds:
        return ds.true_value.values
    if truth_file is None:
        raise SystemExit(f"{path}: true_value: missing (give the synthetic reference: --truth)")
    return read_truth(truth_file, names)


def _pair_errors(names: list[str], err: np.ndarray) -> tuple[float, float]:
    """RMS (mm) of the pair-mean and half-difference errors of the droppers' twin pairs."""
    pairs = [(i, j) for i, j in twin_pairs(names) if _kind(names[i]) == "L_d"]
    mean, diff = pair_mean_and_difference(err, pairs)
    return 1e3 * float(np.sqrt(np.mean(mean**2))), 1e3 * float(np.sqrt(np.mean((diff / 2) ** 2)))


def report(path: str, ds: xr.Dataset, truth_file: str | None = None) -> list[str]:
    """The figures of the result ``ds`` (read from ``path``)."""
    names = [str(v) for v in ds.parameter.values]
    truth = _truth(ds, path, names, truth_file)
    est = ds.estimate.values
    std = ds.posterior_std.values if "posterior_std" in ds else np.full(est.shape, np.nan)
    ident = ds.identifiability.values if "identifiability" in ds else np.ones(est.shape)
    if "at_bound" in ds:
        bound = ds.at_bound.values.astype(bool)
    elif "lower_bound" in ds:  # BO
        bound = (est <= ds.lower_bound.values) | (est >= ds.upper_bound.values)
    else:
        bound = np.zeros(est.shape, bool)
    lines = [f"{path} ({ds.attrs.get('algorithm', '?')}):",
             "| group | n | RMS error (mm) | design RMS (mm) | mean posterior std (mm) "
             "| inside 95 % | at a bound |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for g, sel in _groups(names).items():
        err = est[sel] - truth[sel]
        ok = (ident[sel] >= 0.5) & ~bound[sel] & np.isfinite(std[sel])
        inside = int(np.sum(np.abs(err[ok]) <= 1.96 * std[sel][ok]))
        has_std = bool(np.isfinite(std[sel]).any())  # BO reports no uncertainty
        mean_std = f"{1e3 * np.nanmean(std[sel]):.3f}" if has_std else "–"
        lines.append(
            f"| {g} | {sel.sum()} | {1e3 * np.sqrt(np.mean(err**2)):.3f} | "
            f"{1e3 * np.sqrt(np.mean(truth[sel] ** 2)):.3f} | {mean_std} | "
            f"{f'{inside}/{ok.sum()}' if has_std else '–'} | {int(bound[sel].sum())} |"
        )
    if any(_kind(n) == "L_d" for n in names):
        pm, hd = _pair_errors(names, est - truth)
        lines.append(f"dropper pairs: mean {pm:.3f} mm, half-difference {hd:.3f} mm RMS error")
    if "subproblem_global_error" in ds:  # BO: the paper's ErrorFc, and the simulations
        lines.append(f"ErrorFc: {float(ds.initial_error):.2f} -> "
                     f"{float(ds.subproblem_global_error.values[-1]):.2f} N; simulations "
                     f"{int(ds.attrs['n_evaluations'])}")  # fmt: skip
    if "chi2_per_nu" in ds:
        blocks = [str(b) for b in ds.block.values]
        chi = ", ".join(f"{b}: {v:.3g}" for b, v in zip(blocks, ds.chi2_per_nu.values, strict=True))
        lines.append(f"chi2/nu: {chi}")
    counts = {k: int(ds[k]) for k in ("n_full_runs", "n_restarted_runs", "n_static_solves")
              if k in ds}  # fmt: skip
    if counts:
        lines.append("simulations: " + ", ".join(f"{k[2:]} {v}" for k, v in counts.items()))
    if "accepted_fraction" in ds:
        lines.append(f"steps accepted: {float(ds.accepted_fraction):.0%}")
    if "curvature_prior_directions" in ds:  # GN: where the measured posterior is not Laplace's
        lines.append(f"measured Hessian: lowest eigenvalue {float(ds.curvature_min_eigenvalue):.3g}"
                     f" (1 = the prior's), {int(ds.curvature_prior_directions)} direction(s) at "
                     "the prior")  # fmt: skip
    return lines


def _errors(groups: dict[str, np.ndarray], theta: np.ndarray, truth: np.ndarray) -> str:
    return " | ".join(
        f"{1e3 * np.sqrt(np.mean((theta[sel] - truth[sel]) ** 2)):.1f}" for sel in groups.values()
    )


def _force_misfit(row: dict, ref: xr.Dataset, reference: str) -> str:
    """RMS (N) of the window start's filtered force minus the record's (``ref``, read from
    ``reference``), in its sector."""
    from fem.signal import lowpass
    from inverse.replay import decode_standalone

    try:
        force = decode_standalone(row["force"])
    except ValueError as e:
        raise SystemExit(f"--reference: a window's first run: {e}") from None
    if force.size != ref.sizes["time"]:
        raise SystemExit(f"{reference}: time: {ref.sizes['time']} samples, the run has "
                         f"{force.size} (not the model's grid)")  # fmt: skip
    a, b = (float(v) for v in ref.attrs["analysis_sector_m"])
    x = ref.x.values
    sel = (x >= a) & (x <= b)
    dt = float(ref.attrs["time_step_s"])
    cut = float(ref.contact_force_filtered.attrs.get("cutoff_hz", 20.0))
    d = lowpass(force, dt, cut)[sel] - ref.contact_force_filtered.values[sel]
    return f" {np.sqrt(np.mean(d**2)):.2f} |"


def stage_report(path: str, ds: xr.Dataset, reference: str | None = None) -> list[str]:
    """Per-group RMS error (mm) at the end of each stage of the GN run ``ds`` (read from
    ``path``), from its journals; with ``reference``, the force misfit (N RMS) there too."""
    ref = None
    if reference is not None:
        with xr.open_dataset(reference) as r:
            ref = r.load()
    names = [str(v) for v in ds.parameter.values]
    groups = _groups(names)
    truth, est = ds.true_value.values, ds.estimate.values
    folder = Path(path).with_suffix(".gn-journal")
    key = str(ds.attrs["run_key"])[:16]
    stages = [str(v) for v in ds.window_stage.values]
    parts, seen = [], {}
    for st in stages:  # journal part of each window: static-w0, lowpass-2Hz-w3, w5, ...
        k = seen[st] = seen.get(st, -1) + 1
        parts.append(f"w{k}" if st == "all" else f"{st}-w{k}")
    starts, rows = [], []
    for part in parts:
        f = folder / f"gn-{key}-{part}.jsonl"
        if not f.exists():
            raise SystemExit(f"{f}: missing (the run's journals are needed for --stages)")
        with open(f) as fh:
            fh.readline()  # header
            rows.append(json.loads(fh.readline()))
            starts.append(np.array(rows[-1]["theta"]))
    force = " force misfit (N) |" if reference else ""
    lines = [f"{path}: RMS error (mm) at the end of each stage",
             "| after | " + " | ".join(groups) + " |" + force,
             "|---|" + "---|" * (len(groups) + bool(reference)),
             f"| design | {_errors(groups, np.zeros_like(truth), truth)} |"
             + (" – |" if reference else "")]  # fmt: skip
    ends = starts[1:] + [est]
    final = folder / f"gn-{key}-final.jsonl"  # the joint posterior's first run: at the estimate
    if reference and final.exists():
        with open(final) as fh:
            fh.readline()
            rows.append(json.loads(fh.readline()))
    for i, st in enumerate(stages):
        if i + 1 == len(stages) or stages[i + 1] != st:  # the stage's last window
            misfit = ""
            if reference:
                misfit = _force_misfit(rows[i + 1], ref, reference) if i + 1 < len(rows) else " – |"
            lines.append(f"| {st} | {_errors(groups, ends[i], truth)} |{misfit}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", help="identify.nc files")
    ap.add_argument("--truth", default=None, help="synthetic reference (for BO results)")
    ap.add_argument("--stages", action="store_true", help="GN: errors after each stage")
    ap.add_argument("--reference", default=None, help="with --stages: the record, for the force")
    args = ap.parse_args()
    for f in [*args.files, args.truth, args.reference]:
        if f is not None and not Path(f).is_file():
            raise SystemExit(f"{f}: no such file")
    for f in args.files:
        with xr.open_dataset(f) as ds:
            ds = ds.load()
        print("\n".join(report(f, ds, args.truth)))
        if args.stages:
            print("\n".join(stage_report(f, ds, args.reference)))


if __name__ == "__main__":
    main()
