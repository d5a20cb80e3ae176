"""Gauss-Newton on the finite-element model: the issue's verification, figures printed.

ca220-small, span 3's 16 droppers (independent per wire unless ``--draw paired``), through the
CLI's path (``problem.gn.build_gn`` + ``problem.gn.run_gn``, the ``[gn]`` config of
``--config`` over the GNConfig defaults). Synthetic references
and surveys are written to ``--work`` (kept, so that reruns reuse them). One core of a shared
machine: wall times noisy.

    python -m studies.gn_fe jacobian                 # columns vs full-run central differences
    python -m studies.gn_fe worth --seeds 3 1 2      # survey alone vs + force; calibration
    python -m studies.gn_fe demo-data --seeds 3 1 2  # the demo's data (survey at droppers 1 mm)
    python -m studies.gn_fe noise --seeds 1 2 3      # pure noise: chi2/nu of the design's force
    python -m studies.gn_fe nuisance --seeds 4       # shifted 0.3 m, stretched 0.2 %, +5 N
    python -m studies.gn_fe posterior --seeds 3 1 2  # posteriors at the worth runs' estimates
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

CASE, SPANS, F_MAX, N_MODES = "ca220-small", (3, 3), 30.0, None  # --case, --spans, --n-modes


def _setup(cache_dir):
    from mpi4py import MPI

    from problem.setup import build_setup
    from problem.spec import ForwardSpec

    if N_MODES is not None:
        fspec = ForwardSpec(CASE, n_modes=N_MODES, cache_dir=cache_dir)
    else:
        fspec = ForwardSpec(CASE, f_max=F_MAX, cache_dir=cache_dir)
    return fspec, build_setup(fspec, MPI.COMM_SELF)


def _reference(work: Path, setup, seed: int, noise: float, draw: str, survey: str, survey_std,
               survey_noise: bool = True, pure_noise: bool = False):  # fmt: skip
    """(reference.nc, survey.csv or None) of the as-built draw ``seed`` (cached in ``work``)."""
    from mpi4py import MPI

    from inverse.io import write_dataset_atomic
    from inverse.survey import write_survey_csv
    from problem.runs import simulate_geometry, synthesise, synthetic_survey

    tag = f"s{seed}-n{noise:g}-{draw}" + ("-pure" if pure_noise else "")
    ref = work / f"ref-{tag}.nc"
    if not ref.exists():
        if pure_noise:  # the design's own force plus noise
            from fem.signal import lowpass

            ds = simulate_geometry(setup, setup.layout_full.zeros(), MPI.COMM_SELF)
            rng = np.random.default_rng(seed + 1_000_003)
            raw = ds.contact_force.values + rng.normal(0.0, noise, ds.sizes["time"])
            ds["contact_force"] = ("time", raw, ds.contact_force.attrs)
            dt = float(ds.attrs["time_step_s"])
            cut = setup.case.simulation.filter_cutoff_hz
            ds["contact_force_filtered"] = ("time", lowpass(raw, dt, cut), ds.contact_force.attrs)
            ds.attrs["noise_std_N"] = float(noise)
        else:
            ds = synthesise(setup, MPI.COMM_SELF, seed=seed, noise_std=noise,
                            dropper_spans=f"{SPANS[0]}:{SPANS[1]}", dropper_draw=draw)  # fmt: skip
        write_dataset_atomic(ds, ref)
    if survey == "none":
        return ref, None
    sv_path = work / f"survey-{tag}-{survey.replace(':', '')}-{survey_std:g}-{survey_noise:d}.csv"
    if not sv_path.exists():
        import xarray as xr

        with xr.open_dataset(ref) as ds:
            theta = ds.true_parameters.values if "true_parameters" in ds else None
        if theta is None:
            theta = setup.layout_full.zeros()
        sv = synthetic_survey(setup, theta, survey, survey_std, seed, str(sv_path),
                              noise=survey_noise)  # fmt: skip
        write_survey_csv(sv_path, sv)
    return ref, sv_path


def _identify(fspec, ref, survey, config: dict, out: Path, use_force: bool = True):
    """One GN identification through the CLI's path; returns (result, GNSetup, wall s)."""
    from inverse.evaluator import SerialEvaluator
    from problem.gn import build_gn, run_gn
    from problem.spec import IdentificationSpec, Observation

    obs = [Observation("force", str(ref))] if use_force else []
    if survey is not None:
        obs.append(Observation("survey", str(survey)))
    gn = build_gn(IdentificationSpec(fspec, tuple(obs), "GN", spans=SPANS), force_std=None)
    t0 = time.perf_counter()
    res = run_gn(gn, SerialEvaluator(gn.forward_factory.build()), config, str(out))
    return res, gn, time.perf_counter() - t0


