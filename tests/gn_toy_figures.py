"""Figures of the Gauss-Newton machinery on the toy forwards of tests/support (no FE model).

Prints: the filter's noise numbers at the Nyquist spacing (fem/signal.py's filter shape, at the
toy's and the FE case's time step), chi2/nu on pure noise, calibration over seeds (coverage of
the 95 % intervals, RMS error / RMS std), accepted fraction, iterations and simulations per run,
restarted/truncated Jacobian columns against full central differences, the swap trial.

    python -m tests.gn_toy_figures [--seeds 10]   # from the repository root
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from inverse.evaluator import SerialEvaluator
from inverse.force_residual import filter_noise, nyquist_step
from inverse.gn.run import identify_gn
from inverse.gn.state import GNProblem
from inverse.gn.window import jacobian_at
from inverse.record_observation import RecordObservation
from inverse.residuals import ObservationSet
from tests.support.gn_toys import (
    DT,
    SPEED,
    CausalToy,
    SwapToy,
    butter_lowpass,
    central_difference_jacobian,
    dropper_parameters,
    model_grid,
    pair_parameters,
    toy_config,
)


def filter_figures():
    print("## filter noise (4th-order Butterworth 20 Hz, forward-backward), raw std 2 N")
    print("| dt (ms) | step | spacing (m) | filtered std (N) | corr lag 1 | corr lag 2 |")
    print("|---|---|---|---|---|---|")
    for dt in (DT, 5e-4):
        fn = filter_noise(butter_lowpass, dt)
        step = nyquist_step(SPEED, dt, 20.0)
        print(
            f"| {dt * 1e3:g} | {step} | {step * dt * SPEED:.3f} | {2 * np.sqrt(fn.acf[0]):.3f} "
            f"| {fn.correlation(step):+.3f} | {fn.correlation(2 * step):+.3f} |"
        )


def pure_noise(seeds: int):
    print("\n## pure noise: reference = design force + 2 N raw noise, 2500 m, GN from the design")
    par = dropper_parameters()
    x = model_grid(2500.0)
    toy = CausalToy(par, x)
    for whiten in (True, False):
        vals = []
        for seed in range(seeds):
            rng = np.random.default_rng(40 + seed)
            rec = butter_lowpass(toy.raw_force(np.zeros(len(par))) + rng.normal(0, 2, x.size), DT)
            obs = RecordObservation(
                "ref", x, x, rec, (10.0, 2490.0), SPEED, DT, 2.0, butter_lowpass, whiten=whiten
            )
            res = identify_gn(
                GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
            )
            vals.append(res.fit.chi2_per_nu[0])
        print(
            f"whiten={whiten}: chi2/nu over {seeds} seeds: mean {np.mean(vals):.3f}, "
            f"min {np.min(vals):.3f}, max {np.max(vals):.3f} (n = {res.fit.n[0]})"
        )


def calibration(seeds: int):
    print(
        "\n## calibration: 16 droppers (2 spans x 4 positions x 2 wires), truth U(+-20 mm), "
        "raw noise 2 N, from the design"
    )
    print(
        "| whiten | nuisances | coverage 95 % | RMS err / RMS std | accepted | iterations "
        "| simulations (full + restarted) | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x)
    n = len(par)
    for whiten, est in ((True, ()), (True, ("offset", "shift", "stretch")), (False, ())):
        e, s, acc, its, sims = [], [], [], [], []
        t0 = time.perf_counter()
        for seed in range(seeds):
            rng = np.random.default_rng(300 + seed)
            truth = rng.uniform(-0.02, 0.02, n)
            rec = butter_lowpass(toy.raw_force(truth) + rng.normal(0, 2.0, x.size), DT)
            obs = RecordObservation(
                "ref",
                x,
                x,
                rec,
                (10, 150),
                SPEED,
                DT,
                2.0,
                butter_lowpass,
                whiten=whiten,
                estimate=est,
            )
            res = identify_gn(
                GNProblem(par, ObservationSet([obs])), SerialEvaluator(toy), config=toy_config()
            )
            keep = (res.identifiability[:n] >= 0.5) & ~res.at_bound[:n]
            e.append((res.theta - truth)[keep])
            s.append(res.std[:n][keep])
            acc.append(res.accepted_fraction)
            its.append(res.windows[0].iterations)
            sims.append((res.counts.full_runs, res.counts.restarted_runs))
        e, s = np.concatenate(e), np.concatenate(s)
        cov = np.mean(np.abs(e) <= 1.96 * s)
        ratio = np.sqrt(np.mean(e**2) / np.mean(s**2))
        f, r = np.mean(sims, axis=0)
        print(
            f"| {whiten} | {','.join(est) or '-'} | {cov:.3f} | {ratio:.3f} | {np.mean(acc):.3f} "
            f"| {np.mean(its):.1f} | {f:.1f} + {r:.1f} | {time.perf_counter() - t0:.1f} |"
        )


def truncation():
    print("\n## restarted (5 m margin) and truncated columns vs full-run central differences")
    par = dropper_parameters()
    x = model_grid(160.0)
    toy = CausalToy(par, x, decay=6.0)
    theta = np.random.default_rng(2).uniform(-0.015, 0.015, len(par))
    rec = butter_lowpass(toy.raw_force(theta), DT)
    obs = RecordObservation(
        "ref", x, x, rec, (10, 150), SPEED, DT, 2.0, butter_lowpass, estimate=()
    )
    prob = GNProblem(par, ObservationSet([obs]))
    ref = central_difference_jacobian(toy, obs, theta)
    print("| column length (m) | max relative error (norm) | mean samples simulated |")
    print("|---|---|---|")
    for length in (None, 40.0, 20.0, 10.0, 3.0):
        toy.requests.clear()
        cfg = toy_config(column_length=length)
        J, _ = jacobian_at(prob, SerialEvaluator(toy), theta, config=cfg)
        rel = np.linalg.norm(J - ref, axis=0) / np.linalg.norm(ref, axis=0)
        spans = [
            min(r.stop_x if r.stop_x is not None else x[-1], x[-1]) - r.restart_x
            for r in toy.requests[1:]
        ]
        share = np.mean(spans) / (x[-1] - x[0])
        print(f"| {length or 'none'} | {rel.max():.2e} | {100 * share:.0f} % of the run |")


def swap():
    print("\n## swap trial (SwapToy: one pair, start = exchanged truth)")
    x = model_grid(80.0)
    toy = SwapToy(x)
    truth = np.array([0.015, -0.010])
    obs = RecordObservation(
        "ref", x, x, toy.force(truth), (5.0, 75.0), SPEED, DT, 0.5, None, estimate=()
    )
    for sw in (False, True):
        res = identify_gn(
            GNProblem(pair_parameters(), ObservationSet([obs])),
            SerialEvaluator(toy),
            theta0=truth[::-1].copy(),
            config=toy_config(max_swap_rounds=3 if sw else 0),
        )
        print(
            f"swaps={sw}: estimate {np.round(res.theta * 1e3, 3)} mm "
            f"(truth {truth * 1e3} mm), chi2 {res.fit.chi2[0]:.3g}, "
            f"simulations {res.counts.simulations}"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    filter_figures()
    pure_noise(min(args.seeds, 5))
    calibration(args.seeds)
    truncation()
    swap()


if __name__ == "__main__":
    main()
