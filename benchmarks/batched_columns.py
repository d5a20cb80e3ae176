"""The Jacobian columns of a span window: batched time loop against separate candidates.

The FE forward of the identification (``problem.forward.CatenaryForward``, the identification
default basis: modes below 60 Hz, or ``--n-modes``), an as-built incumbent (seeded dropper
draw), and the 19 default columns of span ``--span``'s window (its 16 droppers and the
messenger height, steady-arm height and stagger at its last mast), 0.2 mm each, float64 rows,
all restarted from the incumbent's state ``--margin`` m before the span and run to the end.
In one run, alternating, best of ``--repeat``:

- the 19 columns as 19 separate candidates (:func:`_separate`: each its full Newton from the
  incumbent's state and the single-run kernel) against one ``CatenaryForward.batch`` call
  (``fem.static.solve_static_batch`` for the static solves, one batched time loop); the
  static solves alone, full Newton and ``solve_static_batch``;
- the time loop alone, per candidate and step, for K = 1, 2, 4, ... candidates in one
  ``run_modal_batch`` call against the single-run kernel (``run_modal``), ``--steps`` steps;
- bytes per candidate-step (counted: modal state q, qd, qdd read twice and written once per
  candidate, 72 n B; shared, once per step for all K: Newmark coefficients read twice, 8
  contact rows, psi written and read, the dropper rows of the union window, the loaded dropper
  rows, the steady-arm rows in the window, the Gram sums on a new element), and the
  read+write bandwidth measured (``benchmarks/bandwidth.py``'s ``measure``) at the working set
  of each K, so the bound ``bytes / bandwidth`` per candidate-step is of the same run.

- ``--profile``: where the time of one column goes, separate (one ``_single``) and batched
  (one ``batch`` of all columns, per column): cumulative seconds (cProfile) in the static
  solve, the incumbent's tangent, the projection of the static state (``modal_system`` /
  ``batch_member``, ``follow_static_change``), the time loop and the result's dataset.

Usage: python -m benchmarks.batched_columns [--case ca220-small] [--n-modes N] [--span 3]
       [--repeat 2] [--ks 1 2 4 8 16 19] [--steps 1500] [--cache-dir DIR] [--profile]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")

STEP = 2e-4  # m, the finite-difference step of a column


def _window_names(layout, span: int) -> list[str]:
    droppers = [p.name for p in layout.parameters if p.kind == "L_d" and p.span == span]
    masts = [p.name for p in layout.parameters if p.kind != "L_d" and p.mast == span + 1]
    return droppers + masts


def _separate(fwd, req):
    """A column as a separate candidate: its full Newton from the incumbent's static state
    (``CatenaryForward.static_state``) and the single-run kernel; the filtered force (N)."""
    theta, inc = fwd.full_theta(req.theta), fwd.full_theta(req.incumbent)
    static = fwd.static_state(theta, inc)
    return fwd.force(fwd.run(theta, req.restart_x, inc, float64=True, static=static))


def _shared_bytes(n: int, stats, row_bytes: int = 8) -> float:
    """Shared bytes per step of the batched loop (mean over its steps), n modes."""
    steps = max(int(stats[0]), 1)
    m_u, loaded, sa, gram = (float(v) / steps for v in stats[1:5])
    coeff = 2 * 3 * 8 * n  # g, c_q, c_qd in both passes
    contact = 8 * row_bytes * n + 2 * 2 * 8 * n  # 8 rows; psi written, then read
    rows = (m_u + loaded + sa) * row_bytes * n
    gram_b = gram * (8 * n + 8 * row_bytes * n + m_u * row_bytes * n)  # amortised
    return coeff + contact + rows + gram_b


def _tiled(members, states, t: int):
    """Members and states on the basis with every mode split into ``t`` equal copies (shapes
    and modal coordinates / sqrt(t)): the same physics with t times the modes, so the time
    loop's traffic is that of a t times larger basis."""
    from dataclasses import replace

    import numpy as np

    from fem.newmark_kernel import CANDIDATE_FIELDS, candidate_system

    r = 1.0 / np.sqrt(t)
    base = members[0][0]
    big = replace(
        base,
        omega2=np.tile(base.omega2, t),
        cdamp=np.tile(base.cdamp, t),
        Phi=np.ascontiguousarray(np.tile(base.Phi, (1, t)) * r),
        D=np.ascontiguousarray(np.tile(base.D, (1, t)) * r),
        _gdd_cache=None,
        _karr_cache=None,
        rows_key=None,
    )
    out_m = [(candidate_system(big, **{f: getattr(m, f) for f in CANDIDATE_FIELDS}), g)
             for m, g in members]  # fmt: skip
    out_s = []
    for st in states:
        x = st.copy()
        x.q, x.qd, x.qdd = (np.tile(a, t) * r for a in (st.q, st.qd, st.qdd))
        out_s.append(x)
    return out_m, out_s


