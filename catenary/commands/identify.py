"""``catenary identify``: identify geometry from a contact-force record (the paper's BO)."""

from __future__ import annotations

import argparse
import tomllib
from dataclasses import dataclass
from pathlib import Path

from catenary.commands.arguments import SPEED_RANGE, ranged
from catenary.commands.common import (
    add_case,
    add_modes,
    check_case,
    check_files,
    check_spans,
    forward_spec,
    world,
)
from common.errors import UserError
from inverse.bo.identify import IdentifyConfig
from inverse.bo.schedules import ALGORITHMS, build_schedule
from problem.identification import build_problem, identify_problem
from problem.progress import Progress, progress_path, schedule_sizes
from problem.runs import parse_range
from problem.setup import build_setup, shared_setup
from problem.spec import IdentificationSpec, Observation


def add_parser(sub) -> None:
    from inverse.gn.config import options_help

    s = sub.add_parser(
        "identify",
        help="identify geometry from contact force records and surveys (BO or GN)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='[gn] options of --config (GN; docs/gauss-newton.md, "Options"):\n' + options_help(),
    )
    add_case(s)
    s.add_argument(
        "--reference", action="append", default=[],
        help="force record (.nc or .csv); GN takes several (repeat the option)",
    )  # fmt: skip
    s.add_argument("--algorithm", required=True, help=", ".join((*ALGORITHMS, "GN")))
    s.add_argument("--survey", default=None, help="GN: survey file (CSV/netCDF: x,wire,...)")
    s.add_argument(
        "--survey-std", type=ranged("> 0", "m"), default=None, help="GN: m, survey std default"
    )
    s.add_argument(
        "--force-std", type=ranged("> 0", "N"), default=None,
        help="GN: N, std of the raw noise per sample of the record (white up to its Nyquist "
        "frequency), whether the record holds the raw or a filtered force (docs/records.md)",
    )  # fmt: skip
    s.add_argument("--window", default=None, help="GN: spans per window, or 'all'")
    s.add_argument("--out", required=True, help="output netCDF file")
    s.add_argument(
        "--max-evaluations", type=ranged(">= 1", integer=True), default=None,
        help="stop after N evaluations (replayed ones included); rerun with more to continue",
    )  # fmt: skip
    s.add_argument(
        "--batch-size",
        type=ranged(">= 1", integer=True),
        default=None,
        help="candidates per BO batch",
    )
    s.add_argument(
        "--n-calls",
        type=ranged(">= 1", integer=True),
        default=None,
        help="simulations per subproblem",
    )
    s.add_argument("--seed", type=ranged(">= 0", integer=True), default=None, help="BO seed")
    s.add_argument(
        "--config", default=None, help="TOML with [bo], [schedule] (BO) or [gn] (GN) settings"
    )
    s.add_argument("--spans", default=None, help="FIRST:LAST spans to identify (case default)")
    s.add_argument(
        "--parameters", default=None, choices=("droppers", "all"),
        help="GN: droppers (default) or all (droppers and H_mw, H_sa, Y_sa of the spans' masts)",
    )  # fmt: skip
    s.add_argument(
        "--speed",
        type=ranged(SPEED_RANGE, "km/h"),
        default=None,
        help="km/h of a record without one",
    )
    s.add_argument(
        "--calibrate", default=None, metavar="NAME[:REL][,...]",
        help="GN: global parameters estimated with the geometry (pantograph mass.0..2, "
        "stiffness.0..2, damping.0..2, static_force, contact_stiffness; REL: relative prior "
        "std, default per kind); also the config's top-level key calibrate",
    )  # fmt: skip
    s.add_argument(
        "--bias", action="store_true",
        help="GN: the linearised bias of the geometry per prior std of every uncalibrated "
        "global parameter (one full run each, at the solution); also config key bias = true",
    )  # fmt: skip
    s.add_argument("--no-restart", action="store_true", help="always simulate from the start")
    s.add_argument("--mpi", action="store_true", help="evaluate BO batches on the MPI ranks")
    s.add_argument("--flow", action="store_true", help="run as a Prefect flow (ephemeral)")
    add_modes(s)
    s.set_defaults(func=run)


