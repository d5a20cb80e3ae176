"""Benchmark: modal basis of the full CA-220 case by SLEPc spectrum slicing.

For each number of modes and rank count, prints (and writes as JSON lines) the number of DOFs,
modes found, highest frequency, wall time, peak memory (max RSS summed over ranks) and the size
of the stored basis. Each measurement runs in its own process (``mpirun -n R`` for R > 1) so
that the peak memory is that of one solve.

    python -m benchmarks.modes                       # 1 000, 4 000, 12 000 modes on 1 and 2 ranks
    python -m benchmarks.modes --modes 1000 --ranks 2 --out out/bench_modes.jsonl

Target: 12 000 modes in under 20 minutes and under 12 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def worker(args: argparse.Namespace) -> None:
    import resource

    import petsc4py

    petsc4py.init(sys.argv[:1] + args.petsc)
    from mpi4py import MPI

    from fem.case import load_case
    from fem.modal_basis import compute_modal_basis, save_basis
    from fem.model import discretize
    from fem.static import form_find, solve_static

    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    case = load_case(args.case)
    model = discretize(case, args.element_size)
    design = form_find(model, MPI.COMM_SELF)
    static = solve_static(model, design, None, MPI.COMM_SELF)
    t_static = time.perf_counter() - t0
    comm.Barrier()
    t1 = time.perf_counter()
    basis = compute_modal_basis(
        model, static, comm, n_modes=args.worker_modes, solver_kwargs={"gather": "root"}
    )
    comm.Barrier()
    t_modes = time.perf_counter() - t1
    usage = resource.getrusage(resource.RUSAGE_SELF)
    rss_kb = usage.ru_maxrss
    cpu_sum = comm.reduce(usage.ru_utime + usage.ru_stime, op=MPI.SUM, root=0)
    rss_sum = comm.reduce(rss_kb, op=MPI.SUM, root=0)
    rss_max = comm.reduce(rss_kb, op=MPI.MAX, root=0)
    if comm.Get_rank() != 0:
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = save_basis(basis, os.path.join(tmp, "basis.nc"))
        file_bytes = os.path.getsize(path)
    info = basis.info
    rec = {
        "case": args.case,
        "element_size_m": model.element_size,
        "ranks": comm.Get_size(),
        "n_dof": model.n_dof,
        "n_rows_kept": int(len(basis.dof)),
        "modes_requested": args.worker_modes,
        "modes_found": int(info["n_found"]),
        "modes_kept": basis.n_modes,
        "f_first_hz": float(basis.frequency_hz[0]),
        "f_highest_hz": float(basis.frequency_hz[-1]),
        "wall_time_modes_s": round(t_modes, 2),
        "wall_time_static_s": round(t_static, 2),
        "time_bounds_s": round(info["time_bounds_s"], 2),
        "time_split_s": round(info["time_split_s"], 2),
        "time_solve_s": round(info["time_solve_s"], 2),
        "time_gather_s": round(info["time_gather_s"], 2),
        "n_slices": info["n_slices"],
        "n_factorisations_inertia": info["n_factorisations"],
        "max_rel_residual": info["max_rel_residual"],
        "cpu_time_sum_s": round(cpu_sum, 1),
        "slice_time_by_group_s": [
            round(sum(s["time_s"] for s in info["slices"] if s["group"] == g), 1)
            for g in range(info["n_groups"])
        ],
        "load_average_1min": round(os.getloadavg()[0], 2),
        "peak_rss_sum_GB": round(rss_sum / 1024**2, 3),
        "peak_rss_max_rank_GB": round(rss_max / 1024**2, 3),
        "basis_nbytes_MB": round(basis.nbytes / 1024**2, 1),
        "basis_file_MB": round(file_bytes / 1024**2, 1),
    }
    print("RESULT " + json.dumps(rec), flush=True)


def driver(args: argparse.Namespace) -> None:
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("PETSC_DIR", "/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real")
    env.setdefault("SLEPC_DIR", "/usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real")
    out = open(args.out, "a") if args.out else None  # noqa: SIM115
    header = (
        f"{'modes':>6} {'ranks':>5} {'n_dof':>7} {'found':>6} {'f_max Hz':>9} "
        f"{'time s':>8} {'RSS GB':>7} {'basis MB':>9} {'file MB':>8}"
    )
    print(header, flush=True)
    for n in args.modes:
        for r in args.ranks:
            cmd = [sys.executable, "-m", "benchmarks.modes", "--worker-modes", str(n)]
            cmd += ["--case", args.case]
            if args.element_size is not None:
                cmd += ["--element-size", str(args.element_size)]
            cmd += ["--", *args.petsc] if args.petsc else []
            if r > 1:
                cmd = ["mpirun", "-n", str(r), "--allow-run-as-root", "--oversubscribe", *cmd]
            t = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            lines = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
            if proc.returncode != 0 or not lines:
                print(f"{n:>6} {r:>5} FAILED ({proc.returncode}): {proc.stderr[-2000:]}")
                continue
            rec = json.loads(lines[0][len("RESULT ") :])
            rec["wall_time_process_s"] = round(time.perf_counter() - t, 2)
            print(
                f"{n:>6} {r:>5} {rec['n_dof']:>7} {rec['modes_found']:>6} "
                f"{rec['f_highest_hz']:>9.2f} {rec['wall_time_modes_s']:>8.1f} "
                f"{rec['peak_rss_sum_GB']:>7.2f} {rec['basis_nbytes_MB']:>9.1f} "
                f"{rec['basis_file_MB']:>8.1f}",
                flush=True,
            )
            if out:
                out.write(json.dumps(rec) + "\n")
                out.flush()
    if out:
        out.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="ca220")
    p.add_argument("--element-size", type=float, default=None, help="m (case default)")
    p.add_argument("--modes", type=int, nargs="+", default=[1000, 4000, 12000])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--out", default=None, help="append JSON lines here")
    p.add_argument("--worker-modes", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("petsc", nargs="*", help="PETSc options after --, e.g. -- -modes_eps_tol 1e-9")
    args = p.parse_args()
    if args.worker_modes is not None:
        worker(args)
    else:
        driver(args)


if __name__ == "__main__":
    main()
