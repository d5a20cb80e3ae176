"""One BO batch of k candidates on 1 and 2 MPI ranks: wall time, parallel efficiency, ask/tell
versus simulation time, per-rank memory.

    python -m benchmarks.scaling                 # toy forward, 0.2 s per simulation, k = 4
    python -m benchmarks.scaling --k 8 --delay 1 --ranks 1 2
    python -m benchmarks.scaling --fem --case ca220 --reference ref.nc --n-modes 12000
                                                 # the FE forward (problem.identification)
    python -m benchmarks.scaling --line          # the line flow (benchmarks/line_scaling.py)
    python -m benchmarks.scaling --jacobian [...]  # a Gauss-Newton Jacobian batch instead:
                                                 # benchmarks/jacobian_scaling.py [...]

The driver starts ``mpirun -n R python -m benchmarks.scaling --child ...`` for each R and prints
a table. The toy forward (:func:`sleeping_forward`, on the parameters of ``ca220-small``) only
sleeps ``--delay`` s per simulation to stand in for a real one (``--delay 0`` measures the pure
MPI overhead).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the children run from here (-m benchmarks.*)


def sleeping_forward(delay: float, n_samples: int = 1000):
    """Forward factory of the toy batch (every rank calls it): each call sleeps ``delay`` s and
    returns ``n_samples`` samples of sum(theta^2) N, so that only the MPI and optimiser costs
    are measured beside the stand-in simulation time."""
    import numpy as np

    from inverse.evaluator import ForwardResult

    def forward(req):
        t0 = time.perf_counter()
        time.sleep(delay)
        force = np.full(n_samples, float(np.sum(np.square(req.theta))))
        return ForwardResult(force, time.perf_counter() - t0, {})

    return forward


def child(args) -> None:
    import numpy as np
    from mpi4py import MPI

    from inverse.bo.optimiser import BOConfig, _make_optimizer
    from inverse.evaluator import EvalRequest
    from inverse.mpi_evaluator import ForwardFactory, MPIEvaluator, serve_forever

    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    spec = json.loads(args.problem)
    if rank == 0:
        if "toy" in spec:  # a forward that only sleeps, on the parameters of ca220-small
            from fem.case import load_case
            from problem.parameters import layout_for

            factory = ForwardFactory("benchmarks.scaling:sleeping_forward", spec["toy"])
            layout = layout_for(load_case("ca220-small"), identified_only=True)
        else:
            from problem.identification import build_problem

            prob = build_problem(spec)
            factory = prob.forward_factory
            layout = prob.layout
    if rank != 0:
        serve_forever(comm)
    else:
        ev = MPIEvaluator(comm, ForwardFactory.from_dict(factory))
        idx = np.arange(min(2, len(layout)))  # one dropper pair
        bounds = layout.bounds[idx]
        rng = np.random.default_rng(0)
        opt = _make_optimizer(bounds, BOConfig(n_initial_points=4, gp_restarts=2), seed=0)
        for _ in range(8):  # a GP with data, as in the middle of a subproblem
            p = rng.uniform(bounds[:, 0], bounds[:, 1])
            opt.tell(list(map(float, p)), float(np.sum(p**2)))
        inc = layout.zeros()
        ev.map([EvalRequest(inc)] * comm.Get_size())  # warm-up every rank (BLAS, caches)
        t0 = time.perf_counter()
        asked = opt.ask(n_points=args.k)
        t_ask = time.perf_counter() - t0
        reqs = []
        for a in asked:
            th = inc.copy()
            th[idx] = a
            reqs.append(EvalRequest(th, None, inc))
        t0 = time.perf_counter()
        res = ev.map(reqs)
        t_sim = time.perf_counter() - t0
        t0 = time.perf_counter()
        opt.tell([list(map(float, a)) for a in asked], [float(np.mean(r.force)) for r in res])
        t_tell = time.perf_counter() - t0
        per_sim = float(np.mean([r.wall_time for r in res]))
        ev.close()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MiB (Linux: KiB)
    rss_all = comm.gather(rss, root=0)
    if rank == 0:
        print(
            "RESULT "
            + json.dumps(
                {
                    "ranks": comm.Get_size(),
                    "k": args.k,
                    "t_batch": t_sim,
                    "t_ask": t_ask,
                    "t_tell": t_tell,
                    "t_per_sim": per_sim,
                    "rss_mib": rss_all,
                }
            ),
            flush=True,
        )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--line" in argv:  # the line of sections: benchmarks/line_scaling.py
        from benchmarks.line_scaling import main as line_main

        return line_main([a for a in argv if a != "--line"])
    if "--jacobian" in argv:  # thin dispatch: the Gauss-Newton Jacobian batch
        from benchmarks import jacobian_scaling

        return jacobian_scaling.main([a for a in argv if a != "--jacobian"])
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--k", type=int, default=4, help="candidates in the batch")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--delay", type=float, default=0.2, help="s of sleep per toy simulation")
    p.add_argument("--fem", action="store_true", help="use the FE forward (problem.forward)")
    p.add_argument("--case", default="ca220", help="--fem: case")
    p.add_argument("--reference", default=None, help="--fem: reference from `catenary synth`")
    p.add_argument("--n-modes", type=int, default=None, help="--fem: modes (default < 60 Hz)")
    p.add_argument("--problem", default=None, help="problem spec JSON (overrides the toy/FEM)")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(args)
        return 0
    if args.problem is None:
        if args.fem:
            if args.reference is None:
                p.error("--fem needs --reference (make one with `catenary synth CASE --out F`)")
            from problem.spec import (
                ForwardSpec,
                IdentificationSpec,
                Observation,
                default_cache_dir,
            )

            fwd = ForwardSpec(args.case, n_modes=args.n_modes, cache_dir=default_cache_dir())
            spec = IdentificationSpec(fwd, (Observation("force", args.reference),)).to_dict()
        else:
            spec = {"toy": {"delay": args.delay}}
        args.problem = json.dumps(spec)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    rows = []
    for r in args.ranks:
        cmd = ["mpirun", "-n", str(r), "--oversubscribe", sys.executable]
        cmd += ["-m", "benchmarks.scaling", "--child"]
        cmd += ["--k", str(args.k), "--problem", args.problem]
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
        line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
        if out.returncode or not line:
            print(out.stdout + out.stderr)
            return 1
        rows.append(json.JSONDecoder().raw_decode(line[0][7:])[0])  # ignore trailing output
    base = next((x["t_batch"] for x in rows if x["ranks"] == 1), None)
    print(f"problem {args.problem}; batch of k = {args.k} candidates")
    print("ranks  batch(s)  speed-up  efficiency  ask(s)  tell(s)  sim each(s)  max RSS/rank (MiB)")
    for x in rows:
        su = base / x["t_batch"] if base else float("nan")
        eff = su / x["ranks"]
        rss = " ".join(f"{v:.0f}" for v in x["rss_mib"])
        print(
            f"{x['ranks']:5d}  {x['t_batch']:8.3f}  {su:8.2f}  {eff:10.2f}  {x['t_ask']:6.3f}"
            f"  {x['t_tell']:7.3f}  {x['t_per_sim']:11.4f}  {rss}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