def _figures(res, gn, truth=None) -> dict:
    """Errors, std, coverage of the 95 % intervals (identifiability >= 0.5, not at a bound)."""
    from inverse.gn.parameters import pair_mean_and_difference

    truth = gn.truth if truth is None else truth
    par = gn.problem.parameters
    n = len(par)
    err, std = res.theta - truth, res.std[:n]
    ok = (res.identifiability[:n] >= 0.5) & ~res.at_bound[:n]
    pm, _ = pair_mean_and_difference(err, par.pairs)
    chi = {b: float(c) for b, c in zip(res.block_names, res.fit.chi2_per_nu, strict=True)}
    out = {
        "rms_error_mm": 1e3 * float(np.sqrt(np.mean(err**2))),
        "pair_mean_error_mm": 1e3 * float(np.sqrt(np.mean(pm**2))) if pm.size else float("nan"),
        "mean_std_mm": 1e3 * float(np.mean(std)),
        "n_calibrated": int(ok.sum()),
        "inside_95": int(np.sum(np.abs(err[ok]) <= 1.96 * std[ok])),
        "sq_err": float(np.sum(err[ok] ** 2)),
        "sq_std": float(np.sum(std[ok] ** 2)),
        "at_bound": int(res.at_bound[:n].sum()),
        "chi2_per_nu": chi,
        "accepted_steps": sum(w.accepted_steps for w in res.windows),
        "trial_steps": sum(w.accepted_steps + w.rejected_steps for w in res.windows),
        "counts": res.counts.to_dict(),
        "stages": [w.stage for w in res.windows],
        # e^T C^-1 e over all parameters: chi-square with n degrees of freedom if calibrated
        "mahalanobis": float(err @ np.linalg.solve(res.covariance[:n, :n], err)),
        "n": n,
    }
    trailing = 0  # rejected trials at the end of each window: how its last descent ended
    for w in res.windows:
        ok_steps = [bool(np.isfinite(h["rho"]) and h["rho"] > 1e-4) for h in w.history]
        while ok_steps and not ok_steps[-1]:
            ok_steps.pop()
            trailing += 1
    out["trailing_rejections"] = trailing
    # trials at a descent's first damping (lambda0, the window's first trial's: the first step
    # after a start, a swap or a multistart) and how many of them were rejected
    first = [h for w in res.windows for h in w.history if h["lambda"] == w.history[0]["lambda"]]
    out["rejected_first_trials"] = sum(
        1 for h in first if not (np.isfinite(h["rho"]) and h["rho"] > 1e-4)
    )
    out["first_trials"] = len(first)
    cv = res.curvature
    if cv is not None:  # the same figures for the Gauss-Newton (J^T J) Laplace posterior
        std_gn = np.sqrt(np.diag(cv.covariance_gauss_newton))[:n]
        out["gauss_newton"] = {
            "inside_95": int(np.sum(np.abs(err[ok]) <= 1.96 * std_gn[ok])),
            "sq_std": float(np.sum(std_gn[ok] ** 2)),
            "mahalanobis": float(err @ np.linalg.solve(cv.covariance_gauss_newton[:n, :n], err)),
            "curvature_ratio": [round(float(r), 3) for r in cv.ratio],
        }
    return out


