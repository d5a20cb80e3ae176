"""``catenary demo``: ca220-small — a noisy synthetic as-built record and survey, Gauss-Newton
identification of span 3's 16 droppers, the table of true vs recovered +- 2 sigma with the
identifiability, what the force alone would tell (linearised at the solution), the plots."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from catenary.commands.arguments import ranged
from catenary.commands.common import world
from catenary.commands.identify import run_identify
from catenary.commands.plot import plot_file
from inverse.io import write_dataset_atomic
from inverse.posterior import identifiability, laplace_covariance
from inverse.survey import write_survey_csv
from problem.runs import synthesise, synthetic_survey
from problem.setup import build_setup
from problem.spec import ForwardSpec, IdentificationSpec, Observation, default_cache_dir

# over the GNConfig defaults: a survey at every dropper brings the static stage into the
# force's basin (0.3 mm), so the frequency continuation is not needed here
DEMO_CONFIG = {"gn": {"max_iterations": 8, "cutoffs": []}}


def add_parser(sub) -> None:
    s = sub.add_parser("demo", help="synthesise + identify span 3 of ca220-small (GN), plots")
    s.add_argument("--out", default="out/demo", help="output folder")
    s.add_argument(
        "--seed",
        type=ranged(">= 0", integer=True),
        default=3,
        help="seed of the reference's droppers",
    )
    s.add_argument(
        "--force-std", type=ranged("> 0", "N"), default=2.0, help="N, raw force noise std"
    )
    s.add_argument("--survey", default="droppers", help="survey plan (droppers, masts, ...)")
    s.add_argument(
        "--survey-std", type=ranged("> 0", "m"), default=1e-3, help="m, survey noise std"
    )
    s.add_argument("--f-max", type=ranged("> 0", "Hz"), default=30.0, help="Hz, modes below")
    s.add_argument("--cache-dir", default=None, help="modal basis cache folder")
    s.set_defaults(func=run)


def run(args) -> int:
    from mpi4py import MPI

    comm = world()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    fspec = ForwardSpec(
        "ca220-small", f_max=args.f_max, cache_dir=args.cache_dir or default_cache_dir(),
        petsc_options=tuple(args.petsc_options),
    )  # fmt: skip
    setup = build_setup(fspec, comm)
    ref = synthesise(setup, comm, seed=args.seed, noise_std=args.force_std, dropper_spans="3:3")
    if ref is None:
        return 0
    ref_path, survey_path = out / "reference.nc", out / "survey.csv"
    write_dataset_atomic(ref, ref_path)
    sv = synthetic_survey(setup, ref.true_parameters.values, args.survey, args.survey_std,
                          args.seed, str(survey_path))  # fmt: skip
    write_survey_csv(survey_path, sv)
    print(
        f"[demo] reference: ca220-small, seed {args.seed}, span 3's 16 droppers within +-25 mm, "
        f"raw force noise {args.force_std} N -> {ref_path}; survey ({args.survey}) of "
        f"{len(sv)} heights, noise {1e3 * args.survey_std:g} mm -> {survey_path}"
    )
    plot_file(ref_path, str(out / "reference.png"))
    obs = (Observation("force", str(ref_path)), Observation("survey", str(survey_path)))
    spec = IdentificationSpec(fspec, obs, "GN", spans=(3, 3))
    ident = out / "identify.nc"
    outcome = run_identify(
        spec, DEMO_CONFIG, str(ident), MPI.COMM_SELF, gn_options={"force_std": args.force_std}
    )
    print(outcome.report())
    plot_file(ident, str(out / "identify.png"))
    _table(ident, outcome)
    print(f"\n  {time.perf_counter() - t0:.0f} s; files: "
          f"{', '.join(sorted(p.name for p in out.iterdir()))} in {out}")  # fmt: skip
    return 0


def _table(ident: Path, outcome) -> None:
    """True vs recovered +- 2 sigma, identifiability; and the force alone, linearised."""
    import xarray as xr

    with xr.open_dataset(ident) as ds:
        names = [str(n) for n in ds.parameter.values]
        est, std = 1e3 * ds.estimate.values, 1e3 * ds.posterior_std.values
        true, ident_ = 1e3 * ds.true_value.values, ds.identifiability.values
        cov = 1e6 * ds.posterior_covariance.values[: len(names), : len(names)]
    print("\n  parameter          true (mm)  recovered +- 2 sigma (mm)  identifiability")
    for n, t, e, s, i in zip(names, true, est, std, ident_, strict=True):
        print(f"  {n:<18} {t:9.2f}  {e:9.2f} +- {2 * s:5.2f}            {i:.3f}")
    inside = np.mean(np.abs(est - true) <= 2 * std)
    print(f"  RMS error {np.sqrt(np.mean((est - true) ** 2)):.3f} mm; {inside:.0%} of the truths "
          "inside the 2-sigma bars")  # fmt: skip
    # the errors of one draw are correlated (they gather in the weakest directions): the
    # calibration check of one draw is e^T C^-1 e, chi-square with n degrees of freedom
    from scipy.stats import chi2

    e = est - true
    m = float(e @ np.linalg.solve(cov, e))
    print(f"  calibration of this draw: e^T C^-1 e = {m:.1f} for {len(e)} parameters "
          f"(chi-square {len(e)}: mean {len(e)}, 95 % below {chi2.ppf(0.95, len(e)):.1f}; "
          f"this draw at the {chi2.cdf(m, len(e)):.0%} point); over seeds: "
          "python -m studies.gn_fe demo-data")  # fmt: skip
    # the force alone at the solution: the force rows of the final window's Jacobian (no new
    # simulation), with the same prior
    res, obs = outcome.result, outcome.gn.problem.observations
    last = res.windows[-1]
    rows = np.concatenate([np.arange(sl.start, sl.stop) for b, sl in
                           zip(obs.blocks, obs.block_slices, strict=True)
                           if b.name.startswith("force:")])  # fmt: skip
    n = len(names)
    if last.jacobian_w.shape[1] != res.prior_std.size:
        return  # several windows: the joint Jacobian is not kept
    cov = laplace_covariance(last.jacobian_w[rows], res.prior_std)
    s_force = 1e3 * np.sqrt(np.diag(cov))[:n]
    idf = identifiability(cov, res.prior_std)[:n]
    print(f"  the force alone, linearised at the solution: posterior std {s_force.min():.2f}.."
          f"{s_force.max():.2f} mm (mean {s_force.mean():.2f}), identifiability "
          f"{idf.min():.2f}..{idf.max():.2f}")  # fmt: skip