# (label, module file suffix, function name) of the profile's rows
_PROFILE_ROWS = (
    ("static solve (full Newton)", "fem/static.py", "solve_static"),
    ("  of which the tangent factorisation", "fem/static.py", "incumbent_tangent"),
    ("static survey values", "problem/surveys.py", "survey_values"),
    ("projection: modal_system", "fem/modal_system.py", "modal_system"),
    ("projection: batch_member", "fem/modal_system.py", "batch_member"),
    ("restart state: follow_static_change", "fem/restart.py", "follow_static_change"),
    ("time loop: run_modal (single kernel)", "fem/newmark_kernel.py", "run_modal"),
    ("time loop: run_modal_batch", "fem/newmark_kernel.py", "run_modal_batch"),
    ("result dataset: _build_dataset", "fem/dynamics.py", "_build_dataset"),
    ("result dataset: _finish (filter, statistics)", "fem/dynamics.py", "_finish"),
    ("forward: force / contact_height on the grid", "problem/forward.py", "force"),
)


def _profile(label: str, fn, per: int) -> None:
    """Run ``fn`` once under cProfile and print the cumulative time of :data:`_PROFILE_ROWS`
    divided by ``per`` (s per column)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    fn()
    prof.disable()
    wall = time.perf_counter() - t
    st = pstats.Stats(prof).stats
    print(f"\n{label}: {wall:.2f} s wall, per column {wall / per:.3f} s (cumulative, cProfile):")
    for name, suffix, func in _PROFILE_ROWS:
        cum = sum(v[3] for (f, _l, fn_), v in st.items() if fn_ == func and f.endswith(suffix))
        if cum > 0:
            print(f"  {name:46s} {cum / per:8.3f} s")


def _print_end_to_end(reqs, sep, bat, stat, stat_b, statics, sb, worst, repeat) -> None:
    import numpy as np

    du = max(float(np.max(np.abs(a.u - b.u))) for a, b in zip(statics, sb, strict=True))
    k = len(reqs)
    args = argparse.Namespace(repeat=repeat)
    print(f"\n{k} columns, end to end (static solves included), best of {args.repeat}:")
    print(f"  separate (full Newton + single kernel x {k}): {min(sep):.2f} s  (all: "
          f"{', '.join(f'{v:.2f}' for v in sep)})")  # fmt: skip
    ratio = min(bat) / min(sep)
    print(f"  batched  (CatenaryForward.batch):        {min(bat):.2f} s  (all: "
          f"{', '.join(f'{v:.2f}' for v in bat)}) -> {ratio:.3f} of separate")  # fmt: skip
    print(f"  of which the {k} static solves (full Newton from the incumbent): {min(stat):.2f} s;"
          f" solve_static_batch: {min(stat_b):.2f} s (max |du| {du:.1e} m)")  # fmt: skip
    print(f"  max |F_batch - F_single| over the columns: {worst:.1e} N")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="ca220-small")
    ap.add_argument("--n-modes", type=int, default=None)
    ap.add_argument("--span", type=int, default=3)
    ap.add_argument("--margin", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--ks", type=int, nargs="+", default=[1, 2, 4, 8, 16, 19])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--tile", type=int, default=1)
    ap.add_argument("--loop-only", action="store_true")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()

    import numpy as np
    from mpi4py import MPI

    from benchmarks.bandwidth import measure
    from fem.modal_system import batch_member, modal_system
    from fem.newmark_kernel import LAST_BATCH_STATS, run_modal, run_modal_batch
    from fem.restart import follow_static_change
    from fem.static import solve_static_batch
    from inverse.evaluator import EvalRequest
    from problem.forward import CatenaryForward, sample_grid
    from problem.parameters import as_built_reference
    from problem.setup import build_setup
    from problem.spec import ForwardSpec, default_cache_dir

    t0 = time.perf_counter()
    cache = args.cache_dir or default_cache_dir()
    spec = ForwardSpec(case=args.case, n_modes=args.n_modes, cache_dir=cache)
    setup = build_setup(spec, MPI.COMM_SELF)
    layout = setup.layout_full
    names = _window_names(layout, args.span)
    sub = layout.subset(names)
    inc_full = as_built_reference(setup.case, 3, dropper_spans="all")
    fwd = CatenaryForward(setup, sub, sample_grid(setup), base_theta=inc_full)
    inc = np.array([inc_full[layout.index(n)] for n in sub.names])
    restart = float(setup.case.mast_x[args.span - 1]) - args.margin
    reqs = []
    for j in range(len(names)):
        theta = inc.copy()
        theta[j] += STEP
        reqs.append(EvalRequest(theta, restart_x=restart, incumbent=inc, jacobian=True))
    n = setup.n_modes or int(np.asarray(setup.basis.frequency_hz).size)
    print(f"{args.case}: {n} modes, setup {time.perf_counter() - t0:.1f} s; span {args.span}: "
          f"{len(reqs)} columns restarted at x = {restart:.1f} m")  # fmt: skip
    print(f"host load average {os.getloadavg()}")

    # warm-up: compiles, the incumbent's static state and its run with the saved state
    fwd.batch(reqs[:2])
    _separate(fwd, reqs[0])

    if args.profile:
        _profile("one column as a separate candidate", lambda: _separate(fwd, reqs[-1]), 1)
        _profile(f"{len(reqs)} columns batched (CatenaryForward.batch)",
                 lambda: fwd.batch(reqs), len(reqs))  # fmt: skip
    sep, bat, stat, stat_b = [], [], [], []
    worst = 0.0
    inc_f = fwd.full_theta(inc)
    for _ in range(0 if args.loop_only else args.repeat):
        t = time.perf_counter()
        singles = [_separate(fwd, r) for r in reqs]
        sep.append(time.perf_counter() - t)
        t = time.perf_counter()
        batch = fwd.batch(reqs)
        bat.append(time.perf_counter() - t)
        worst = max(worst, max(float(np.max(np.abs(a - b.force)))
                               for a, b in zip(singles, batch, strict=True)))  # fmt: skip
        t = time.perf_counter()
        statics = [fwd.static_state(fwd.full_theta(r.theta), inc_f) for r in reqs]
        stat.append(time.perf_counter() - t)
        inc_static = fwd._incumbent_static[next(reversed(fwd._incumbent_static))]
        devs = [setup.deviations(fwd.full_theta(r.theta)) for r in reqs]
        t = time.perf_counter()
        sb = solve_static_batch(setup.model, setup.design, devs, MPI.COMM_SELF,
                                initial=inc_static)  # fmt: skip
        stat_b.append(time.perf_counter() - t)
    if args.loop_only:
        statics = [fwd.static_state(fwd.full_theta(r.theta), inc_f) for r in reqs]
    else:
        _print_end_to_end(reqs, sep, bat, stat, stat_b, statics, sb, worst, args.repeat)
    # the time loop alone: K candidates in one call vs the single kernel
    s = setup
    shared, _geo, pm = modal_system(s.model, s.nominal, s.basis, s.n_modes,
                                    basis_static=s.nominal, float32_rows=False)  # fmt: skip
    members = [batch_member(shared, s.model, st, True) for st in statics]
    st0 = fwd._incumbent_run(inc_f, restart, True, None).state
    states = [follow_static_change(st0, geo, pm) for _sys, geo in members]
    if args.tile > 1:
        members, states = _tiled(members, states, args.tile)
        n = members[0][0].n_modes
        t_ = args.tile
        print(f"\nthe time loop on the basis tiled {t_} times: {n} modes (each mode split "
              f"into {t_} copies of shape / sqrt({t_}): the same dynamics)")  # fmt: skip
    steps = args.steps
    opts = dict(float32_rows=False)
    run_modal(members[0][0], states[0].copy(), 10, **opts)
    run_modal_batch([m[0] for m in members[:2]], [x.copy() for x in states[:2]], 10, **opts)
    singles_t = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        run_modal(members[0][0], states[0].copy(), steps, **opts)
        singles_t.append(time.perf_counter() - t)
    single_us = 1e6 * min(singles_t) / steps
    print(f"\ntime loop alone, {steps} steps from the restart, float64 rows, best of "
          f"{args.repeat}; single-run kernel: {single_us:.1f} us/step")  # fmt: skip
    print(
        "   K | us/step | us per cand-step | x single | B/cand-step | working set | "
        "GB/s (r+w, same run) | bound us/cand-step | x bound"
    )
    dt = float(st0.time_step)
    for kk in args.ks:
        kk = min(kk, len(members))
        idx = [i % len(members) for i in range(kk)]
        ts = []
        for _ in range(args.repeat):
            sts = [states[i].copy() for i in idx]
            t = time.perf_counter()
            run_modal_batch([members[i][0] for i in idx], sts, steps, **opts)
            ts.append(time.perf_counter() - t)
        per_step = 1e6 * min(ts) / steps
        per_cand = per_step / kk
        shared_b = _shared_bytes(n, LAST_BATCH_STATS)
        b_cand = 72 * n + shared_b / kk
        ws = (24 * n * kk + shared_b) / 2**20  # MiB touched per step
        _r, rw = measure(max(ws, 0.25), 2)
        bound = b_cand / (rw * 1e3)  # us
        print(f"  {kk:2d} | {per_step:7.0f} | {per_cand:16.1f} | {single_us / per_cand:8.2f} | "
              f"{b_cand / 1e6:8.3f} MB | {ws:8.2f} MiB | {rw:20.1f} | {bound:18.1f} | "
              f"{per_cand / bound:7.2f}")  # fmt: skip
    print(f"(dt = {dt * 1e3:.2f} ms: real time is {dt * 1e6:.0f} us per step)")


if __name__ == "__main__":
    main()