def _row(label: str, f: dict, wall: float) -> str:
    chi = " / ".join(f"{v:.2f}" for v in f["chi2_per_nu"].values())
    c = f["counts"]
    return (
        f"| {label} | {f['rms_error_mm']:.3f} | {f['pair_mean_error_mm']:.3f} | "
        f"{f['mean_std_mm']:.3f} | {f['inside_95']}/{f['n_calibrated']} | "
        f"{np.sqrt(f['sq_err'] / max(f['sq_std'], 1e-30)):.2f} | {chi} | "
        f"{f['accepted_steps']}/{f['trial_steps']} | {c['full_runs']} + {c['restarted_runs']} "
        f"+ {c['static_solves']} | {wall:.0f} s |"
    )


HEAD = (
    "| run | RMS error (mm) | pair-mean error (mm) | mean posterior std (mm) | inside 95 % "
    "| RMS err / RMS std | chi2/nu per block | steps accepted | full + restarted runs + static "
    "solves | wall |\n|---|---|---|---|---|---|---|---|---|---|"
)


def _summary(rows: list[dict], label: str) -> None:
    inside = sum(f["inside_95"] for f in rows)
    n = sum(f["n_calibrated"] for f in rows)
    ratio = np.sqrt(sum(f["sq_err"] for f in rows) / max(sum(f["sq_std"] for f in rows), 1e-30))
    acc = sum(f["accepted_steps"] for f in rows) / max(1, sum(f["trial_steps"] for f in rows))
    rejected = sum(f["trial_steps"] - f["accepted_steps"] for f in rows)
    print(f"{label}: {rejected} rejected trial steps, {sum(f['trailing_rejections'] for f in rows)}"
          " of them at the end of a window (its last descent's stop), "
          f"{sum(f['rejected_first_trials'] for f in rows)} of "
          f"{sum(f['first_trials'] for f in rows)} trials at lambda0 rejected")  # fmt: skip
    maha = sum(f["mahalanobis"] for f in rows)
    dof = sum(f["n"] for f in rows)
    print(
        f"{label}: sum of e^T C^-1 e {maha:.1f} for {dof} parameters (calibrated: {dof} "
        f"+- {np.sqrt(2 * dof):.1f}); per run " + ", ".join(f"{f['mahalanobis']:.1f}" for f in rows)
    )
    gn = [f["gauss_newton"] for f in rows if "gauss_newton" in f]
    if len(gn) == len(rows) and rows:
        gi = sum(g["inside_95"] for g in gn)
        gr = np.sqrt(sum(f["sq_err"] for f in rows) / max(sum(g["sq_std"] for g in gn), 1e-30))
        print(
            f"{label}, J^T J Laplace posterior (before the measured curvature): {gi} of {n} "
            f"inside the 95 % intervals ({gi / max(n, 1):.0%}); RMS error / RMS std {gr:.2f}; "
            f"sum of e^T C^-1 e {sum(g['mahalanobis'] for g in gn):.1f}; curvature ratios "
            + "; ".join(str(g["curvature_ratio"]) for g in gn)
        )
    print(
        f"{label}: {inside} of {n} truths inside the 95 % intervals ({inside / max(n, 1):.0%}); "
        f"RMS error / RMS std {ratio:.2f}; steps accepted {acc:.0%}; mean RMS error "
        f"{np.mean([f['rms_error_mm'] for f in rows]):.3f} mm, mean posterior std "
        f"{np.mean([f['mean_std_mm'] for f in rows]):.3f} mm"
    )


