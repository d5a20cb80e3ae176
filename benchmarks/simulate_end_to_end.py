"""End-to-end benchmark of ``catenary simulate`` (command start to file written), before/after.

Runs ``python -m catenary simulate CASE --n-modes N --out ...`` as a subprocess, from this
checkout ("after") and optionally from another checkout ("before", e.g. a worktree of an older
commit, with its own cache folder), and prints per run the wall time of the command, the time
loop the command reports (``simulated in X s``) and the peak RSS of the process.

- cold: the basis is in the cache but nothing derived from it (residual flexibility, float32
  rows) nor the form-found design: this checkout's runs use a temporary cache folder holding
  hard links to the basis files only. A cold *basis* (the eigen solve, minutes) is not part
  of it. Note: the basis fingerprint holds the case file's absolute path, so a "before"
  checkout at another path computes its own basis on its first run (10 min on ca220).
- warm: the same command again, everything cached.

With ``--candidate`` it also times one identification candidate's static solve on the full
case: full Newton from the design, and (this checkout) Newton from the incumbent.

Usage::

    python -m benchmarks.simulate_end_to_end [--case ca220] [--n-modes 12000]
        [--cache-dir DIR] [--before-dir WORKTREE --before-cache DIR] [--repeat 2] [--candidate]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

CANDIDATE = r"""
import time, dataclasses, numpy as np
from mpi4py import MPI
from fem.case import load_case
from fem.model import discretize
from fem import static as st
model = discretize(load_case("{case}")); design = st.form_find(model, MPI.COMM_SELF)
rng = np.random.default_rng(1)
dev = dataclasses.replace(st.zero_deviations(model),
                          dropper=rng.uniform(-0.02, 0.02, model.mesh.n_droppers))
inc = st.solve_static(model, design, dev, MPI.COMM_SELF)
pair = np.flatnonzero(model.mesh.dropper_span == 10)[[2, 3]]
d2 = dev.dropper.copy(); d2[pair] += [0.006, -0.004]
cand = dataclasses.replace(dev, dropper=d2)
for k in range(3):
    t = time.perf_counter(); full = st.solve_static(model, design, cand, MPI.COMM_SELF)
    print(f"candidate static, full Newton from the design: {{time.perf_counter() - t:.3f}} s, "
          f"{{full.report.iterations}} iterations")
    try:
        t = time.perf_counter()
        fast = st.solve_static(model, design, cand, MPI.COMM_SELF, initial=inc)
        print(f"candidate static, from the incumbent: {{time.perf_counter() - t:.3f}} s, "
              f"{{fast.report.iterations}} iterations, max |u - u_full| "
              f"{{np.abs(fast.u - full.u).max():.1e}} m")
    except TypeError:
        pass  # the "before" code has no initial=
"""


def _env(cache_dir: str | None) -> dict:
    env = dict(os.environ)
    if cache_dir:
        env["CATENARY_CACHE_DIR"] = cache_dir
    return env


def run_simulate(label: str, cwd: Path, cache_dir: str, case: str, n_modes: int) -> None:
    out = Path(tempfile.mkdtemp()) / "run.nc"
    cmd = [sys.executable, "-m", "catenary", "simulate", case, "--n-modes", str(n_modes)]
    cmd += ["--out", str(out)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=_env(cache_dir), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if p.returncode != 0 or not out.exists():
        print(f"{label}: FAILED ({p.returncode}): {p.stderr.strip()[-400:]}")
        return
    m = re.search(r"simulated in ([0-9.]+) s", p.stdout)
    loop = f"{float(m.group(1)):.2f} s" if m else "?"
    peak = f"{rss / 1024:.0f} MiB" if rss > before else "<= earlier peak"
    print(f"{label}: end to end {wall:.2f} s, time loop {loop}, peak RSS {peak}", flush=True)
    out.unlink()


def cold_copy(cache_dir: str) -> str:
    """A temporary cache folder with hard links to the basis files (format 2) only."""
    tmp = tempfile.mkdtemp(prefix="cold-cache-", dir=cache_dir)
    for f in Path(cache_dir).iterdir():
        base = f.name.startswith("basis-v2-") and ".rf-" not in f.name and ".rows32-" not in f.name
        if f.is_file() and base and not f.name.endswith(".verified"):
            os.link(f, Path(tmp) / f.name)
    return tmp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="ca220")
    ap.add_argument("--n-modes", type=int, default=12000)
    ap.add_argument("--cache-dir", default=os.environ.get("CATENARY_CACHE_DIR"))
    ap.add_argument("--before-dir", default=None, help="checkout of the 'before' code")
    ap.add_argument("--before-cache", default=None, help="its cache folder (format 1 file)")
    ap.add_argument("--repeat", type=int, default=2, help="warm runs per variant")
    ap.add_argument("--candidate", action="store_true", help="time a candidate static solve")
    args = ap.parse_args()
    if not args.cache_dir:
        sys.exit("--cache-dir (or CATENARY_CACHE_DIR) is needed: the basis must be cached")
    print(f"{args.case}, {args.n_modes} modes; host load average {os.getloadavg()}")
    variants = [("after", HERE, args.cache_dir)]
    if args.before_dir:
        variants.insert(0, ("before", Path(args.before_dir), args.before_cache))
    for label, cwd, cache in variants:
        if label == "after":
            tmp = cold_copy(cache)
            run_simulate("after, cold (derived data absent)", cwd, tmp, args.case, args.n_modes)
            for f in Path(tmp).iterdir():
                f.unlink()
            os.rmdir(tmp)
        for k in range(args.repeat):
            run_simulate(f"{label}, warm #{k + 1}", cwd, cache, args.case, args.n_modes)
        if args.candidate:
            code = CANDIDATE.format(case=args.case)
            p = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=_env(cache),
                               capture_output=True, text=True)  # fmt: skip
            for line in (p.stdout or p.stderr).strip().splitlines()[-6:]:
                print(f"{label}: {line}")


if __name__ == "__main__":
    main()
