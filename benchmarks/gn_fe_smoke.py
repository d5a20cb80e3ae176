"""Smoke run of the Gauss-Newton core on the FE forward (ca220-small, force only).

Wires the FE problem (``problem.identification.build_problem``) to ``inverse.gn`` by hand,
the way the joining layer will: parameters from the layout, the reference as a record
observation (filter = fem.signal.lowpass, noise weights for a raw std), the FE forward through a
SerialEvaluator. Prints ErrorFc and the dropper errors before and after, counts and wall time.

    catenary synth ca220-small --seed 3 --dropper-spans 3:3 --out ref.nc
    python benchmarks/gn_fe_smoke.py ref.nc --spans 3:3 --max-iterations 1
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


class SurveyingForward:
    """The FE forward plus static wire heights/lateral positions at survey points.

    (A stand-in for the joining layer's forward: one extra static solve per evaluation.)
    """

    def __init__(self, fe, points):
        self.fe = fe
        self.points = list(points)

    def survey(self, theta) -> np.ndarray:
        fe = self.fe
        model = fe.setup.model
        state = fe.static_state(fe.full_theta(theta))
        pos = model.positions(state.u)
        out = []
        for x, wire, quantity in self.points:
            nodes = model.mesh.wire_nodes[{"messenger": 0, "contact1": 1, "contact2": 2}[wire]]
            col = 2 if quantity == "height" else 1
            out.append(np.interp(x, pos[nodes, 0], pos[nodes, col]))
        return np.array(out)

    def __call__(self, req):
        from inverse.evaluator import ForwardResult

        t0 = time.perf_counter()
        obs = {"survey": self.survey(req.theta)} if self.points else {}
        if req.static_only:
            return ForwardResult(np.zeros(0), time.perf_counter() - t0, {}, obs)
        res = self.fe(req)
        return ForwardResult(res.force, time.perf_counter() - t0, res.info, obs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference")
    ap.add_argument("--case", default="ca220-small")
    ap.add_argument("--spans", default="3:3")
    ap.add_argument("--max-iterations", type=int, default=1)
    ap.add_argument("--force-std", type=float, default=2.0, help="N, raw noise std (weights)")
    ap.add_argument("--swap", action="store_true")
    ap.add_argument("--survey", default="none", help="droppers|masts|masts+midspan|every:DX|none")
    ap.add_argument("--survey-std", type=float, default=1e-3, help="m (weights)")
    ap.add_argument("--survey-noise", action="store_true", help="add noise of --survey-std")
    ap.add_argument("--no-force", action="store_true", help="survey alone (static solves only)")
    ap.add_argument("--max-step", type=float, default=None, help="gn.max_step (prior std)")
    ap.add_argument(
        "--start", default="design", choices=("design", "truth"),
        help="start point; 'truth' is a diagnostic (is the machinery right once in the basin?); "
        "it skips the static-first stage",
    )  # fmt: skip
    args = ap.parse_args()

    from fem.signal import lowpass
    from inverse.evaluator import SerialEvaluator
    from inverse.gn.config import GNConfig
    from inverse.gn.parameters import GNParameters
    from inverse.gn.run import identify_gn
    from inverse.gn.state import GNProblem
    from inverse.record_observation import RecordObservation
    from inverse.residuals import ObservationSet
    from problem.identification import build_problem
    from problem.spec import ForwardSpec, IdentificationSpec, Observation, default_cache_dir

    s0, s1 = (int(v) for v in args.spans.split(":"))
    fwd = ForwardSpec(args.case, cache_dir=default_cache_dir())
    prob = build_problem(
        IdentificationSpec(fwd, (Observation("force", args.reference),), "A4", (s0, s1))
    )
    sim = prob.case.simulation
    par = GNParameters.from_layout(prob.layout)
    filt = functools.partial(lowpass, cutoff_hz=sim.filter_cutoff_hz)
    ref = prob.reference
    obs = RecordObservation(
        "ref", prob.grid_x, ref.x, ref.force, prob.sector, prob.speed, sim.time_step,
        args.force_std, filt, cutoff_hz=sim.filter_cutoff_hz, estimate=(),
    )  # fmt: skip
    from inverse.survey import SurveyObservation, noisy_survey, survey_plan

    fe = prob.forward_factory.build()
    c = prob.case
    span_x = (float(c.mast_x[s0 - 1]), float(c.mast_x[s1]))
    dropper_x = [p.x for p in prob.layout.parameters if p.kind == "L_d"]
    points = survey_plan(args.survey, c.mast_x[s0 - 1 : s1 + 1], dropper_x, span_x)
    forward = SurveyingForward(fe, points)
    observations = [] if args.no_force else [obs]
    if points:
        from inverse.evaluator import EvalRequest

        values = forward(EvalRequest(prob.true_theta, static_only=True)).observables["survey"]
        seed = 11 if args.survey_noise else None
        sv = noisy_survey("survey", points, values, args.survey_std, seed or 0)
        if seed is None:  # noise-free values, weights for the std
            sv = type(sv)(sv.source, sv.x, sv.wire, sv.quantity, values, sv.std)
        observations.append(SurveyObservation(sv))
    problem = GNProblem(par, ObservationSet(observations))
    cfg = GNConfig(
        max_iterations=args.max_iterations, max_swap_rounds=3 if args.swap else 0,
        static_first=args.start != "truth", max_step=args.max_step,
    )  # fmt: skip
    t0 = time.perf_counter()
    theta0 = prob.true_theta.copy() if args.start == "truth" else None
    res = identify_gn(problem, SerialEvaluator(forward), theta0=theta0, config=cfg)
    wall = time.perf_counter() - t0
    truth = prob.true_theta
    n = len(par)
    from inverse.evaluator import EvalRequest

    start = fe(EvalRequest(np.zeros(n)))  # the design's force, for the before/after figure
    d0 = obs.predict(start, np.zeros(0)) - obs.blocks[0].observed
    print(
        f"{args.case} spans {s0}-{s1}: {n} parameters, force: "
        f"{'not used' if args.no_force else f'{obs.blocks[0].size} data points'}, "
        f"survey {args.survey} ({len(points)} values, std {args.survey_std} m, "
        f"{'with' if args.survey_noise else 'no'} noise)"
    )
    for w in res.windows:
        e = np.sqrt(np.mean((w.theta - truth) ** 2)) * 1e3
        print(
            f"  stage {w.stage}: {w.iterations} Jacobians, {w.accepted_steps} accepted, "
            f"{w.rejected_steps} rejected, {w.swaps_accepted} swaps, stop {w.stop_reason}, "
            f"dropper RMS error {e:.2f} mm, counts {w.counts.to_dict()}"
        )
    print(f"force residual RMS at the force data points, design: {np.sqrt(np.mean(d0**2)):.3f} N")
    for name, rms, c2 in zip(res.block_names, res.fit.rms, res.fit.chi2_per_nu, strict=True):
        print(f"block {name}: residual RMS {rms:.4g} (chi2/nu {c2:.2f})")
    err0 = np.sqrt(np.mean(truth**2)) * 1e3
    err1 = np.sqrt(np.mean((res.theta - truth) ** 2)) * 1e3
    z = (res.theta - truth) / res.std[:n]
    pm = np.array([0.5 * (res.theta[i] + res.theta[j] - truth[i] - truth[j]) for i, j in par.pairs])
    print(
        f"dropper RMS error {err0:.2f} mm (design) -> {err1:.2f} mm; pair-mean RMS error "
        f"{np.sqrt(np.mean(pm**2)) * 1e3:.2f} mm; mean posterior std "
        f"{np.mean(res.std[:n]) * 1e3:.3f} mm; 95 % intervals holding the truth "
        f"{np.mean(np.abs(z) <= 1.96):.2f}; identifiability {res.identifiability[:n].min():.3f}"
        f"..{res.identifiability[:n].max():.3f}"
    )
    print(
        f"accepted fraction {res.accepted_fraction:.2f}; counts {res.counts.to_dict()}; "
        f"wall {wall:.0f} s (machine shared, noisy)"
    )


if __name__ == "__main__":
    main()