def identification_spec(args, config: dict | None = None) -> IdentificationSpec:
    """The problem of the command's options and ``config`` (its ``calibrate`` key), checked
    before anything is computed."""
    algorithms = (*ALGORITHMS, "GN")
    if args.algorithm.upper() not in algorithms:
        raise UserError(f"--algorithm: {args.algorithm!r} is not one of {', '.join(algorithms)}")
    case = check_case(args)
    check_spans(args.spans, case)
    obs = [Observation("force", r, speed_kmh=args.speed) for r in args.reference]
    if args.survey:
        obs.append(Observation("survey", args.survey, std=args.survey_std))
    if not obs:
        raise UserError("identify: give --reference (a force record) and/or --survey")
    spec = IdentificationSpec(
        forward=forward_spec(args, restart=not args.no_restart),
        observations=tuple(obs),
        algorithm=args.algorithm,
        spans=parse_range(args.spans),
        parameters=args.parameters,
        calibrate=calibrate_option(args, config or {}, case),
    )
    check_files("--reference", *args.reference)
    if args.survey:  # its rows checked (columns, wires, stds, x within the case) up front
        from inverse.survey import read_survey

        extent = (float(case.mast_x[0]), float(case.mast_x[-1]))
        read_survey(args.survey, default_std=args.survey_std, x_range=extent)
    return spec


def calibrate_option(args, config: dict, case) -> tuple[str, ...]:
    """``--calibrate`` (else the config's ``calibrate``: a string or a list of NAME[:REL]) as
    checked ``NAME:REL`` items."""
    from problem.calibration import parse_calibrate

    given = getattr(args, "calibrate", None)
    source = "--calibrate"
    if given is None and "calibrate" in config:
        given, source = config["calibrate"], f"{args.config}: calibrate"
        if not isinstance(given, str | list):
            raise UserError(f"{source}: must be a string or a list of NAME[:REL], got {given!r}")
    return tuple(g.spec for g in parse_calibrate(given, case, source))


def bias_option(args, config: dict) -> bool:
    """``--bias``, else the config's ``bias`` (true or false)."""
    value = config.get("bias", False)
    if not isinstance(value, bool):
        raise UserError(f"{args.config}: bias: must be true or false, got {value!r}")
    return bool(getattr(args, "bias", False) or value)


def identify_config(args) -> dict:
    """The ``--config`` file with the command-line overrides (validated by IdentifyConfig)."""
    cfg: dict = {}
    if args.config:
        path = Path(args.config)
        try:
            cfg = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise UserError(f"{path}: cannot read the identification config: {e}") from None
    bo = cfg.setdefault("bo", {})
    if args.n_calls is not None:
        bo["n_calls"] = args.n_calls
    if args.batch_size is not None:
        bo["batch_size"] = args.batch_size
    if args.seed is not None:
        cfg["seed"] = args.seed
    if args.algorithm.upper() == "GN":
        gn = cfg.setdefault("gn", {})
        if args.window is not None:
            if args.window == "all":
                gn["window_size"] = None
            else:
                try:
                    gn["window_size"] = int(args.window)
                except ValueError:
                    msg = f"--window: a number of spans or 'all', got {args.window!r}"
                    raise UserError(msg) from None
        from inverse.gn.config import GNConfig

        try:
            GNConfig.from_dict(gn)
        except UserError as e:
            raise UserError(f"{args.config or '--config'}: {e}") from None
        return cfg
    try:
        IdentifyConfig.from_dict(cfg)
    except UserError as e:
        raise UserError(f"{args.config or '--config'}: {e}") from None
    return cfg


