"""Records the model did not make: model variants' references, fitted with the standard case.

Each variant makes a reference with the droppers of ``--seed`` (Table 3 brackets), 2 N raw
noise, and a survey of both contact wires at masts and mid-span (2 mm); the force is handed
over as a measured record (a CSV of time and raw force that states only the nominal speed: no
synthetic attributes, no truth), and identified by Gauss-Newton with the standard case
``ca220-small`` over ``--spans``, uncalibrated and, where the varied value is a global
parameter, with ``--calibrate`` on it. Variants:

- ``matched``: the standard case itself (the baseline of the same seed);
- ``head-mass``: pantograph head mass x 1.2 (calibrated: ``mass.0``);
- ``stiffness``: the three pantograph stiffnesses x 0.8 (``stiffness.0,stiffness.1,stiffness.2``);
- ``contact-stiffness``: x 0.7 (``contact_stiffness``);
- ``speed``: run at -3 %, the record stating the nominal 192 km/h (speed is not calibrated: on
  a record on time it is the odometry stretch, whose prior is 0.5 %). Not +3 %: a run at +3 %
  ends its record sooner, and read at 192 km/h the record stops 0.1 m before the analysis
  sector's end, which ``identify`` refuses;
- ``per-wire``: Table 2's contact-wire row read per wire (the catenary itself differs);
- ``basis``: the reference on ``--converged-modes`` modes, the fit on the default basis.

Printed per run: chi2/nu of each block (and whether ``identify`` flagged it), dropper RMS error
(mm), the mean posterior std (nominal and inflated by sqrt(chi2/nu) of the force block), truths
inside the 95 % intervals (nominal and inflated), simulations and wall time. Every file goes to
``--work``; a rerun reuses the references and results there.

Usage: python -m studies.mismatch [--variants matched head-mass ...] [--seed 3] [--spans 3:4]
       [--f-max 60] [--converged-modes 4000] [--config CFG] [--work DIR]
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path

import numpy as np
import xarray as xr

from studies.global_bias import _case_with

NOMINAL_KMH = 192.0
SPEED_FACTOR = 0.97
CALIBRATE = {
    "head-mass": "mass.0",
    "stiffness": "stiffness.0,stiffness.1,stiffness.2",
    "contact-stiffness": "contact_stiffness",
}
VARIANTS = ("matched", "head-mass", "stiffness", "contact-stiffness", "speed", "per-wire", "basis")
PER_WIRE = {  # ca220-small's [contact] lines and their per-wire reading (ca220-per-wire.toml)
    "EA = 9.5e6": "EA = 19.0e6",
    "EI = 139.5": "EI = 279.0",
    "mass_per_length = 0.82": "mass_per_length = 1.64",
    "tension = 12000.0": "tension = 24000.0",
}


def _variant_case(name: str, work: Path) -> str:
    """The case file (or built-in name) that makes the variant's reference."""
    if name == "head-mass":
        return str(_case_with("mass.0", 1.2, work))
    if name == "contact-stiffness":
        return str(_case_with("contact_stiffness", 0.7, work))
    if name == "stiffness":
        path = Path(_case_with("stiffness.0", 0.8, work))
        for k in (1, 2):
            nxt = Path(_case_with(f"stiffness.{k}", 0.8, work))
            text = path.read_text()
            line = re.search(r"^stiffness = .*$", nxt.read_text(), flags=re.M).group(0)
            path.write_text(re.sub(r"^stiffness = .*$", line, text, flags=re.M))
            nxt.unlink()
        return str(path)
    if name == "per-wire":
        from fem.cases import __file__ as cases_init

        src = (Path(cases_init).parent / "ca220-small.toml").read_text()
        head, sep, rest = src.partition("[contact]")
        block, nxt, tail = rest.partition("\n[")
        for old, new in PER_WIRE.items():
            assert old in block, old
            block = block.replace(old, new)
        path = work / "ca220-small-per-wire.toml"
        path.write_text(head + sep + block + nxt + tail)
        return str(path)
    return "ca220-small"


def _measured_csv(ref: Path, out: Path) -> None:
    """The raw force of ``ref`` as a measured record: time and force, the nominal speed."""
    with xr.open_dataset(ref) as ds:
        t = ds.time.values
        f = ds.contact_force.values
    rows = "\n".join(f"{a!r},{b!r}" for a, b in zip(t, f, strict=True))
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(f"# speed_kmh = {NOMINAL_KMH}\n# units = N\ntime,contact_force\n{rows}\n")
    tmp.replace(out)


