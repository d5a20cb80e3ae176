"""Benchmark of the modal dynamics: full ca220 at 192 km/h, mast 3 to the end of the sector.

Prints simulated time, wall time, real-time ratio, time per step and peak memory for 12 000 and
4 000 modes. The modal basis is ``fem.modal_basis.compute_modal_basis`` when available and
``--real`` is given; otherwise SYNTHETIC random mass-normalised-sized shapes of the right size
(rows = ``model.dynamic_dofs()``, frequencies spread 0.5 Hz .. 2 kHz, dropper-end rows
equal so droppers never slacken): this times the kernel only; its forces are not physical.

Usage: python -m benchmarks.simulate [--modes 12000 4000] [--real] [--float64]

``python -m benchmarks.simulate --end-to-end [...]`` instead times the ``catenary simulate``
command end to end, cold and warm, before/after (``benchmarks/simulate_end_to_end.py``).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import types
from dataclasses import replace

import numpy as np
from mpi4py import MPI

from fem.case import load_case
from fem.dynamics import simulate
from fem.model import discretize
from fem.run_settings import RunSettings
from fem.static import form_find, solve_static


def synthetic_basis(model, n_modes: int, seed: int = 0):
    rows = model.dynamic_dofs()
    rng = np.random.default_rng(seed)
    m_tot = float(model.M.sum())
    shapes = rng.standard_normal((len(rows), n_modes)) * np.sqrt(2.0 / m_tot)
    # dropper ends share their rows (contact end := messenger end): psi_d = 0, so the random
    # shapes cannot make the slack correction indefinite; the monitored-dropper work is still done
    pos = {int(d): i for i, d in enumerate(rows)}
    mesh = model.mesh
    for mn, cn in mesh.droppers:
        for c in range(3):
            dm, dc = model.dof[mn, c], model.dof[cn, c]
            if dm >= 0 and dc >= 0:
                shapes[pos[int(dc)]] = shapes[pos[int(dm)]]
    f = np.linspace(0.5, 2000.0, n_modes)
    return types.SimpleNamespace(frequency_hz=f, dof=rows, shapes=shapes, fingerprint="synthetic")


def main() -> None:
    if "--end-to-end" in sys.argv:
        sys.argv.remove("--end-to-end")
        from benchmarks.simulate_end_to_end import main as end_to_end

        return end_to_end()
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", type=int, nargs="+", default=[12000, 4000])
    ap.add_argument("--real", action="store_true", help="compute the modal basis (SLEPc)")
    ap.add_argument(
        "--float64", action="store_true", help="float64 shape/dropper rows (default: float32)"
    )
    args = ap.parse_args()
    comm = MPI.COMM_SELF
    t0 = time.perf_counter()
    case = load_case("ca220")
    model = discretize(case)
    design = form_find(model, comm)
    static = solve_static(model, design, None, comm)
    print(f"ca220: {model.n_dof} DOFs, {len(model.dynamic_dofs())} dynamic rows, "
          f"{model.mesh.n_droppers} droppers; setup {time.perf_counter() - t0:.1f} s")  # fmt: skip
    full = None
    if args.real:  # one basis (cached), truncated for the smaller counts
        import os

        from fem.modal_basis import compute_modal_basis

        cache = os.environ.get("CATENARY_CACHE_DIR", os.path.expanduser("~/.cache/catenary"))
        full = compute_modal_basis(model, static, comm, n_modes=max(args.modes), cache_dir=cache)
    for n in args.modes:
        if args.real:
            basis = full.truncated(n) if n < full.n_modes else full
            kind = "real"
        else:
            basis = synthetic_basis(model, n)
            kind = "SYNTHETIC"
        # static correction only with real shapes (synthetic ones have no physical K^-1 split)
        settings = RunSettings(static_correction=args.real, float32_rows=not args.float64)
        simulate(model, static, basis, replace(settings, x_end=float(case.mast_x[3])))  # JIT
        ds = simulate(model, static, basis, settings)
        n_steps = ds.time.size - 1
        wall, simt = ds.attrs["wall_time_s"], ds.attrs["simulated_time_s"]
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(
            f"{kind} {n} modes ({'float64' if args.float64 else 'float32'} rows): "
            f"simulated {simt:.2f} s, wall {wall:.2f} s, "
            f"{simt / wall:.2f}x real time, {1e6 * wall / n_steps:.1f} us/step "
            f"({n_steps} steps of {ds.attrs['time_step_s']} s), peak RSS {rss:.0f} MiB, "
            f"max monitored slack {int(ds.n_slack_droppers.max())}, "
            f"active-set failures {ds.attrs['active_set_failures']}"
        )
        del basis, ds
    del full


if __name__ == "__main__":
    main()