def cmd_worth(args, config) -> None:
    fspec, setup = _setup(args.cache_dir)
    work = Path(args.work)
    alone, both = [], []
    print(HEAD)
    for seed in args.seeds:
        ref, sv = _reference(work, setup, seed, args.force_std, args.draw, args.survey,
                             args.survey_std)  # fmt: skip
        res, gn, wall = _identify(fspec, ref, sv, config, work / f"gn-alone-{seed}.nc", False)
        truth = gn.truth if gn.truth is not None else _truth_of(ref, gn)
        f = _figures(res, gn, truth)
        alone.append(f)
        print(_row(f"seed {seed}, survey {args.survey} alone", f, wall), flush=True)
        res, gn, wall = _identify(fspec, ref, sv, config, work / f"gn-both-{seed}.nc")
        f = _figures(res, gn)
        both.append(f)
        print(_row(f"seed {seed}, survey + force {args.force_std:g} N", f, wall), flush=True)
    _summary(alone, "survey alone")
    _summary(both, "survey + force")
    ea = np.mean([f["rms_error_mm"] for f in alone])
    eb = np.mean([f["rms_error_mm"] for f in both])
    sa = np.mean([f["mean_std_mm"] for f in alone])
    sb = np.mean([f["mean_std_mm"] for f in both])
    print(f"force worth: RMS error {eb:.3f} / {ea:.3f} mm = {eb / ea:.3f}; mean posterior std "
          f"{sb:.3f} / {sa:.3f} mm = {sb / sa:.3f} (criterion: each <= 0.5)")  # fmt: skip


def _truth_of(ref, gn):
    from problem.record_header import read_record_header

    return read_record_header(str(ref)).true_theta(gn.layout)


def cmd_demo_data(args, config) -> None:
    fspec, setup = _setup(args.cache_dir)
    work = Path(args.work)
    rows = []
    print(HEAD)
    for seed in args.seeds:
        ref, sv = _reference(work, setup, seed, args.force_std, args.draw, "droppers", 1e-3)
        res, gn, wall = _identify(fspec, ref, sv, config, work / f"gn-demo-{seed}.nc")
        f = _figures(res, gn)
        rows.append(f)
        print(_row(f"seed {seed}, survey droppers 1 mm + force {args.force_std:g} N", f, wall))
    _summary(rows, "demo data")


def cmd_noise(args, config) -> None:
    fspec, setup = _setup(args.cache_dir)
    work = Path(args.work)
    chis = []
    for seed in args.seeds:
        ref, _ = _reference(work, setup, seed, args.force_std, args.draw, "none", None,
                            pure_noise=True)  # fmt: skip
        res, gn, wall = _identify(fspec, ref, None, config, work / f"gn-noise-{seed}.nc")
        f = _figures(res, gn, np.zeros(len(gn.problem.parameters)))
        c = next(iter(f["chi2_per_nu"].values()))
        chis.append(c)
        cv = res.curvature
        hess = (
            ""
            if cv is None
            else f"measured Hessian: lowest eigenvalue "
            f"{cv.min_eigenvalue:.3g}, {cv.prior_directions} direction(s) at the prior, "
        )
        print(f"seed {seed}: pure noise {args.force_std:g} N raw, force chi2/nu {c:.3f}, "
              f"RMS estimate {f['rms_error_mm']:.3f} mm, mean std {f['mean_std_mm']:.3f} mm, "
              f"{hess}counts {f['counts']}, {wall:.0f} s", flush=True)  # fmt: skip
    print(f"pure noise: chi2/nu mean {np.mean(chis):.3f} ({min(chis):.3f}..{max(chis):.3f})")


