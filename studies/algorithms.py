"""The paper's experiment: the five identification algorithms on one synthetic as-built reference.

Runs, as a user would, ``catenary synth`` (once) and ``catenary identify`` for each algorithm,
each in its own process (so a rerun resumes from the journals), then prints the table of the
paper's Figure 8 (global ErrorFc against subproblems and simulations, wall time) and the final
errors per parameter group (L_d, H_mw, H_sa, Y_sa), plus the error of the dropper-pair mean
(w1 + w2) / 2 and half-difference (w1 - w2) / 2, which the total contact force observes very
differently (``studies/identifiability.py``).

The reference carries deviations only inside the identified sector (``--spans``): droppers of
those spans, Table 3 brackets of their masts; with ``--spans`` the case's full sector (8..18
for ca220) it is the paper's reference.

Usage::

    python -m studies.algorithms --case ca220 --spans 8:9 --n-modes 12000 --out out/alg
    python -m studies.algorithms --case ca220-small --spans 3:4 --out out/alg-small
    python -m studies.algorithms ... --report-only   # tabulate what --out holds

Wall time in the table is that of each ``catenary identify`` process (with ``--report-only``:
simulation + BO time recorded in the result, without the setup).
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr

GROUPS = ("L_d", "H_mw", "H_sa", "Y_sa")


def run(cmd: list[str], log: Path) -> float:
    """Run a CLI command, its output appended to ``log``; wall time (s)."""
    t0 = time.perf_counter()
    with log.open("a") as f:
        f.write(f"$ {shlex.join(cmd)}\n")
        f.flush()
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
    if rc != 0:
        sys.exit(f"{shlex.join(cmd)}: exit status {rc} (see {log})")
    return time.perf_counter() - t0


def pair_errors(names: list[str], err: np.ndarray) -> tuple[float, float]:
    """Max |error| (m) of the pair mean (w1+w2)/2 and of the half-difference (w1-w2)/2."""
    idx = {n: i for i, n in enumerate(names)}
    mean, half = [], []
    for n in names:
        if n.startswith("L_d.") and n.endswith(".w1") and n[:-1] + "2" in idx:
            a, b = err[idx[n]], err[idx[n[:-1] + "2"]]
            mean.append(abs(a + b) / 2)
            half.append(abs(a - b) / 2)
    return (max(mean), max(half)) if mean else (float("nan"), float("nan"))


def summary(path: Path) -> dict:
    with xr.open_dataset(path) as ds:
        names = [str(n) for n in ds["parameter"].values]
        best = ds["estimate"].values
        true = ds["true_value"].values if "true_value" in ds else None
        hist = np.concatenate([[float(ds["initial_error"])], ds["subproblem_global_error"].values])
        sims = np.cumsum(np.concatenate([[1], ds["subproblem_n_simulations"].values]))
        out = {
            "algorithm": ds.attrs["algorithm"],
            "subproblems": int(ds.sizes["subproblem"]),
            "simulations": int(ds.attrs["n_evaluations"]),
            "initial": float(ds["initial_error"]),
            "final": float(ds["best_error"]),
            "history": hist,
            "sims": sims,
            "time_sim": float(ds.attrs["time_simulation"]),
            "time_bo": float(ds.attrs["time_ask_tell"]),
        }
    if true is not None:
        err = best - true
        for g in GROUPS:
            sel = [i for i, n in enumerate(names) if n.startswith(g + ".")]
            out[g] = float(np.max(np.abs(err[sel]))) if sel else float("nan")
        out["pair_mean"], out["pair_half_diff"] = pair_errors(names, err)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="ca220-small")
    ap.add_argument("--spans", default=None, help="FIRST:LAST identified spans (case default)")
    ap.add_argument("--n-modes", type=int, default=None)
    ap.add_argument("--seed", type=int, default=1, help="seed of the reference's droppers")
    ap.add_argument("--config", default=None, help="identify config TOML ([bo], [schedule])")
    ap.add_argument("--algorithms", nargs="+", default=["A1", "A2", "A3", "A4", "A5"])
    ap.add_argument("--mpi", type=int, default=0, help="ranks per identification (0: serial)")
    ap.add_argument("--out", default="out/algorithms")
    ap.add_argument(
        "--report-only", action="store_true", help="only tabulate the results already in --out"
    )
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "log.txt"
    modes = ["--n-modes", str(args.n_modes)] if args.n_modes else []
    ref = out / "reference.nc"
    if args.spans is None:
        from fem.case import load_case

        s0, s1 = load_case(args.case).identified_spans
    else:
        s0, s1 = (int(v) for v in args.spans.split(":"))
    spans = f"{s0}:{s1}"
    if not ref.exists() and not args.report_only:
        t = run(
            ["catenary", "synth", args.case, "--seed", str(args.seed), "--dropper-spans",
             spans, "--bracket-masts", f"{s0}:{s1}", *modes, "--out", str(ref)],
            log,
        )  # fmt: skip
        print(f"reference: {ref} ({t:.0f} s)", flush=True)
    cfg = ["--config", args.config] if args.config else []
    launcher = (
        ["mpirun", "--allow-run-as-root", "--oversubscribe", "-n", str(args.mpi)]
        if args.mpi
        else []
    )
    rows = []
    for alg in args.algorithms:
        res = out / f"identify-{alg}.nc"
        cmd = [*launcher, "catenary", "identify", args.case, "--reference", str(ref),
               "--algorithm", alg, "--spans", spans, *cfg, *modes, "--out", str(res)]  # fmt: skip
        if args.mpi:
            cmd.append("--mpi")
        if args.report_only:
            if not res.exists():
                continue
            wall = float("nan")
        else:
            wall = run(cmd, log)
        r = summary(res)
        r["wall"] = wall if np.isfinite(wall) else r["time_sim"] + r["time_bo"]
        rows.append(r)
        print(
            f"{alg}: ErrorFc {r['initial']:.3f} -> {r['final']:.3f} N "
            f"({r['initial'] / r['final']:.1f}x), {r['simulations']} simulations, "
            f"{r['subproblems']} subproblems, {wall:.0f} s",
            flush=True,
        )
    print(f"\ncase {args.case}, spans {spans}, seed {args.seed}, config {args.config}")
    print("command: " + shlex.join(sys.argv))
    head = "| algorithm | subproblems | simulations | wall (s) | ErrorFc initial -> final (N) |"
    head += " reduction | " + " | ".join(f"max err {g} (mm)" for g in GROUPS)
    head += " | pair mean (mm) | pair half-diff (mm) |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r in rows:
        cells = [r["algorithm"], r["subproblems"], r["simulations"], f"{r['wall']:.0f}"]
        cells += [f"{r['initial']:.2f} -> {r['final']:.3f}", f"{r['initial'] / r['final']:.1f}x"]
        cells += [f"{1e3 * r.get(g, np.nan):.1f}" for g in GROUPS]
        cells += [f"{1e3 * r.get('pair_mean', np.nan):.1f}"]
        cells += [f"{1e3 * r.get('pair_half_diff', np.nan):.1f}"]
        print("| " + " | ".join(str(c) for c in cells) + " |")
    print("\nFigure 8: global ErrorFc (N) after k subproblems")
    kmax = max(r["subproblems"] for r in rows)
    ks = sorted({0, *range(0, kmax + 1, max(1, kmax // 10)), kmax})
    print("| k | " + " | ".join(r["algorithm"] for r in rows) + " |")
    print("|" + "---|" * (len(rows) + 1))
    for k in ks:
        vals = [f"{r['history'][min(k, len(r['history']) - 1)]:.3f}" for r in rows]
        print(f"| {k} | " + " | ".join(vals) + " |")


if __name__ == "__main__":
    main()
