"""A record at varying speed against one at constant speed: do they identify the same droppers?

Two records of one as-built ``ca220-small`` (seed S, span 3's droppers, 2 N raw force noise,
survey of both contact wires at masts and mid-span, 2 mm): one at the case's constant
192 km/h, one along a speed ramp from -8 % at the contact-start mast to +8 % at the run's end
(``catenary synth --speed-profile``), both identified by Gauss-Newton on span 3 through the
CLI (``catenary identify --algorithm GN``, the default ``[gn]`` settings or ``--config``).
Prints, per record, the dropper RMS error against the truth and the share inside the 95 %
intervals, and between the two estimates ``|d| / sqrt(s_c^2 + s_r^2)`` per dropper (its
median and maximum, and how many are within 1 and 2).

    python -m studies.speed_ramp --seed 3 --work DIR [--f-max 20] [--config CFG]
              [--cache-dir DIR] [--compare-only]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

RAMP = 0.08  # relative speed change at either end
V_KMH = 192.0


def _profile(path: Path) -> None:
    lo, hi = V_KMH * (1 - RAMP), V_KMH * (1 + RAMP)
    path.write_text(f"x,speed_kmh\n0,{lo:g}\n40,{lo:g}\n215,{hi:g}\n250,{hi:g}\n")


def _run(work: Path, kind: str, args) -> Path:
    from catenary.cli import main

    common = ["--f-max", str(args.f_max)]
    common += ["--cache-dir", args.cache_dir] if args.cache_dir else []
    ref = work / f"{kind}.nc"
    argv = ["synth", "ca220-small", "--seed", str(args.seed), "--dropper-spans", "3:3"]
    argv += ["--noise-std", "2", "--survey", "masts+midspan", "--survey-std", "2e-3"]
    if kind == "ramp":
        _profile(work / "ramp.csv")
        argv += ["--speed-profile", str(work / "ramp.csv")]
    if main([*argv, "--out", str(ref), *common]) != 0:
        raise SystemExit(f"synth {kind} failed")
    out = work / f"{kind}-gn.nc"
    argv = ["identify", "ca220-small", "--reference", str(ref), "--survey"]
    argv += [str(work / f"{kind}.survey.csv"), "--algorithm", "GN", "--spans", "3:3"]
    argv += ["--config", args.config] if args.config else []
    if main([*argv, "--out", str(out), *common]) != 0:
        raise SystemExit(f"identify {kind} failed")
    return out


def compare(const: Path, ramp: Path) -> None:
    """Print the figures of the two results (module doc)."""
    import xarray as xr

    with xr.open_dataset(const) as c, xr.open_dataset(ramp) as r:
        for name, ds in (("constant", c), ("ramp", r)):
            err = (ds.estimate - ds.true_value).values
            inside = np.abs(err) <= 1.96 * ds.posterior_std.values
            chi = ", ".join(f"{b} {v:.3g}" for b, v in
                            zip(ds.block.values, ds.chi2_per_nu.values, strict=True))  # fmt: skip
            print(f"{name:9s} dropper RMS error {1e3 * np.sqrt(np.mean(err**2)):.3f} mm, "
                  f"inside 95 % {int(inside.sum())}/{inside.size}, mean posterior std "
                  f"{1e3 * float(ds.posterior_std.mean()):.3f} mm, chi2/nu {chi}")  # fmt: skip
        d = (r.estimate - c.estimate).values
        s = np.sqrt(c.posterior_std.values**2 + r.posterior_std.values**2)
        z = np.abs(d) / s
        print(f"ramp - constant: RMS {1e3 * np.sqrt(np.mean(d**2)):.3f} mm; |d|/sigma median "
              f"{np.median(z):.2f}, max {z.max():.2f}; within 1 sigma {int((z <= 1).sum())}/"
              f"{z.size}, within 2 sigma {int((z <= 2).sum())}/{z.size}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--work", default="out/speed-ramp")
    ap.add_argument("--f-max", type=float, default=20.0, help="Hz, modes of the basis")
    ap.add_argument("--config", default=None, help="TOML file with a [gn] table")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--compare-only", action="store_true", help="only compare DIR's results")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    if args.compare_only:
        compare(work / "constant-gn.nc", work / "ramp-gn.nc")
        return
    compare(_run(work, "constant", args), _run(work, "ramp", args))


if __name__ == "__main__":
    main()