def _misaligned(work: Path, setup, seed: int, noise: float, draw: str,
                shift: float, stretch: float, offset: float) -> Path:  # fmt: skip
    """The record of ``_reference(seed)`` as a misaligned measuring car would write it: a
    feature the model has at x appears at ``anchor + (1 + stretch)(x - anchor) + shift``
    (anchor: the sector's centre), the force is ``offset`` N higher; the same noise draw."""
    import xarray as xr

    from fem.signal import lowpass
    from inverse.io import write_dataset_atomic
    from inverse.nuisance import model_positions

    out = work / f"ref-s{seed}-n{noise:g}-{draw}-shift{shift:g}-stretch{stretch:g}-off{offset:g}.nc"
    if out.exists():
        return out
    clean, _ = _reference(work, setup, seed, 0.0, draw, "none", None)
    with xr.open_dataset(clean) as ds:
        ds = ds.load()
    dt = float(ds.attrs["time_step_s"])
    cut = setup.case.simulation.filter_cutoff_hz
    rng = np.random.default_rng(seed + 1_000_003)  # the draw of _reference's noisy record
    n = ds.sizes["time"]
    raw_noise = rng.normal(0.0, noise, n)
    x = ds.x.values
    a0, a1 = (float(v) for v in ds.attrs["analysis_sector_m"])
    xm = model_positions(x, shift, stretch, 0.5 * (a0 + a1))
    raw = np.interp(xm, x, ds.contact_force.values) + offset + raw_noise
    filt = np.interp(xm, x, lowpass(ds.contact_force.values, dt, cut)) + offset
    ds["contact_force"] = ("time", raw, ds.contact_force.attrs)
    ds["contact_force_filtered"] = (
        "time", filt + lowpass(raw_noise, dt, cut), ds.contact_force_filtered.attrs,
    )  # fmt: skip
    ds.attrs.update(noise_std_N=float(noise), misalignment=f"shift {shift} m, stretch "
                    f"{stretch}, offset {offset} N")  # fmt: skip
    write_dataset_atomic(ds, out)
    return out


def cmd_nuisance(args, config) -> None:
    """A record shifted 0.3 m, stretched 0.2 %, offset 5 N (same noise draw) against the
    aligned record: nuisances back within 2 sigma, the same dropper errors."""
    fspec, setup = _setup(args.cache_dir)
    work = Path(args.work)
    shift, stretch, offset = 0.3, 0.002, 5.0
    print(HEAD)
    for seed in args.seeds:
        ref, sv = _reference(work, setup, seed, args.force_std, args.draw, args.survey,
                             args.survey_std)  # fmt: skip
        res_a, gn, wall_a = _identify(fspec, ref, sv, config, work / f"gn-both-{seed}.nc")
        fa = _figures(res_a, gn)
        print(_row(f"seed {seed}, aligned record", fa, wall_a), flush=True)
        mis = _misaligned(work, setup, seed, args.force_std, args.draw, shift, stretch, offset)
        res_m, gn_m, wall_m = _identify(fspec, mis, sv, config, work / f"gn-mis-{seed}.nc")
        fm = _figures(res_m, gn_m, gn.truth)
        print(_row(f"seed {seed}, shifted {shift} m, stretched {stretch:.1%}, +{offset} N", fm,
                   wall_m), flush=True)  # fmt: skip
        n = len(gn.problem.parameters)
        for k, (name, true) in enumerate(zip(("offset", "shift", "stretch"),
                                             (offset, shift, stretch), strict=True)):  # fmt: skip
            est, std = float(res_m.nuisance[k]), float(res_m.std[n + k])
            print(f"  {name}: {est:.5g} +- {std:.2g} (true {true:g}; {abs(est - true) / std:.2f}"
                  f" sigma); aligned record: {float(res_a.nuisance[k]):.3g} +- "
                  f"{float(res_a.std[n + k]):.2g}")  # fmt: skip
        d = 1e3 * np.sqrt(np.mean((res_m.theta - res_a.theta) ** 2))
        print(f"  dropper RMS error {fm['rms_error_mm']:.3f} mm (aligned {fa['rms_error_mm']:.3f}"
              f" mm); RMS difference of the two estimates {d:.3f} mm against a mean posterior std"
              f" {fa['mean_std_mm']:.3f} mm")  # fmt: skip


