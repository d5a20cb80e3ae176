"""``catenary identifiability``: what each observation set would tell about the geometry, and
which survey points are worth most, linearised at a geometry (nothing is identified)."""

from __future__ import annotations

from catenary.commands.arguments import ranged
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
from problem.runs import parse_range
from problem.setup import build_setup

DEFAULT_SETS = (
    "force@{v}",
    "force@{v}+force@160",
    "force@{v}+contact_height",
    "survey:masts",
    "force@{v}+survey:masts",
    "force@{v}+survey:masts+midspan",
    "survey:every:5",
)


def add_parser(sub) -> None:
    s = sub.add_parser(
        "identifiability",
        help="posterior std per parameter group for observation sets, and survey data worth",
    )
    add_case(s)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--geometry", default=None, help="parameter file (.nc/.toml) to linearise at")
    g.add_argument("--reference", default=None,
                   help="synthetic record: linearise at its true geometry")  # fmt: skip
    s.add_argument(
        "--observables", action="append", default=[],
        help="observation set, items joined by '+': force@V, contact_height[@V], "
        "survey:masts|midspan|droppers|every:DX (repeat the option; default: seven sets)",
    )  # fmt: skip
    s.add_argument("--spans", default=None, help="FIRST:LAST spans (case default)")
    s.add_argument("--parameters", default="all", choices=("all", "droppers"),
                   help="droppers and masts of the spans, or droppers only")  # fmt: skip
    s.add_argument("--force-std", type=ranged("> 0", "N"), default=None,
                   help="N, raw force noise (default: the record's, else 2)")  # fmt: skip
    s.add_argument("--survey-std", type=ranged("> 0", "m"), default=2e-3, help="m, survey std")
    s.add_argument("--contact-height-std", type=ranged("> 0", "m"), default=1e-3, help="m")
    s.add_argument("--nuisances", default="offset,shift,stretch",
                   help="record nuisances marginalised: comma list of offset, shift, "
                   "stretch, or none")  # fmt: skip
    s.add_argument("--worth-candidates", default=None,
                   help="survey plan of the candidate points, e.g. every:2")  # fmt: skip
    s.add_argument(
        "--worth-picks", type=ranged(">= 1", integer=True), default=20, help="candidates to rank"
    )
    s.add_argument("--worth-base", default=None,
                   help="observation set the candidates add to (default: the first)")  # fmt: skip
    s.add_argument("--mpi", action="store_true", help="Jacobian columns on the MPI ranks")
    s.add_argument("--out", required=True, help="output netCDF file")
    add_modes(s)
    s.set_defaults(func=run)


def geometry_of(args, setup):
    """(full-layout vector in m, label) of ``--geometry`` / ``--reference`` (default design)."""
    full = setup.layout_full
    if args.geometry:
        from problem.parameters import read_parameters

        return read_parameters(args.geometry, full), f"geometry {args.geometry}"
    if args.reference:
        from problem.record_header import read_record_header

        theta = read_record_header(args.reference).true_theta(full)
        if theta is None:
            raise UserError(
                f"{args.reference}: --reference: no true_parameters (a measured record, or not "
                "a readable netCDF file); give the geometry with --geometry"
            )
        return theta, f"the true geometry of {args.reference}"
    return full.zeros(), "the design"


def _force_std(args) -> float:
    """N: ``--force-std``, else the reference's ``noise_std_N`` if > 0, else 2 N."""
    if args.force_std is not None:
        return args.force_std
    if args.reference:
        from problem.record_header import read_record_header

        stated = read_record_header(args.reference).noise_std
        if stated is not None:
            return stated
    return 2.0


def run(args) -> int:
    from inverse.evaluator import SerialEvaluator
    from inverse.io import write_dataset_atomic
    from inverse.mpi_evaluator import mpi_evaluator
    from problem.identifiability import (
        build_identifiability,
        identifiability_dataset,
        run_identifiability,
    )

    comm = world()
    if comm.size > 1 and not args.mpi:
        raise UserError(f"running on {comm.size} MPI ranks: add --mpi to share the Jacobian")
    if args.worth_picks < 1:
        raise UserError(f"--worth-picks: must be >= 1, got {args.worth_picks}")
    nuis = () if args.nuisances.strip() == "none" else tuple(
        t.strip() for t in args.nuisances.split(",") if t.strip()
    )  # fmt: skip
    from fem.case import load_case
    from problem.identifiability import parse_observation_set

    check_spans(args.spans, check_case(args))
    check_files("--geometry", args.geometry)
    check_files("--reference", args.reference)
    spec = forward_spec(args)
    case_kmh = load_case(args.case).simulation.speed_kmh
    sets = args.observables or [s.format(v=f"{case_kmh:g}") for s in DEFAULT_SETS]
    for s in sets:  # bad input fails before the basis is computed
        parse_observation_set(s, case_kmh)
    if args.worth_base is not None and args.worth_base not in sets:
        raise UserError(f"--worth-base: {args.worth_base!r} is not one of the --observables "
                        f"sets ({', '.join(sets)})")  # fmt: skip
    setup = build_setup(spec, comm)  # collective: the basis, into the cache
    ident = None
    if comm.rank == 0:
        theta, label = geometry_of(args, setup)
        ident = build_identifiability(
            spec, theta, sets, spans=parse_range(args.spans), parameters=args.parameters,
            worth_candidates=args.worth_candidates, geometry=label,
        )  # fmt: skip
    options = {
        "force_std": _force_std(args) if comm.rank == 0 else None,
        "survey_std": args.survey_std,
        "contact_height_std": args.contact_height_std,
        "nuisances": nuis,
        "worth_base": args.worth_base,
        "worth_picks": args.worth_picks,
    }
    if comm.size > 1:
        factory = comm.bcast(ident.factory if ident else None, root=0)
        with mpi_evaluator(comm, factory) as ev:
            if ev is None:
                return 0
            res = run_identifiability(ident, ev, **options)
    else:
        res = run_identifiability(ident, SerialEvaluator(ident.factory.build()), **options)
    write_dataset_atomic(identifiability_dataset(res), args.out)
    print(res.table())
    print(f"-> {args.out}")
    return 0
