"""Where the right twin-wire swap ranks among the multistart starts, by Phi and by the refit.

At the final state of a GN result of ``studies/gn_fe.py`` (ca220-small, span 3), one full
run, one Jacobian and the swap trial's full runs (block swaps and the mirror image); the
candidates ranked as the multistart takes them: the mirror image first, then by Phi of the
unrefitted candidate (``GN_REVISION`` <= 4) or by the Phi predicted after one Gauss-Newton
step with the swapped pairs' Jacobian columns exchanged (since 5). Prints each ranking's first
six with their dropper RMS error against the truth.

    python -m studies.gn_swap_rank WORK/gn-both-6.nc WORK/ref-s6-n2-independent.nc \\
        WORK/survey-s6-n2-independent-masts+midspan-0.002-1.csv
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result", help="identify.nc of a gn_fe.py run")
    ap.add_argument("reference", help="its force record")
    ap.add_argument("survey", help="its survey")
    args = ap.parse_args()
    for f in (args.result, args.reference, args.survey):
        if not Path(f).is_file():
            raise SystemExit(f"{f}: no such file")
    import xarray as xr

    from inverse.evaluator import SerialEvaluator
    from inverse.gn.window import Window
    from inverse.replay import ReplayingEvaluator
    from problem.gn import build_gn, gn_run_config
    from problem.spec import IdentificationSpec, Observation
    from studies import gn_fe

    fspec, _ = gn_fe._setup(None)
    obs = (Observation("force", args.reference), Observation("survey", args.survey))
    gn = build_gn(IdentificationSpec(fspec, obs, "GN", spans=gn_fe.SPANS))
    n = len(gn.problem.parameters)
    with xr.open_dataset(args.result) as ds:
        theta, q = ds.estimate.values[:n].copy(), ds.nuisance_estimate.values.copy()
    ev = ReplayingEvaluator(SerialEvaluator(gn.forward_factory.build()))
    win = Window(gn.problem, ev, gn_run_config({}), np.arange(n))
    (s,) = win.full_runs([theta], [q])
    J = win.jacobian(s)

    def error_mm(t) -> float:
        return 1e3 * float(np.sqrt(np.mean((t.theta - gn.truth) ** 2)))

    print(f"at the result: Phi {s.objective:.1f}, dropper RMS error {error_mm(s):.2f} mm")
    for label, jac in (("Phi of the candidate", None), ("predicted refit", J)):
        _, n_runs, ranked = win.swap_trial(s, jac)
        best = min(range(len(ranked)), key=lambda k: error_mm(ranked[k]))
        print(f"ranked by {label} ({n_runs} candidates): the candidate nearest the truth "
              f"({error_mm(ranked[best]):.2f} mm) is start {best + 1}")  # fmt: skip
        for k, t in enumerate(ranked[:6]):
            print(f"  start {k + 1}: Phi {t.objective:.1f}, error {error_mm(t):.2f} mm")
    print("simulations", ev.counts.to_dict())


if __name__ == "__main__":
    main()