def cmd_posterior(args, config) -> None:
    """At the estimates of ``worth``'s runs (``gn-both-SEED.nc`` in ``--work``), the posterior
    three ways: Gauss-Newton's J^T J; the Hessian of Phi measured in the span of the 4 weakest
    directions (``curvature_directions = 4``, ``hessian_max_variables = 0``: 8 Jacobians); the
    Hessian measured in every direction (``hessian_max_variables``: 2 Jacobians per variable).
    Also Phi on the line from the estimate to the truth against J^T J's quadratic."""
    import xarray as xr

    from inverse.evaluator import SerialEvaluator
    from inverse.gn.config import GNConfig
    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator
    from problem.gn import build_gn, gn_run_config
    from problem.spec import IdentificationSpec, Observation

    fspec, setup = _setup(args.cache_dir)
    work = Path(args.work)
    base = gn_run_config(config).to_dict()
    variants = {
        "directions-4": GNConfig(**{**base, "curvature_directions": 4, "hessian_max_variables": 0}),
        "hessian": GNConfig(**{**base, "hessian_max_variables": 10_000}),
    }
    tot: dict[str, list] = {"gauss-newton": [], **{k: [] for k in variants}}
    for seed in args.seeds:
        ref, sv = _reference(work, setup, seed, args.force_std, args.draw, args.survey,
                             args.survey_std)  # fmt: skip
        obs = (Observation("force", str(ref)), Observation("survey", str(sv)))
        gn = build_gn(IdentificationSpec(fspec, obs, "GN", spans=SPANS))
        with xr.open_dataset(work / f"gn-both-{seed}.nc") as ds:
            n = len(gn.problem.parameters)
            theta, q = ds.estimate.values[:n].copy(), ds.nuisance_estimate.values.copy()
            ok = ds.identifiability.values[:n] >= 0.5
        ev = ReplayingEvaluator(SerialEvaluator(gn.forward_factory.build()))
        t0 = time.perf_counter()
        covs, ratios = {}, {}
        for label, cfg in variants.items():
            win = Window(gn.problem, ev, cfg, np.arange(n))
            (s0,) = win.full_runs([theta], [q])
            J = win.jacobian(s0)
            covs[label], cv = win.posterior(s0, J)
            ratios[label] = np.round(cv.ratio[:4], 2).tolist()
        covs = {"gauss-newton": cv.covariance_gauss_newton, **covs}
        sc = win.scale
        js = J * sc
        h_gn = js.T @ js + np.eye(sc.size)
        e = theta - gn.truth
        line = []
        for t in (0.25, 0.5, 0.75, 1.0):
            (st,) = win.full_runs([theta - t * e], [q])
            line.append(st.objective - s0.objective)
        quad = float((e / sc[:n]) @ h_gn[:n, :n] @ (e / sc[:n]))
        wall = time.perf_counter() - t0
        print(
            f"seed {seed}: measured / J^T J curvature along the 4 weakest directions {ratios}; "
            f"Phi from the estimate towards the truth at "
            f"t = 0.25, 0.5, 0.75, 1: {', '.join(f'{v:.2f}' for v in line)} (J^T J quadratic: "
            f"{', '.join(f'{quad * t * t:.1f}' for t in (0.25, 0.5, 0.75, 1.0))}); {wall:.0f} s"
        )
        for label, cov in covs.items():
            std = np.sqrt(np.diag(cov))[:n]
            f = (int(np.sum(np.abs(e[ok]) <= 1.96 * std[ok])), int(ok.sum()),
                 float(np.sum(e[ok] ** 2)), float(np.sum(std[ok] ** 2)),
                 float(e @ np.linalg.solve(cov[:n, :n], e)))  # fmt: skip
            tot[label].append(f)
            print(
                f"  {label}: {f[0]}/{f[1]} inside the 95 % intervals, RMS std "
                f"{1e3 * np.sqrt(np.mean(std**2)):.3f} mm, e^T C^-1 e {f[4]:.1f} for {n}"
            )
    for label, rows in tot.items():
        a = np.array(rows, dtype=float).sum(axis=0)
        print(f"{label}: {a[0]:.0f} of {a[1]:.0f} inside the 95 % intervals ({a[0] / a[1]:.0%}); "
              f"RMS error / RMS std {np.sqrt(a[2] / a[3]):.2f}; sum of e^T C^-1 e {a[4]:.1f} for "
              f"{len(rows) * n} parameters")  # fmt: skip


