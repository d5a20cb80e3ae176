"""What one identification candidate costs on the full case, and where the time goes.

The FE forward of the identification (``problem.forward.CatenaryForward``, 12 000 modes of the
cached design basis, causality restart): an as-built incumbent (seeded dropper draw), then
candidates that change one dropper pair of span 10 by a few millimetres and restart from the
incumbent's state saved at the span's first mast. Per candidate it prints the wall time of the
call and its parts: static solve (Newton from the design), the dynamics (``simulate``: modal
system + time loop + filter + dataset) with the time loop separately, and the rest (sampling
the force on the grid). The incumbent's own run (once per incumbent) is printed apart.

Usage: python -m benchmarks.simulate_candidate [--case ca220] [--n-modes 12000] [--repeat 3]
       [--from-design]     (the candidate's static solve: Newton from the design, instead of
                            the forward's full Newton from the incumbent's displacement)
       [--stop-spans K]    (the candidate's run stops K spans after the restart mast:
                            ``EvalRequest.stop_x``; samples after it are NaN)
       [--profile]         (cProfile of the last candidate, top 25 by cumulative time)

Needs the basis in the cache (``$CATENARY_CACHE_DIR`` or ``~/.cache/catenary``).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="ca220")
    ap.add_argument("--n-modes", type=int, default=12000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--from-design", action="store_true")
    ap.add_argument("--stop-spans", type=int, default=None)
    args = ap.parse_args()

    import numpy as np
    from mpi4py import MPI

    import fem.dynamics as dyn
    from inverse.evaluator import EvalRequest
    from problem.forward import CatenaryForward, sample_grid
    from problem.parameters import as_built_reference
    from problem.setup import build_setup
    from problem.spec import ForwardSpec, default_cache_dir

    t0 = time.perf_counter()
    spec = ForwardSpec(case=args.case, n_modes=args.n_modes, cache_dir=default_cache_dir())
    setup = build_setup(spec, MPI.COMM_SELF)
    print(f"{args.case}, {args.n_modes} modes: setup {time.perf_counter() - t0:.2f} s; "
          f"host load average {os.getloadavg()}")  # fmt: skip
    layout = setup.layout_full
    names = [p.name for p in layout.parameters if p.kind == "L_d" and p.span == 10]
    sub = layout.subset(names[:2])
    inc_full = as_built_reference(setup.case, 3, dropper_spans="all")
    fwd = CatenaryForward(setup, sub, sample_grid(setup), base_theta=inc_full)
    restart_x = float(setup.case.mast_x[9])  # the first mast of span 10
    inc_theta = np.array([inc_full[layout.index(n)] for n in sub.names])
    incumbent = fwd.full_theta(inc_theta)  # == inc_full

    timers = {"static": 0.0, "simulate": 0.0}
    last = {}
    real_static, real_simulate = fwd.static_state, dyn.simulate

    def timed_static(theta, incumbent_full=None):
        t = time.perf_counter()
        try:
            if args.from_design:
                return real_static(theta)
            return real_static(theta, incumbent_full)
        finally:
            timers["static"] += time.perf_counter() - t

    def timed_simulate(*a, **k):
        t = time.perf_counter()
        try:
            last["ds"] = real_simulate(*a, **k)
            return last["ds"]
        finally:
            timers["simulate"] += time.perf_counter() - t

    print(
        "candidate static solve: "
        + (
            "Newton from the design"
            if args.from_design
            else "full Newton from the incumbent's u (the forward's default)"
        )
    )
    stop_x = None
    if args.stop_spans is not None:
        stop_x = float(setup.case.mast_x[9 + args.stop_spans])
        print(f"the candidate's run stops at x = {stop_x:.1f} m ({args.stop_spans} spans on)")
    fwd.static_state = timed_static
    dyn.simulate = timed_simulate
    t = time.perf_counter()
    fwd.run(incumbent, restart_x, incumbent)  # the incumbent's run with its saved state
    print(f"incumbent run (once per incumbent): {time.perf_counter() - t:.2f} s")
    rng = np.random.default_rng(0)
    for k in range(args.repeat):
        theta = inc_theta + rng.uniform(-0.006, 0.006, len(sub))
        req = EvalRequest(theta=theta, restart_x=restart_x, incumbent=inc_theta, stop_x=stop_x)
        for key in timers:
            timers[key] = 0.0
        prof = None
        if args.profile and k == args.repeat - 1:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        t = time.perf_counter()
        res = fwd(req)
        wall = time.perf_counter() - t
        if prof is not None:
            prof.disable()
        loop = res.info["sim_wall_s"]
        a = last["ds"].attrs
        n_steps = round(a["simulated_time_s"] / a["time_step_s"])
        print(
            f"candidate {k + 1}: {wall:.3f} s = static {timers['static']:.3f} s + simulate "
            f"{timers['simulate']:.3f} s (time loop {loop:.3f} s = {n_steps} steps x "
            f"{1e6 * loop / n_steps:.0f} us, the rest of simulate "
            f"{timers['simulate'] - loop:.3f} s) + other {wall - sum(timers.values()):.3f} s; "
            f"restarted {res.info['restarted']}, {res.force.size} force samples, "
            f"mean {float(np.nanmean(res.force)):.2f} N"
        )
        if prof is not None:
            import pstats

            pstats.Stats(prof).sort_stats("cumtime").print_stats(25)


if __name__ == "__main__":
    main()