def run_identify(spec: IdentificationSpec, config: dict, out: str, comm, *, mpi=False,
                 flow=False, max_evaluations=None, emit=print, gn_options=None):  # fmt: skip
    """Serial, on the MPI ranks of ``comm`` (``mpi``) or as a Prefect flow (``flow``).

    Returns the :class:`~inverse.bo.identify.IdentifyResult` (or the flow's summary dict) on
    rank 0, None on the other ranks."""
    from inverse.evaluator import SerialEvaluator
    from inverse.mpi_evaluator import mpi_evaluator, serve_forever, shutdown_workers

    if spec.algorithm == "GN" and not flow:
        return run_gauss_newton(spec, config, out, comm, mpi=mpi, **(gn_options or {}))
    if spec.algorithm not in (*ALGORITHMS, "GN"):
        choices = ", ".join((*ALGORITHMS, "GN"))
        raise UserError(f"--algorithm: {spec.algorithm!r} is not one of {choices}")
    if comm.size > 1 and not mpi:
        raise UserError(f"running on {comm.size} MPI ranks: add --mpi to share the BO batches")
    if comm.size > 1:
        if spec.forward.cache_dir is None:
            raise UserError("--no-cache: the MPI ranks share the modal basis through the cache")
        build_setup(spec.forward, comm)  # collective: spectrum slicing, fills the cache
    if flow:
        if comm.rank != 0:
            shared_setup(spec.forward)  # the flow's batches need the forward ready
            serve_forever(comm)
            return None
        from flows.identify import identify_flow
        from problem.evaluator_ranks import evaluator_ranks

        try:
            with evaluator_ranks(comm if comm.size > 1 else None):
                gn = {k: v for k, v in (gn_options or {}).items() if v is not None}
                return identify_flow(
                    spec=spec.to_dict(), config=config, out=out, max_evaluations=max_evaluations,
                    gn_options=(gn or None) if spec.algorithm == "GN" else None,
                )  # fmt: skip
        finally:
            if comm.size > 1:
                shutdown_workers(comm)
    problem = build_problem(spec) if comm.rank == 0 else None
    listener = None
    if problem is not None:
        one, most = schedule_sizes(
            build_schedule(
                problem.layout, spec.algorithm, IdentifyConfig.from_dict(config).schedule
            )
        )
        listener = Progress(one, emit, most, store=progress_path(out))
    if comm.size > 1:
        factory = comm.bcast(problem.forward_factory if problem else None, root=0)
        with mpi_evaluator(comm, factory) as ev:
            if ev is None:
                return None
            return identify_problem(problem, ev, config, out, max_evaluations=max_evaluations,
                                    on_subproblem=listener)  # fmt: skip
    forward = problem.forward_factory.build()
    result = identify_problem(problem, SerialEvaluator(forward), config, out,
                              max_evaluations=max_evaluations, on_subproblem=listener)  # fmt: skip
    result.n_restarts = forward.n_restarts
    return result


def run_gauss_newton(
    spec, config, out, comm, *, mpi=False, force_std=None, survey_std=None, bias=False
):
    """Gauss-Newton (serial or with the Jacobian batches on the MPI ranks of ``comm``);
    ``bias``: the linearised bias of every uncalibrated global parameter too."""
    from inverse.evaluator import SerialEvaluator
    from inverse.mpi_evaluator import mpi_evaluator
    from problem.gn import build_gn, run_gn

    if comm.size > 1 and not mpi:
        raise UserError(f"running on {comm.size} MPI ranks: add --mpi to share the Jacobians")
    if comm.size > 1:
        build_setup(spec.forward, comm)  # collective: the basis, into the cache
    gn = (
        build_gn(spec, force_std=force_std, survey_std=survey_std, bias=bias)
        if comm.rank == 0
        else None
    )
    if comm.size > 1:
        factory = comm.bcast(gn.forward_factory if gn else None, root=0)
        with mpi_evaluator(comm, factory) as ev:
            if ev is None:
                return None
            return GNOutcome(gn, run_gn(gn, ev, config, out), out)
    return GNOutcome(gn, run_gn(gn, SerialEvaluator(gn.forward_factory.build()), config, out), out)


@dataclass
class GNOutcome:
    """A finished Gauss-Newton run: the problem, the result, the result file."""

    gn: object  # problem.gn.GNSetup
    result: object  # inverse.gn.results.GNResult
    out: str

    def report(self) -> str:
        return _gn_report(self.gn, self.result, self.out)