def _force_only_gn(args):
    """The GN setup of the force record of the first seed's as-built draw (no survey)."""
    from problem.gn import build_gn
    from problem.spec import IdentificationSpec, Observation

    fspec, setup = _setup(args.cache_dir)
    ref, _ = _reference(Path(args.work), setup, args.seeds[0], args.force_std, args.draw, "none",
                        None)  # fmt: skip
    return build_gn(IdentificationSpec(fspec, (Observation("force", str(ref)),), "GN", spans=SPANS))


def _central_columns(ev, theta: np.ndarray, h: float, value) -> list[np.ndarray]:
    """Full-run central differences (float64 rows, step ``h`` m) of ``value(result)`` for
    every parameter of ``theta``."""
    from inverse.evaluator import EvalRequest

    cols = []
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        rp, rm = ev.map([EvalRequest(tp, jacobian=True), EvalRequest(tm, jacobian=True)])
        cols.append((value(rp) - value(rm)) / (2 * h))
    return cols


def cmd_jacobian(args, config) -> None:
    """Columns as GN computes them (restart variants) against full-run central differences."""
    from inverse.evaluator import SerialEvaluator
    from inverse.gn.config import GNConfig
    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator

    gn = _force_only_gn(args)
    par, obs = gn.problem.parameters, gn.problem.observations
    n = len(par)
    ev = ReplayingEvaluator(SerialEvaluator(gn.forward_factory.build()))
    q0 = obs.initial_nuisance()
    variants = [
        {"column_margin": None},
        {"column_margin": 60.0},
        {"column_margin": 20.0},
        {"column_margin": 5.0},
        {"column_margin": 30.0, "restart_per": "parameter"},
        {"column_margin": 5.0, "restart_per": "parameter"},
    ]
    h = GNConfig().fd_step
    print("| point | columns | max rel. error (norm) | median | runs |\n|---|---|---|---|---|")
    for label, theta in (("truth", gn.truth), ("design", np.zeros(n))):
        cols = _central_columns(ev, theta, h, lambda r: obs.predict(r, q0))
        jc = obs.whiten(np.column_stack(cols))
        for v in variants:
            win = Window(gn.problem, ev, GNConfig(**v), np.arange(n))
            (s,) = win.full_runs([theta], [q0])
            j = win.jacobian(s)[:, :n]
            rel = np.linalg.norm(j - jc, axis=0) / np.linalg.norm(jc, axis=0)
            print(f"| {label} | {json.dumps(v)} | {rel.max():.3g} | {np.median(rel):.3g} | "
                  f"{n} |", flush=True)  # fmt: skip


