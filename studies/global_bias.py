"""The linearised bias of a global parameter against a refit with that parameter moved by a
fraction of its prior std (ca220-small, span 3's droppers drawn with ``--seed``).

    python -m studies.global_bias [--name mass.0] [--fraction 1.0] [--seed 3] [--work DIR]

One record made with the standard case (noise-free force weighted as 2 N raw noise, survey of
both contact wires at every dropper, 1 mm, exact), identified with a reduced Gauss-Newton config
(no continuation, swaps, multistart, polish or measured curvature) twice: with the standard case
and the linearised bias of every uncalibrated global parameter (``problem.gn.run_gn``, the bias
runs at ``--fraction`` of each prior std: ``--fraction 1`` is what ``--bias`` writes), and with
a case whose value of ``--name`` is ``1 + fraction * rel`` times the standard one (``rel`` its
default relative prior std), started from the first fit's estimate (the minimum the
linearisation speaks of, not another basin). Prints, over the droppers, the refit's
shift (estimate there minus here) and the bias column at that fraction, their RMS, the relative
difference |shift - bias| / |bias|, the projection shift.bias / bias.bias, chi2/nu per block of
both fits and their wall times. ``--full-columns``: the Jacobian columns are full runs (no
restart from the incumbent's state 20 m before the parameter's span).
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np
import xarray as xr

from problem.calibration import DEFAULT_REL_STD

F_MAX_HZ = 20.0
CONFIG = (
    "[gn]\nmax_iterations = 8\ncutoffs = []\ncurvature_directions = 0\n"
    "hessian_max_variables = 0\nmultistart_starts = 0\npolish_directions = 0\n"
)


def _case_with(name: str, factor: float, folder: Path) -> Path:
    """A copy of ca220-small.toml whose pantograph value ``name`` is ``factor`` times larger."""
    from fem.case import load_case
    from fem.cases import __file__ as cases_init
    from problem.calibration import case_global_value

    src = (Path(cases_init).parent / "ca220-small.toml").read_text()
    case = load_case("ca220-small")
    kind = name.split(".")[0]
    value = case_global_value(case.pantograph, name)
    line = re.search(rf"^{kind} = (.*?)(\s*#.*)?$", src, flags=re.M)
    if kind in ("mass", "stiffness", "damping"):
        values = list(getattr(case.pantograph, kind))
        values[int(name.split(".")[1])] = value * factor
        new = f"{kind} = [{', '.join(repr(float(v)) for v in values)}]"
    else:
        new = f"{kind} = {value * factor!r}"
    path = folder / f"ca220-small-{name}-x{factor:g}.toml"
    path.write_text(src[: line.start()] + new + src[line.end() :])
    assert case_global_value(load_case(str(path)).pantograph, name) == value * factor
    return path


def _standard(work: Path, ref: Path, cfg: Path, fraction: float) -> Path:
    """The fit with the standard case and the bias runs at ``fraction`` of each prior std."""
    import tomllib
    from dataclasses import replace

    from inverse.evaluator import SerialEvaluator
    from problem.gn import build_gn, run_gn

    gn = build_gn(_spec(work, ref, "ca220-small"), force_std=2.0, bias=True)
    gn = replace(gn, biased=tuple(replace(g, rel_std=fraction * g.rel_std) for g in gn.biased))
    out = work / f"standard-{fraction:g}.nc"
    config = tomllib.loads(cfg.read_text())
    run_gn(gn, SerialEvaluator(gn.forward_factory.build()), config, str(out))
    return out


def _spec(work: Path, ref: Path, case: str):
    from problem.spec import ForwardSpec, IdentificationSpec, Observation

    fwd = ForwardSpec(case, f_max=F_MAX_HZ, cache_dir=str(work / "cache"))
    obs = (Observation("force", str(ref)), Observation("survey", str(work / "ref.survey.csv")))
    return IdentificationSpec(fwd, obs, "GN", (3, 3))


def _refit(work: Path, ref: Path, cfg: Path, case: Path, start: np.ndarray):
    """The GN result of the fit with ``case`` from ``start`` (m)."""
    import tomllib
    import warnings

    from inverse.evaluator import SerialEvaluator
    from inverse.gn.run import identify_gn
    from problem.gn import build_gn, gn_run_config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the record's case values differ: the point here
        gn = build_gn(_spec(work, ref, str(case)), force_std=2.0)
    config = gn_run_config(tomllib.loads(cfg.read_text()))
    ev = SerialEvaluator(gn.forward_factory.build())
    return identify_gn(gn.problem, ev, theta0=start, config=config)


def main(argv=None) -> None:
    from catenary.cli import main as cli

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", default="mass.0")
    ap.add_argument("--fraction", type=float, default=1.0, help="of the prior std")
    ap.add_argument("--seed", type=int, default=3, help="of the as-built droppers")
    ap.add_argument("--work", default="out/study-global-bias")
    ap.add_argument(
        "--full-columns", action="store_true",
        help="every Jacobian column a full run (column_margin 1 km: no restart before a span)",
    )  # fmt: skip
    a = ap.parse_args(argv)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "cache"
    common = ["--f-max", str(F_MAX_HZ), "--cache-dir", str(cache)]
    ref = work / "ref.nc"
    if not ref.exists():
        argv = ["synth", "ca220-small", "--seed", str(a.seed), "--dropper-spans", "3:3"]
        argv += ["--survey", "droppers", "--survey-std", "1e-3", "--survey-exact"]
        argv += ["--out", str(ref)]
        assert cli([*argv, *common]) == 0
    cfg = work / "gn.toml"
    cfg.write_text(CONFIG + ("column_margin = 1000.0\n" if a.full_columns else ""))
    runs = {}
    t0 = time.perf_counter()
    runs["standard"] = (_standard(work, ref, cfg, a.fraction), time.perf_counter() - t0)
    rel = DEFAULT_REL_STD[a.name.split(".")[0]]
    case = _case_with(a.name, 1.0 + a.fraction * rel, work)
    with xr.open_dataset(runs["standard"][0]) as s:
        # its bias runs were at fraction * the prior std: the column is the shift there
        bias = s.linearised_bias.sel(global_parameter=a.name).values
        start = s.estimate.values
        chi2_standard = s.chi2_per_nu.values
        names = [str(n) for n in s.parameter.values]
    t0 = time.perf_counter()
    refit = _refit(work, ref, cfg, case, start)
    runs["refit"] = (None, time.perf_counter() - t0)
    shift = refit.theta - start
    chi2 = (chi2_standard, refit.fit.chi2_per_nu)
    rms = float(np.sqrt(np.mean(bias**2)))
    diff = float(np.linalg.norm(shift - bias) / np.linalg.norm(bias))
    proj = float(shift @ bias / (bias @ bias))
    print(f"{a.name} +{100 * a.fraction * rel:g} % ({a.fraction:g} prior std): dropper shift of "
          "the refit vs the linearised bias (mm)")  # fmt: skip
    for n, sh, b in zip(names, shift, bias, strict=True):
        print(f"  {str(n):<16}{1e3 * sh:9.3f}{1e3 * b:9.3f}")
    print(
        f"  RMS refit shift {1e3 * np.sqrt(np.mean(shift**2)):.3f} mm, RMS bias {1e3 * rms:.3f}"
        f" mm; |shift - bias| / |bias| = {diff:.3f}; shift.bias / bias.bias = {proj:.3f}"
    )
    print(
        f"  chi2/nu standard {np.round(chi2[0], 3)}, refit {np.round(chi2[1], 3)}; wall "
        f"{runs['standard'][1]:.0f} s (with the bias runs), refit {runs['refit'][1]:.0f} s"
    )


if __name__ == "__main__":
    main()