def _gn_report(gn, res, out: str) -> str:
    """The closing table of a GN run: per group, RMS error (if the truth is known), mean
    posterior std, identifiable count; chi2/nu per data block."""
    import numpy as np

    n = len(gn.layout)
    std = res.std[:n]
    ident = res.identifiability[:n]
    head = "  group    RMS error (mm)  mean posterior std (mm)  identifiability >= 0.5"
    lines = [f"identify GN: {n} parameters -> {out}", head]
    kinds = np.array([p.kind for p in gn.layout.parameters])
    for kind in ("L_d", "H_mw", "H_sa", "Y_sa"):
        sel = kinds == kind
        if not sel.any():
            continue
        err = (
            ""
            if gn.truth is None
            else f"{1e3 * np.sqrt(np.mean((res.theta[:n] - gn.truth[:n])[sel] ** 2)):.3f}"
        )
        lines.append(f"  {kind:<7}  {err:>14}  {1e3 * std[sel].mean():23.3f}  "
                     f"{int((ident[sel] >= 0.5).sum()):>8} of {int(sel.sum())}")  # fmt: skip
    for k, g in enumerate(getattr(gn, "calibrated", ())):
        r = res.theta[n + k]
        true = "" if gn.truth is None else f" (record {g.physical(gn.truth[n + k]):.6g})"
        lines.append(f"  global {g.name}: {g.physical(r):.6g} +- {g.value * res.std[n + k]:.3g}"
                     f" (case {g.value:.6g}, identifiability {res.identifiability[n + k]:.2f})"
                     f"{true}")  # fmt: skip
    for name, rms, c2 in zip(res.block_names, res.fit.rms, res.fit.chi2_per_nu, strict=True):
        lines.append(f"  block {name}: residual RMS {rms:.4g}, chi2/nu {c2:.2f}")
    lines.append(
        f"  accepted steps {res.accepted_fraction:.0%}; evaluations {res.counts.to_dict()}"
    )
    cv = res.curvature
    if cv is not None and (cv.min_eigenvalue < 0 or cv.prior_directions):
        lines.append(
            f"  posterior: the measured Hessian of Phi has lowest eigenvalue "
            f"{cv.min_eigenvalue:.3g} (1 = the prior's); in {cv.prior_directions} direction(s) "
            "the posterior is the prior. Phi is not quadratic at the +-1 sigma scale there "
            "(e.g. twin wires at one height), so those intervals are wide, not Laplace's"
        )
    return "\n".join(lines)


def report(result, out: str) -> str:
    """The closing line of an identification (result object or flow summary)."""
    if isinstance(result, GNOutcome):
        return result.report()
    if isinstance(result, dict) and result.get("algorithm") == "GN":
        blocks = zip(result["block_names"], result["chi2_per_nu"], strict=True)
        chi2 = ", ".join(f"{b} {c:.3g}" for b, c in blocks)
        return (
            f"identify GN (flow): steps {', '.join(result['steps'])}; chi2/nu {chi2}; "
            f"{result['counts']['simulations']} simulations, {result['counts']['static_solves']} "
            f"static solves ({result['n_replayed']} replayed) -> {out}"
        )
    if isinstance(result, dict):
        r = result
        line = (
            f"identify {r['algorithm']} (flow): ErrorFc {r['initial_error']:.3f} -> "
            f"{r['best_error']:.4f} N, {r['n_evaluations']} evaluations "
            f"({r['n_simulated']} simulated) -> {out}"
        )
        stop = r.get("stop_reason", "completed")
    else:
        ratio = result.initial_error / max(result.best_error, 1e-300)
        restarted = getattr(result, "n_restarts", None)
        line = (
            f"identify {result.algorithm}: ErrorFc {result.initial_error:.3f} -> "
            f"{result.best_error:.4f} N ({ratio:.0f}x), {result.n_evaluations} evaluations "
            f"({result.n_simulated} simulated, {result.n_replayed} replayed"
            + (f", {restarted} restarted" if restarted is not None else "")
            + f") -> {out}"
        )
        stop = result.stop_reason
    if stop == "budget":
        line += (
            "\n  stopped at the --max-evaluations budget: the file holds the best point so far; "
            "rerun with a larger budget to continue from the journal"
        )
    return line


def run(args) -> int:
    comm = world()
    config = identify_config(args)
    spec = identification_spec(args, config)
    bias = bias_option(args, config)
    if bias and spec.algorithm != "GN":
        raise UserError(f"--bias: only for --algorithm GN (not {spec.algorithm})")
    result = run_identify(
        spec, config, args.out, comm, mpi=args.mpi,
        flow=args.flow, max_evaluations=args.max_evaluations,
        gn_options={"force_std": args.force_std, "survey_std": args.survey_std, "bias": bias},
    )  # fmt: skip
    if comm.rank == 0 and result is not None:
        print(report(result, args.out))
    return 0