def cmd_locality(args, config) -> None:
    """Where a dropper's full-run column lives along the track, and what a restart misses.

    Per column (central differences of full runs, float64 rows, the filtered force on its
    sample grid): the share of its squared norm ahead of the restart point (span start - m:
    what a restart must leave out, the static spill upstream) and behind the truncation point
    (x + L: what a truncated column leaves out); then restarted forward differences compared
    with the full-run column on the rows behind the restart only (the hand-over of state)."""
    from inverse.evaluator import EvalRequest, SerialEvaluator

    gn = _force_only_gn(args)
    par = gn.problem.parameters
    fwd = gn.forward_factory.build()
    ev = SerialEvaluator(fwd)
    x = fwd.x_grid
    n, h = len(par), 2e-4
    margins = (0.0, 10.0, 20.0, 40.0)
    lengths = tuple(L for L in (20.0, 40.0, 60.0, 120.0, 180.0) if par.x.max() + L < x[-1])
    print(f"grid {x[0]:.1f}-{x[-1]:.1f} m; span {SPANS} from {par.x.min():.1f} m; "
          f"central differences {1e3 * h:g} mm")  # fmt: skip
    head = " | ".join([f"ahead of span - {m:g} m" for m in margins]
                      + [f"behind x + {L:g} m" for L in lengths])  # fmt: skip
    x0 = par.x[par.span == par.span[0]].min()  # m, the span's first parameter
    for label, theta in (("truth", gn.truth), ("design", np.zeros(n))):
        base = ev.map([EvalRequest(theta.copy(), jacobian=True)])[0].force
        cols = _central_columns(ev, theta, h, lambda r: r.force)
        print(f"\n{label}: share of each column's squared norm (max / median over {n} columns)")
        print(f"| column norm (N/m RMS) | {head} |\n|---" + "|---" * (len(margins) + len(lengths))
              + "|")  # fmt: skip
        shares = []
        for i, c in enumerate(cols):
            tot = float(c @ c)
            row = [float(c[x < x0 - m] @ c[x < x0 - m]) / tot for m in margins]
            row += [float(c[x >= par.x[i] + L] @ c[x >= par.x[i] + L]) / tot for L in lengths]
            shares.append(row)
        shares = np.array(shares)
        norms = np.array([np.sqrt(np.mean(c**2)) for c in cols])
        print(f"| {norms.min():.3g}-{norms.max():.3g} | "
              + " | ".join(f"{a:.3g} / {b:.3g}" for a, b in zip(shares.max(0),
                           np.median(shares, 0), strict=True)) + " |")  # fmt: skip
        print(
            "restarted forward differences (restart = span start - m) against the full-run "
            "column: relative error of the norm on the rows behind the restart | ahead of it"
        )
        for m in (10.0, 20.0, 40.0):
            xr = float(x0 - m)
            if xr <= x[0] + 1.0:
                continue
            reqs = []
            for i in range(n):
                tp = theta.copy()
                tp[i] += h
                reqs.append(EvalRequest(tp, xr, theta.copy(), None, False, True))
            behind, ahead = [], []
            b = x >= xr
            for c, r in zip(cols, ev.map(reqs), strict=True):
                cr = (r.force - base) / h
                behind.append(np.linalg.norm((cr - c)[b]) / np.linalg.norm(c))
                ahead.append(np.linalg.norm((cr - c)[~b]) / np.linalg.norm(c))
            print(
                f"  m = {m:g} m: behind max {max(behind):.3g} median {np.median(behind):.3g}"
                f" | ahead max {max(ahead):.3g} median {np.median(ahead):.3g}",
                flush=True,
            )


def main() -> None:
    global CASE, SPANS, N_MODES
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "what",
        choices=("jacobian", "locality", "worth", "demo-data", "noise", "nuisance", "posterior"),
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 1, 2])
    ap.add_argument("--config", default=None, help="TOML file with a [gn] table")
    ap.add_argument("--force-std", type=float, default=2.0, help="N, raw force noise")
    ap.add_argument("--survey", default="masts+midspan")
    ap.add_argument("--survey-std", type=float, default=2e-3, help="m")
    ap.add_argument("--draw", default="independent", choices=("independent", "paired"))
    ap.add_argument("--work", default="out/gn-fe", help="folder of references and results")
    ap.add_argument("--cache-dir", default=None, help="modal basis cache (default: ~/.cache)")
    ap.add_argument("--case", default=CASE, help="case of every subcommand (default ca220-small)")
    ap.add_argument("--spans", default=f"{SPANS[0]}:{SPANS[1]}", help="A:B, the spans identified")
    ap.add_argument("--n-modes", type=int, default=None, help=f"modes (default: below {F_MAX} Hz)")
    args = ap.parse_args()
    CASE, N_MODES = args.case, args.n_modes
    SPANS = tuple(int(v) for v in args.spans.split(":"))
    from problem.spec import default_cache_dir

    args.cache_dir = args.cache_dir or default_cache_dir()
    Path(args.work).mkdir(parents=True, exist_ok=True)
    config = {}
    if args.config:
        import tomllib

        config = tomllib.loads(Path(args.config).read_text())
    from inverse.gn.config import GNConfig

    print(f"[gn] {json.dumps(config.get('gn', {}))} over {GNConfig().to_dict()}")
    {"jacobian": cmd_jacobian, "locality": cmd_locality, "worth": cmd_worth,
     "demo-data": cmd_demo_data, "noise": cmd_noise, "nuisance": cmd_nuisance,
     "posterior": cmd_posterior}[args.what](args, config)  # fmt: skip


if __name__ == "__main__":
    main()
