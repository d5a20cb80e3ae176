"""The memory-bandwidth bound of the modal time loop on this machine (one core).

Measures the single-core read bandwidth (numba streaming sum of a float64 array, best of
``--repeat`` passes) and the read+write bandwidth (``a = s a + b``) at working-set sizes from
the L2 cache to main memory, counts the bytes one step of the time loop reads and writes
for ``--n-modes`` modes, and prints the real-time factor that each bandwidth allows.

Bytes per step of a fused sweep (n modes, rows of ``--row-bytes`` per value):
  modal state q, qd, qdd read and written (6 x 8n), coefficients g, c_q, c_qd read (3 x 8n);
  8 contact shape rows, the monitored dropper rows (``--monitored``, mean over the run) and the
  steady-arm rows in the window (``--arms``) read once each;
  on entering a new element (every ``--steps-per-element`` steps) the Gram sums of the 8 rows
  and of every monitored dropper with them (g, 8 rows, 4 + 4 rows per dropper and wire).
The kernel's two-pass step (predictor pass, dropper projections, update pass) is counted the
same way; the fused sweep (update of step s and predictor of step s + 1 in one pass) is the
least traffic a float64 modal state allows (tried in commit f2057bd, slower as implemented:
see docs/readme-kernel.md).

With ``--time-loop`` it also times the time loop itself on the full ``ca220`` case with the
cached basis (``CATENARY_CACHE_DIR`` or ~/.cache/catenary; computed there if missing: long),
without the static correction (kernel only), ``--repeat`` runs after a warm-up, best of them,
and prints it against the bound.

Usage: python -m benchmarks.bandwidth [--n-modes 12000] [--sizes-mib 1 1.7 16 256 2048]
       [--time-loop [--float64]]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True)
def _stream_sum(a, passes):
    s = 0.0
    for _ in range(passes):
        for i in range(a.shape[0]):
            s += a[i]
    return s


@njit(cache=True, fastmath=True)
def _stream_axpy(a, b, passes):
    for _ in range(passes):
        for i in range(a.shape[0]):
            a[i] = 0.5 * a[i] + b[i]


def measure(size_mib: float, repeat: int) -> tuple[float, float]:
    """(read GB/s, read+write GB/s) over a float64 working set of ``size_mib`` MiB."""
    n = int(size_mib * 2**20 / 8)
    a = np.random.default_rng(0).random(n)
    b = np.random.default_rng(1).random(n // 2)
    passes = max(1, int(2**31 / (8 * n)))  # ~2 GB per timing
    _stream_sum(a[:16], 1)
    _stream_axpy(b[:8].copy(), b[:8], 1)
    best_r = best_w = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _stream_sum(a, passes)
        best_r = min(best_r, time.perf_counter() - t0)
        a2 = a[: n // 2]
        t0 = time.perf_counter()
        _stream_axpy(a2, b, passes)
        best_w = min(best_w, time.perf_counter() - t0)
    return 8 * n * passes / best_r / 1e9, 3 * 8 * (n // 2) * passes / best_w / 1e9


def bytes_per_step(n: int, row: int, monitored: float, arms: float, per_element: float) -> dict:
    """Bytes moved per step by the fused sweep and by the earlier two-pass step."""
    state = 9 * 8 * n  # q, qd, qdd read + written, g, c_q, c_qd read
    rows = (8 + monitored + arms) * row * n
    gram = (8 * n + 8 * row * n + monitored * 2 * 5 * (8 + row) * n / 2) / per_element
    fused = state + rows + gram
    # two passes: predictor (state, coefficients, 8 rows; h, psi_A, psi_B written), dropper
    # projections (row + h each), load (psi_A, psi_B read, load written), update (h, g, load,
    # state read, state written), steady arms (row + q each)
    two_pass = (
        6 * 8 * n + 8 * row * n + 3 * 8 * n
        + monitored * (row + 8) * n
        + 3 * 8 * n
        + 6 * 8 * n + 3 * 8 * n
        + arms * (row + 8) * n
        + monitored * 2 * (8 + 5 * row) * n / per_element
        + (8 * n + 8 * row * n) / per_element
    )  # fmt: skip
    return {"two-pass step (the kernel)": two_pass, "one fused sweep (model)": fused}


def time_loop_us(n_modes: int, float32_rows: bool, repeat: int) -> float:
    """Best wall time per step (us) of ``fem.dynamics.simulate``'s time loop on ca220."""
    import os
    from dataclasses import replace

    from mpi4py import MPI

    from fem.case import load_case
    from fem.dynamics import simulate
    from fem.modal_basis import compute_modal_basis
    from fem.model import discretize
    from fem.run_settings import RunSettings
    from fem.static import form_find, solve_static

    comm = MPI.COMM_SELF
    case = load_case("ca220")
    model = discretize(case)
    static = solve_static(model, form_find(model, comm), None, comm)
    cache = os.environ.get("CATENARY_CACHE_DIR", os.path.expanduser("~/.cache/catenary"))
    basis = compute_modal_basis(model, static, comm, n_modes=n_modes, cache_dir=cache)
    settings = RunSettings(static_correction=False, float32_rows=float32_rows)
    warm_up = replace(settings, x_end=float(case.mast_x[3]))
    simulate(model, static, basis, warm_up)  # JIT, float32 rows
    best = np.inf
    for _ in range(repeat):
        ds = simulate(model, static, basis, settings)
        best = min(best, ds.attrs["wall_time_s"] / (ds.time.size - 1))
        print(f"  time loop: {1e6 * ds.attrs['wall_time_s'] / (ds.time.size - 1):.1f} us/step")
    return 1e6 * best


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n-modes", type=int, default=12000)
    ap.add_argument("--row-bytes", type=int, default=4, help="4: float32 rows, 8: float64")
    ap.add_argument("--monitored", type=float, default=10.7, help="mean monitored droppers")
    ap.add_argument("--arms", type=float, default=3.7, help="mean steady arms in the window")
    ap.add_argument("--steps-per-element", type=float, default=18.75)
    ap.add_argument("--time-step", type=float, default=5e-4)
    ap.add_argument("--sizes-mib", type=float, nargs="+", default=[1.0, 1.7, 16.0, 256.0, 2048.0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--time-loop", action="store_true", help="time the ca220 time loop too")
    ap.add_argument("--float64", action="store_true", help="float64 rows (8 bytes)")
    args = ap.parse_args()
    if args.float64:
        args.row_bytes = 8
    n = args.n_modes
    per_step = bytes_per_step(n, args.row_bytes, args.monitored, args.arms, args.steps_per_element)
    working = (6 * 8 + (8 + args.monitored + args.arms) * args.row_bytes) * n  # one copy each
    print(f"{n} modes, {args.row_bytes}-byte rows, {args.monitored} monitored droppers, "
          f"{args.arms} steady arms, dt = {args.time_step} s")  # fmt: skip
    print(f"working set of one step ~{working / 2**20:.2f} MiB")
    for k, b in per_step.items():
        print(f"bytes per step, {k}: {b / 1e6:.2f} MB")
    print(f"{'working set':>14} {'read GB/s':>10} {'r+w GB/s':>10}   real-time factor allowed")
    bandwidth = {}
    for size in args.sizes_mib:
        r, w = measure(size, args.repeat)
        # bound: the bytes of a step streamed at the read bandwidth of that working-set size
        txt = ", ".join(f"{k} {args.time_step * r * 1e9 / b:.1f}x" for k, b in per_step.items())
        print(f"{size:>10.1f} MiB {r:>10.1f} {w:>10.1f}   {txt}")
        bandwidth[size] = r
    if args.time_loop:
        us = time_loop_us(n, not args.float64, args.repeat)
        kernel = per_step["two-pass step (the kernel)"]
        print(f"time loop, best of {args.repeat}: {us:.1f} us/step = "
              f"{1e6 * args.time_step / us:.2f}x real time, {kernel / (us * 1e3):.1f} GB/s "
              f"effective for its {kernel / 1e6:.2f} MB/step")  # fmt: skip
        for size, r in bandwidth.items():
            print(f"  bound at the {size:g} MiB read bandwidth: "
                  f"{args.time_step * r * 1e9 / kernel:.1f}x real time")  # fmt: skip


if __name__ == "__main__":
    main()
