"""One Gauss-Newton Jacobian batch on 1 and 2 MPI ranks: wall time, parallel efficiency, the
rank-0 serial part, and a projection to 16 and 64 ranks from the measured costs; BO's
``ask(n_points=k)`` cost beside it.

    python -m benchmarks.jacobian_scaling                     # ca220-small, spans 3:4, 20 Hz
    python -m benchmarks.jacobian_scaling --case ca220 --n-modes 12000 --spans 8:18 \\
        --max-columns 8 --ranks 2                             # full-case costs, projected
    python -m benchmarks.jacobian_scaling --from-ident ident.nc   # project a measured batch

The driver starts ``mpirun -n R python -m benchmarks.jacobian_scaling --child ...`` for each R.
A child builds the FE forward of the case (``problem.identifiability``: the force at the case
speed, its nuisances, all parameters of the spans: droppers and masts), warms every rank up (one
full run each: numba, basis rows), then times one ``jacobian_at`` at the design through the
``MPIEvaluator``: one full run, then all columns as one batch (forward differences, restarted
one span before the parameter's span, ``restart_per = "span"``). Rank 0 runs the incumbent once
for the batch, saving its state at every restart point, and sends each rank the states of its
columns (``CatenaryForward.shared_state``); no other rank runs the incumbent. After the batch
rank 0 times that run for all m columns' restart points, the bytes of its states as one message
and their hand-over to rank 1 (pickle, send, unpickle; best of 3).

Projection (n ranks, m columns): an iteration is the incumbent's one run (rank 0) + the serial
part (the trial step's full run, the step's linear algebra, prediction and whitening) + rank 0's
n - 1 sends of the states, one after the other + the slowest rank's columns; a rank's columns at
one restart point run as one batched loop, K of them cost ``K c(K)``, ``c(K) = a + b / K`` fitted
per point to the measured batch and (``--alone``) to the same columns as batches of one.
Ownership as ``MPIEvaluator`` deals a ``CatenaryForward``'s batch (``inverse.share_plan``: a
restart point's columns in chunks on few ranks, the ranks' cost hints balanced), round-robin
(as before the plan) and blocked (contiguous runs of columns).
``--max-columns K`` measures K columns spread over the spans, ``--per-span K`` the first K of
each span (K at every restart point); the costs are projected to all m columns.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent  # the children run from here (-m benchmarks.*)


class _TimedEvaluator:
    """Passes batches on; logs (size, wall s) of each."""

    def __init__(self, evaluator):
        self.evaluator = evaluator
        self.batches: list[tuple[int, float]] = []
        self.results = []

    def map(self, requests):
        requests = list(requests)
        t0 = time.perf_counter()
        out = self.evaluator.map(requests)
        self.batches.append((len(requests), time.perf_counter() - t0))
        self.results.append((requests, out))
        return out


def child(args) -> None:
    import numpy as np
    from mpi4py import MPI

    from inverse.evaluator import EvalRequest
    from inverse.gn.config import GNConfig
    from inverse.gn.state import GNProblem
    from inverse.gn.window import jacobian_at
    from inverse.mpi_evaluator import MPIEvaluator, serve_forever
    from inverse.posterior import laplace_covariance
    from inverse.residuals import ObservationSet
    from inverse.share_plan import plan_shares, round_robin
    from problem.identifiability import FE_JACOBIAN, _records, build_identifiability
    from problem.runs import parse_range
    from problem.setup import build_setup, init_petsc
    from problem.spec import ForwardSpec, default_cache_dir

    comm = MPI.COMM_WORLD
    init_petsc((), comm)
    spec = ForwardSpec(args.case, n_modes=args.n_modes, f_max=args.f_max,
                       cache_dir=args.cache_dir or default_cache_dir())  # fmt: skip
    setup = build_setup(spec, comm)
    if comm.rank != 0:
        serve_forever(comm)
        _answer_sends(comm)
        return
    v = setup.case.simulation.speed_kmh
    ident = build_identifiability(spec, setup.layout_full.zeros(), [f"force@{v:g}"],
                                  spans=parse_range(args.spans))  # fmt: skip
    par = ident.parameters
    ev = MPIEvaluator(comm, ident.factory, ownership=args.ownership)
    theta = ident.theta.copy()
    t0 = time.perf_counter()
    warm = ev.map([EvalRequest(theta)] * comm.size)  # every rank: numba, basis rows
    t_warm = time.perf_counter() - t0
    t_full = float(np.median([r.wall_time for r in warm]))
    (r0,) = ev.map([EvalRequest(theta)])
    obs = ObservationSet(_records(ident, r0, {"force": 2.0, "contact_height": 1e-3},
                                  ("offset", "shift", "stretch")))  # fmt: skip
    m_all = len(par)
    free = np.arange(m_all)
    if args.max_columns and args.max_columns < m_all:
        free = np.unique(np.linspace(0, m_all - 1, args.max_columns).round().astype(int))
    if args.per_span:  # the first K columns of each span: K columns at each restart point
        free = np.concatenate([np.flatnonzero(par.span == s)[: args.per_span]
                               for s in np.unique(par.span)])  # fmt: skip
    cfg = GNConfig.from_dict(FE_JACOBIAN)
    timed = _TimedEvaluator(ev)
    t0 = time.perf_counter()
    J, _ = jacobian_at(GNProblem(par, obs), timed, theta, None, cfg, free=free)
    t_jac = time.perf_counter() - t0
    (n_full, t_full_run), (n_cols, t_batch) = timed.batches
    reqs, res = timed.results[1]
    col_cost = [r.wall_time for r in res]
    restart_x = [q.restart_x for q in reqs]
    t_shared_batch = ev.t_shared  # rank 0: the incumbent's run for all points + the sends
    alone = []
    if comm.size == 1 and args.alone:  # each column as a batch of one (the cost at K = 1)
        alone = [ev.map([q])[0].wall_time for q in reqs]
    t0 = time.perf_counter()
    prior = np.concatenate([par.prior_std[free], [20.0, 1.0, 0.005]])
    laplace_covariance(J, prior)  # the linear algebra of one LM step (an SVD of [J; prior])
    t_la = time.perf_counter() - t0
    # the serial costs, from all parameters' restart positions (span of each parameter)
    span = par.span
    pos_of = {}
    for i in range(m_all):
        x_at = par.x[par.span == span[i]].min()
        pos_of[i] = float(x_at - cfg.column_margin)
    col_hint = [ev._forward.cost_hint(q)[1] for q in reqs]
    col_owner = round_robin(len(reqs), comm.size)
    if args.ownership == "planned":
        col_owner = plan_shares([ev._forward.cost_hint(q) for q in reqs], comm.size)
    x_end = float(ev._forward.x_grid[-1])
    inc_once, share_bytes, t_msg = _shared_costs(ev, reqs, list(pos_of.values()), comm)
    Path(args.result).write_text(json.dumps({
        "ranks": comm.size, "columns": int(n_cols), "m_all": int(m_all),
        "t_batch": t_batch, "t_jacobian_at": t_jac, "t_full_run": t_full_run, "t_full": t_full,
        "t_warm": t_warm, "t_la": t_la, "t_rank0_other": t_jac - t_full_run - t_batch,
        "col_cost": col_cost, "col_restart_x": restart_x, "col_index": free.tolist(),
        "col_alone": alone, "all_restart_x": [pos_of[i] for i in range(m_all)],
        "x_start": float(setup.case.mast_x[setup.case.simulation.contact_start_mast - 1]),
        "per_rank": list(ev.rank_simulations), "t_shared_batch": t_shared_batch,
        "t_inc_once": inc_once, "share_bytes": share_bytes, "t_msg": t_msg,
        "col_hint": col_hint, "x_end": x_end, "col_owner": col_owner,
    }))  # fmt: skip


def _shared_costs(ev, reqs, all_x, comm) -> tuple[float, int, float]:
    """Measured on rank 0 after the batch: s of the incumbent's one run saving its state at every
    restart point of all m columns (``t_inc_once``), the bytes of those states as one rank's
    message (all points: the largest share) and s to hand it to rank 1 (pickle, send, unpickle,
    a small answer: best of 3; NaN on one rank). Closes the pool: ranks > 0 answer the sends."""
    from problem.restart_states import message_bytes

    fwd = ev._forward
    x_start = fwd.x_grid[0]
    inc_full = fwd.full_theta(reqs[0].incumbent)
    points = sorted({x for x in all_x if x is not None and x > x_start + 1.0})
    t0 = time.perf_counter()
    fwd._save_incumbent(inc_full, points, True, None, fwd.globals_of(reqs[0].incumbent))
    inc_once = time.perf_counter() - t0
    keys = [fwd._key(inc_full, x, True, None, fwd.globals_of(reqs[0].incumbent)) for x in points]
    payload = fwd._restarts.share(keys)
    nbytes = message_bytes(payload)
    ev.close()
    t_msg = float("nan")
    if comm.size > 1:
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            comm.send(payload, dest=1, tag=77)
            comm.recv(source=1, tag=78)
            times.append(time.perf_counter() - t0)
        comm.send(None, dest=1, tag=77)
        t_msg = min(times)
    return inc_once, nbytes, t_msg


def _answer_sends(comm) -> None:
    """Rank 1 after the pool: receive rank 0's timed messages, answer each (None ends)."""
    if comm.rank != 1:
        return
    while comm.recv(source=0, tag=77) is not None:
        comm.send(b"ok", dest=0, tag=78)