def _reference(a, name: str, work: Path, common: list[str]) -> tuple[Path, Path, Path]:
    """(synthetic reference with its truth, measured CSV, survey CSV) of one variant."""
    from catenary.cli import main as cli

    ref = work / f"ref-{name}-s{a.seed}.nc"
    survey = work / f"ref-{name}-s{a.seed}.survey.csv"
    record = work / f"record-{name}-s{a.seed}.csv"
    if not ref.exists():
        argv = ["synth", _variant_case(name, work), "--seed", str(a.seed)]
        argv += ["--dropper-spans", f"{a.spans[0]}:{a.spans[1]}", "--noise-std", "2"]
        argv += ["--survey", "masts+midspan", "--survey-std", "0.002"]
        argv += ["--survey-out", str(survey), "--out", str(ref)]
        if name == "speed":
            argv += ["--speed", repr(NOMINAL_KMH * SPEED_FACTOR)]
        if name == "basis":
            argv += ["--n-modes", str(a.converged_modes), "--cache-dir", common[-1]]
        else:
            argv += common
        assert cli(argv) == 0
    if not record.exists():
        _measured_csv(ref, record)
    return ref, record, survey


def _identify(a, name, record, survey, calibrate, common) -> tuple[Path, float]:
    from catenary.cli import main as cli

    tag = "calibrated" if calibrate else "standard"
    out = Path(a.work) / f"gn-{name}-{tag}-s{a.seed}.nc"
    if out.exists():
        return out, float("nan")
    argv = ["identify", "ca220-small", "--reference", str(record), "--survey", str(survey)]
    argv += ["--algorithm", "GN", "--spans", f"{a.spans[0]}:{a.spans[1]}", "--force-std", "2"]
    argv += ["--out", str(out), *common]
    if a.config:
        argv += ["--config", a.config]
    if calibrate:
        argv += ["--calibrate", calibrate]
    t0 = time.perf_counter()
    assert cli(argv) == 0
    return out, time.perf_counter() - t0


def _row(label: str, ref: Path, out: Path, wall: float) -> str:
    with xr.open_dataset(ref) as r, xr.open_dataset(out) as g:
        truth = r.true_parameters.to_series()
        names = [str(n) for n in g.parameter.values if str(n).startswith("L_d")]
        est = g.estimate.sel(parameter=names).values
        std = g.posterior_std.sel(parameter=names).values
        err = est - truth[names].values
        blocks = [str(b) for b in g.block.values]
        chi2 = g.chi2_per_nu.values
        flag = g.misfit.values if "misfit" in g else np.zeros(len(blocks), bool)
        force = next(k for k, b in enumerate(blocks) if b.startswith("force"))
        inflate = float(np.sqrt(max(chi2[force], 1.0)))
        sims = int(g.n_simulations)
    inside = int(np.sum(np.abs(err) <= 1.96 * std))
    inside_inf = int(np.sum(np.abs(err) <= 1.96 * inflate * std))
    chi = " / ".join(f"{c:.2f}{'*' if f else ''}" for c, f in zip(chi2, flag, strict=True))
    return (
        f"| {label} | {chi} | {1e3 * np.sqrt(np.mean(err**2)):.3f} | {1e3 * np.mean(std):.3f} / "
        f"{1e3 * inflate * np.mean(std):.3f} | {inside}/{len(names)} / {inside_inf}/{len(names)} "
        f"| {sims} | {wall:.0f} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--spans", default="3:4")
    ap.add_argument("--f-max", type=float, default=60.0, help="Hz, the identification basis")
    ap.add_argument("--converged-modes", type=int, default=4000, help="the basis variant's")
    ap.add_argument("--config", default=None, help="GN config TOML (default: the defaults)")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--work", default="out/study-mismatch")
    a = ap.parse_args(argv)
    a.spans = tuple(int(v) for v in a.spans.split(":"))
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    cache = a.cache_dir or str(work / "cache")
    common = ["--f-max", str(a.f_max), "--cache-dir", cache]
    print(
        f"ca220-small spans {a.spans[0]}-{a.spans[1]}, seed {a.seed}; chi2/nu force / survey "
        "(* = flagged); std and inside: nominal / inflated by sqrt(chi2/nu of the force)"
    )
    print(
        "| run | chi2/nu | dropper RMS error (mm) | mean std (mm) | inside 95 % | simulations "
        "| wall (s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in a.variants:
        ref, record, survey = _reference(a, name, work, common)
        for calibrate in (None, CALIBRATE.get(name)):
            out, wall = _identify(a, name, record, survey, calibrate, common)
            label = name + (f", --calibrate {calibrate}" if calibrate else "")
            print(_row(label, ref, out, wall), flush=True)
            if name not in CALIBRATE:
                break
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
