"""The discretisation error of the identification defaults against a finer model, beside the noise.

One as-built geometry (Table 3 brackets, seeded dropper draw) is simulated with the
identification's default discretisation (modes below ``--f-max`` Hz, the case's time step and
element size) and with each refinement alone: ``--converged-modes`` modes, the time step times
``--dt-factor``, the element size times ``--element-factor`` (its own basis below the same
``--f-max``; 0 skips it). Printed per refinement: the RMS (N) over the analysis sector of the
difference of the contact force low-passed at the case's filter cutoff (20 Hz for CA-220),
beside the std of the same filter applied to white noise of ``--noise-std`` N (what the
identification's misfit sees of the measuring noise), and the rule: a default is fine when its
error is below half that filtered noise.

Each run's filtered force is journaled in ``--work`` (one ``.npz`` per variant, written
atomically), so a rerun resumes and reprints.

Usage: python -m studies.discretisation [--case ca220] [--seed 1] [--f-max 60]
       [--converged-modes 12000] [--dt-factor 0.5] [--element-factor 0.5] [--noise-std 2]
       [--cache-dir DIR] [--work DIR]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMPI_MCA_ess_singleton_isolated", "1")

RULE = 0.5  # a discretisation error below this fraction of the filtered noise std is negligible


def _variants(args) -> list[tuple[str, dict]]:
    """(name, what changes) for the default and each refinement."""
    out = [("default", {})]
    if args.converged_modes:
        out.append((f"{args.converged_modes} modes", {"n_modes": args.converged_modes}))
    if args.dt_factor:
        out.append((f"time step x {args.dt_factor:g}", {"dt_factor": args.dt_factor}))
    if args.element_factor:
        out.append((f"element size x {args.element_factor:g}", {"element": args.element_factor}))
    return out


def _run(args, change: dict):
    """x (m), filtered force (N), modes, wall time (s), cutoff (Hz), dt (s), sector (m)."""
    import numpy as np
    from mpi4py import MPI

    from fem.dynamics import simulate
    from fem.run_settings import RunSettings
    from fem.signal import lowpass
    from problem.parameters import as_built_reference
    from problem.setup import build_setup
    from problem.spec import ForwardSpec

    comm = MPI.COMM_SELF
    if "element" in change:
        from fem.case import load_case

        size = load_case(args.case).simulation.element_size * change["element"]
        spec = ForwardSpec(case=args.case, element_size=size, f_max=args.f_max,
                           cache_dir=args.cache_dir)  # fmt: skip
    elif "n_modes" in change:
        spec = ForwardSpec(case=args.case, n_modes=change["n_modes"], cache_dir=args.cache_dir)
    else:
        spec = ForwardSpec(case=args.case, f_max=args.f_max, cache_dir=args.cache_dir)
    t0 = time.perf_counter()
    setup = build_setup(spec, comm)
    theta = as_built_reference(setup.case, args.seed)
    static = setup.static_state(theta, comm)
    dt = setup.case.simulation.time_step * change.get("dt_factor", 1.0)
    settings = RunSettings(n_modes=setup.n_modes, time_step=dt)
    ds = simulate(setup.model, static, setup.basis, settings, basis_static=setup.nominal)
    cutoff = float(setup.case.simulation.filter_cutoff_hz)
    force = lowpass(ds.contact_force.values, dt, cutoff)
    return {
        "x": np.asarray(ds.x.values),
        "force": force,
        "n_modes": int(ds.attrs["n_modes"]),
        "wall": time.perf_counter() - t0,
        "cutoff": cutoff,
        "dt": dt,
        "sector": np.asarray(ds.attrs["analysis_sector_m"], dtype=float),
    }


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="ca220")
    ap.add_argument("--seed", type=int, default=1, help="dropper draw of the geometry")
    ap.add_argument("--f-max", type=float, default=60.0, help="Hz, the default basis")
    ap.add_argument("--converged-modes", type=int, default=12000, help="0 skips it")
    ap.add_argument("--dt-factor", type=float, default=0.5, help="0 skips it")
    ap.add_argument("--element-factor", type=float, default=0.5, help="0 skips it")
    ap.add_argument("--noise-std", type=float, default=2.0, help="N, raw measuring noise")
    ap.add_argument("--cache-dir", default=None, help="modal basis cache (default: the user's)")
    ap.add_argument("--work", default="out/discretisation", help="journal folder")
    args = ap.parse_args(argv)
    if args.cache_dir is None:
        from problem.spec import default_cache_dir

        args.cache_dir = str(default_cache_dir())
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    from fem.signal import lowpass

    rows = {}
    for name, change in _variants(args):
        path = work / f"{args.case}-seed{args.seed}-{name.replace(' ', '_')}.npz"
        if not path.exists():
            tmp = path.with_name(path.stem + ".tmp.npz")
            np.savez(tmp, **_run(args, change))
            os.replace(tmp, path)
        with np.load(path) as z:
            rows[name] = {k: z[k] for k in z.files}
        print(f"{name}: {int(rows[name]['n_modes'])} modes, {float(rows[name]['wall']):.0f} s")
    ref = rows["default"]
    lo, hi = (float(v) for v in ref["sector"])
    sector = (ref["x"] >= lo) & (ref["x"] <= hi)
    dt = float(ref["dt"])
    rng = np.random.default_rng(0)
    noise = lowpass(rng.normal(0.0, args.noise_std, 200_000), dt, float(ref["cutoff"]))
    noise_f = float(np.std(noise[1000:-1000]))
    print(
        f"{args.case}, seed {args.seed}, analysis sector {lo:g}-{hi:g} m; the force low-passed at "
        f"{float(ref['cutoff']):g} Hz; {args.noise_std:g} N raw noise filtered: {noise_f:.3f} N "
        f"std; rule: error < {RULE:g} x that = {RULE * noise_f:.3f} N"
    )
    print("| refinement | modes | RMS difference from the default (N) | / filtered noise | rule |")
    print("|---|---|---|---|---|")
    for name, r in rows.items():
        if name == "default":
            continue
        other = np.interp(ref["x"][sector], r["x"], r["force"])
        err = float(np.sqrt(np.mean((other - ref["force"][sector]) ** 2)))
        verdict = "met" if err < RULE * noise_f else "not met"
        print(f"| {name} | {int(r['n_modes'])} | {err:.3f} | {err / noise_f:.2f} | {verdict} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