def column_costs(base: dict) -> dict:
    """Per restart position the cost of one column in a group of K columns there, ``c(K) = a +
    b / K`` (s): the batched loop reads the shared rows once per step for the K columns. Fitted
    to the median cost of the position's K_x columns of the measured batch and, when measured
    (``--alone``), its columns' median cost as batches of one; else ``c(K)`` is the batch's
    median for every K (the cost at K_x: optimistic for smaller groups)."""
    by_x: dict = {}
    for j, rx in enumerate(base["col_restart_x"]):
        by_x.setdefault(rx, []).append(j)
    alone = base.get("col_alone") or []
    out = {}
    for rx, js in by_x.items():
        c_k = statistics.median(base["col_cost"][j] for j in js)
        k = len(js)
        if alone and k > 1:
            c_1 = statistics.median(alone[j] for j in js)
            b = max(c_1 - c_k, 0.0) / (1.0 - 1.0 / k)
            out[rx] = (c_1 - b, b)
        else:
            out[rx] = (c_k, 0.0)
    return out


def owners(restart_x, n, how: str, hint=None) -> list[int]:
    """Rank of each column: ``round-robin`` (j % n), ``blocked`` (rank r takes the r-th
    contiguous run of columns, in track order) or ``planned`` (``inverse.share_plan``, as
    ``MPIEvaluator`` deals a ``CatenaryForward``'s batch: ``hint(x)`` = its cost hint, m)."""
    from inverse.share_plan import plan_shares, round_robin

    m = len(restart_x)
    if how == "blocked":
        return [(j * n) // m for j in range(m)]
    if how == "planned":
        return plan_shares([(x, hint(x)) for x in restart_x], n)
    return round_robin(m, n)


def projected(model, restart_x, n, t_fixed, t_msg, how="round-robin", hint=None):
    """Iteration time on ``n`` ranks (s): the incumbent's one run for all restart points and
    the serial part (``t_fixed``), rank 0's sends of the states (``n - 1`` messages of
    ``t_msg`` s, one after the other), then the slowest rank's columns: per restart position
    its K columns there cost ``K c(K)`` (one batched loop); ownership :func:`owners`."""
    groups = [dict() for _ in range(n)]
    for x, r in zip(restart_x, owners(restart_x, n, how, hint), strict=True):
        groups[r][x] = groups[r].get(x, 0) + 1
    mean = tuple(statistics.mean(v[i] for v in model.values()) for i in (0, 1))

    def cost(x, k):
        a, b = model.get(x, mean)
        return k * a + b

    batch = max(sum(cost(x, k) for x, k in g.items()) for g in groups)
    return t_fixed + (n - 1) * t_msg + batch, batch


def projected_windows(model, restart_x, n, t_inc, x_start, t_serial, t_msg):
    """Concurrent windows on ``n`` ranks (s): one window per restart point (its columns), each
    an own Gauss-Newton iteration on ``n // W`` ranks: its serial part (the trial step's full
    run + linear algebra), the incumbent's run to its restart point (``t_inc`` scaled by the
    distance from the contact start to the point over that to the last point), the sends, and
    its slowest rank's columns (all at one point: K = ceil(k / q) per rank). Returns (iteration
    on n ranks, the same W iterations one after the other on one rank), or None if n < W."""
    counts: dict = {}
    for x in restart_x:
        counts[x] = counts.get(x, 0) + 1
    w = len(counts)
    if n < w:
        return None
    q = n // w
    mean = tuple(statistics.mean(v[i] for v in model.values()) for i in (0, 1))
    last = max((x for x in counts if x is not None), default=x_start)

    def inc(x):
        return 0.0 if x is None or last <= x_start else t_inc * (x - x_start) / (last - x_start)

    def cols(x, k, ranks):
        a, b = model.get(x, mean)
        kk = math.ceil(k / ranks)
        return kk * a + b

    par = max(t_serial + inc(x) + (q - 1) * t_msg + cols(x, k, q) for x, k in counts.items())
    one = sum(t_serial + inc(x) + cols(x, k, 1) for x, k in counts.items())
    return par, one


def project_costs(base: dict, ranks, t_msg: float | None = None) -> None:
    """Print the projection from measured costs (:func:`column_costs`, :func:`projected`)."""
    model = column_costs(base)
    t_inc = float(base.get("t_inc_once", 0.0))
    t_serial = base["t_full_run"] + base["t_la"] + max(base["t_rank0_other"], 0.0)
    t_fixed = t_inc + t_serial
    t_msg = 0.0 if t_msg is None or math.isnan(t_msg) else float(t_msg)
    xs = base["all_restart_x"]
    t1, _ = projected(model, xs, 1, t_fixed, 0.0)
    fit = ", ".join(f"{x:.0f} m: {a:.3f} + {b:.3f}/K" for x, (a, b) in sorted(model.items(),
                    key=lambda kv: -1.0 if kv[0] is None else kv[0]))  # fmt: skip
    print(
        f"projection for all {base['m_all']} columns: the incumbent's run for all restart points "
        f"once on rank 0 ({t_inc:.2f} s), its states sent to each rank ({t_msg * 1e3:.1f} ms per "
        f"rank, one after the other; {base.get('share_bytes', 0) / 1e6:.2f} MB), serial part "
        f"{t_serial:.2f} s per iteration (the trial step's full run + linear algebra + rest); "
        f"a column in a group of K at its restart point costs c(K) s: {fit}"
    )
    hints: dict = {}
    for x, h in zip(base["col_restart_x"], base.get("col_hint") or [], strict=False):
        hints.setdefault(x, []).append(h)
    x_end = float(base.get("x_end", max(x for x in xs if x is not None) + 1.0))

    def hint(x):  # m: the forward's cost hint of a column restarted at x
        if x in hints:
            return statistics.median(hints[x])
        return x_end - (base["x_start"] if x is None else x)

    print("ranks  columns per rank  iteration (s) and efficiency: planned (MPIEvaluator "
          "ownership='planned': the forward's cost hints) | round-robin | blocked")  # fmt: skip
    for n in ranks:
        msg = t_msg if n > 1 else 0.0
        row = [projected(model, xs, n, t_fixed, msg, how, hint)[0]
               for how in ("planned", "round-robin", "blocked")]  # fmt: skip
        cols = math.ceil(base["m_all"] / n)
        print(f"{n:5d}  {cols:16d}  " + " | ".join(f"{t:8.2f} {t1 / (n * t):5.2f}" for t in row))
    n_w = len(set(xs))
    print(f"concurrent windows ({n_w}: one per restart point, each its own iteration with its "
          "serial part and its incumbent's run, on ranks // windows ranks; efficiency against "
          "the same windows one after the other on one rank):")  # fmt: skip
    for n in ranks:
        pw = projected_windows(model, xs, n, t_inc, base["x_start"], t_serial,
                               t_msg if n > 1 else 0.0)  # fmt: skip
        if pw is not None:
            print(f"{n:5d}  iteration {pw[0]:.2f} s  efficiency {pw[1] / (n * pw[0]):.2f}")


def costs_of_ident(path: str) -> dict:
    """The measured costs of a ``catenary identifiability`` run (its ident.nc): each column's
    wall time and restart position; a full run's wall time: the median of the full-run columns
    (the run's first full run also loaded the basis and the compiled kernel)."""
    import numpy as np
    import xarray as xr

    with xr.open_dataset(path) as ds:
        wall = [float(v) for v in ds.column_wall_time.values]
        rx = [None if np.isnan(v) else float(v) for v in ds.column_restart_x.values]
        x0 = float(ds.attrs.get("contact_start_x_m", -math.inf))
        full = [w for w, x in zip(wall, rx, strict=True) if x is None or x <= x0 + 1.0]
        t_full = float(np.median(full)) if full else float(ds.attrs.get("full_run_wall_s"))
    return {"col_cost": wall, "col_restart_x": rx, "all_restart_x": rx, "m_all": len(wall),
            "x_start": x0, "t_full_run": t_full, "t_la": 0.0,
            "t_rank0_other": 0.0}  # fmt: skip


def ask_cost(k_values) -> dict:
    """s of scikit-optimize ``ask(n_points=k)`` on a GP with 8 points (as benchmarks/scaling.py)."""
    import numpy as np

    from inverse.bo.optimiser import BOConfig, _make_optimizer

    rng = np.random.default_rng(0)
    bounds = np.array([[-0.025, 0.025], [-0.025, 0.025]])
    out = {}
    for k in k_values:
        opt = _make_optimizer(bounds, BOConfig(n_initial_points=4, gp_restarts=2), seed=0)
        for _ in range(8):
            p = rng.uniform(bounds[:, 0], bounds[:, 1])
            opt.tell(list(map(float, p)), float(np.sum(p**2)))
        t0 = time.perf_counter()
        opt.ask(n_points=k)
        out[k] = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--case", default="ca220-small")
    p.add_argument("--spans", default="3:4", help="FIRST:LAST spans whose parameters are columns")
    p.add_argument("--n-modes", type=int, default=None)
    p.add_argument("--f-max", type=float, default=None, help="Hz (default 20 without --n-modes)")
    p.add_argument("--default-basis", action="store_true",
                   help="the identification default basis (no --n-modes, no --f-max)")  # fmt: skip
    p.add_argument("--cache-dir", default=None)
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--max-columns", type=int, default=None, help="measure K columns, project m")
    p.add_argument("--per-span", type=int, default=None,
                   help="measure the first K columns of each span, project m")  # fmt: skip
    p.add_argument("--ownership", default="round-robin", choices=["round-robin", "planned"],
                   help="how MPIEvaluator deals the measured batch")  # fmt: skip
    p.add_argument("--alone", action="store_true",
                   help="on 1 rank also time each column as a batch of one (c(K) fit)")  # fmt: skip
    p.add_argument("--project", type=int, nargs="+", default=[16, 64])
    p.add_argument("--ask", type=int, nargs="+", default=[16], help="BO ask(n_points=k)")
    p.add_argument(
        "--from-ident",
        default=None,
        help="project from the Jacobian batch of a `catenary identifiability` ident.nc",
    )
    p.add_argument("--results-dir", default=None, help="where each R's measured costs are kept")
    p.add_argument("--reuse", action="store_true", help="project from kept costs, no new run")
    p.add_argument("--result", default=None, help=argparse.SUPPRESS)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.from_ident:
        print(f"measured batch of {args.from_ident} (column wall times as each rank saw them)")
        project_costs(costs_of_ident(args.from_ident), sorted({1, 2, *args.project}))
        return 0
    if args.f_max is None and args.n_modes is None and not args.default_basis:
        args.f_max = 20.0
    if args.child:
        child(args)
        return 0
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    rows = []
    for r in args.ranks:
        cmd = ["mpirun", "-n", str(r), "--oversubscribe", sys.executable]
        cmd += ["-m", "benchmarks.jacobian_scaling", "--child"]
        cmd += ["--case", args.case, "--spans", args.spans]
        if args.n_modes:
            cmd += ["--n-modes", str(args.n_modes)]
        elif args.f_max is not None:
            cmd += ["--f-max", str(args.f_max)]
        else:
            cmd += ["--default-basis"]
        if args.cache_dir:
            cmd += ["--cache-dir", args.cache_dir]
        if args.max_columns:
            cmd += ["--max-columns", str(args.max_columns)]
        if args.per_span:
            cmd += ["--per-span", str(args.per_span)]
        if args.alone:
            cmd += ["--alone"]
        cmd += ["--ownership", args.ownership]
        result = Path(args.results_dir or ".") / f"jacobian_scaling_{r}.json"
        if not (args.reuse and result.exists()):
            result.unlink(missing_ok=True)
            out = subprocess.run(cmd + ["--result", str(result.resolve())], capture_output=True,
                                 text=True, env=env, cwd=ROOT)  # fmt: skip
            if out.returncode or not result.exists():
                print(out.stdout + out.stderr)
                return 1
        rows.append(json.loads(result.read_text()))
    one = next((x for x in rows if x["ranks"] == 1), None)
    x = rows[-1]
    print(f"case {args.case}, spans {args.spans}, {x['m_all']} parameters "
          f"({x['columns']} columns measured); one Jacobian batch at the design")  # fmt: skip
    print("ranks  batch(s)  speed-up  efficiency  column mean(s)  full run(s)  rank-0 other(s)"
          "  evaluations per rank")  # fmt: skip
    for x in rows:
        su = one["t_batch"] / x["t_batch"] if one else float("nan")
        mean = sum(x["col_cost"]) / len(x["col_cost"])
        print(f"{x['ranks']:5d}  {x['t_batch']:8.2f}  {su:8.2f}  {su / x['ranks']:10.2f}  "
              f"{mean:14.3f}  {x['t_full_run']:11.3f}  {x['t_rank0_other'] + x['t_la']:15.3f}"
              f"  {x['per_rank']}")  # fmt: skip
    print("where the time went (busy = the summed wall time of a rank's columns):")
    print("ranks  busy per rank(s)  balance (mean/max busy)  MPI overhead (batch - max busy, s)"
          "  column slowdown vs 1 rank (contention)")  # fmt: skip
    for x in rows:
        n = x["ranks"]
        own = x.get("col_owner") or [j % n for j in range(len(x["col_cost"]))]
        busy = [sum(c for c, o in zip(x["col_cost"], own, strict=True) if o == r)
                for r in range(n)]  # fmt: skip
        slow = (sum(x["col_cost"]) / sum(one["col_cost"])) if one else float("nan")
        print(f"{n:5d}  {' '.join(f'{b:.2f}' for b in busy):>16}  "
              f"{statistics.mean(busy) / max(busy):23.2f}  {x['t_batch'] - max(busy):34.3f}"
              f"  {slow:38.2f}")  # fmt: skip
    two = next((x for x in rows if x["ranks"] > 1), None)
    if two is not None:
        print(f"states of all restart points as one rank's message: {two['share_bytes']} B, "
              f"handed to rank 1 in {two['t_msg'] * 1e3:.2f} ms (pickle, send, unpickle; "
              f"best of 3); rank 0's time on the states in the {two['ranks']}-rank batch "
              f"{two['t_shared_batch']:.2f} s; the incumbent's run for all points "
              f"{two['t_inc_once']:.2f} s")  # fmt: skip
    project_costs(one or rows[0], sorted({1, *args.ranks, *args.project}),
                  None if two is None else two["t_msg"])  # fmt: skip
    asks = ask_cost(args.ask)
    per_point = statistics.mean(v / k for k, v in asks.items())
    measured = ", ".join(f"k={k}: {v:.2f} s" for k, v in asks.items())
    print("BO beside it: scikit-optimize ask(n_points=k) on a GP of 8 points (serial, rank 0; "
          f"one GP refit per point): {measured}; {per_point:.3f} s per point, so "
          f"ask(n_points=64) ~ {64 * per_point:.1f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
