"""``catenary synth``: a synthetic as-built reference (Table 3 brackets + seeded droppers)."""

from __future__ import annotations

from catenary.commands.arguments import SPEED_RANGE, ranged
from catenary.commands.common import add_case, add_modes, check_case, forward_spec, world
from catenary.commands.simulate import print_run_summary
from common.errors import UserError
from inverse.io import write_dataset_atomic
from problem.parameters import DROPPER_DRAWS
from problem.runs import add_contact_height, parse_range, synthesise, synthetic_survey
from problem.setup import build_setup


def add_parser(sub) -> None:
    s = sub.add_parser("synth", help="synthetic as-built reference (Table 3 + seeded droppers)")
    add_case(s)
    s.add_argument(
        "--seed",
        type=ranged(">= 0", integer=True),
        default=1,
        help="seed of the dropper deviations (>= 0)",
    )
    s.add_argument(
        "--noise-std", type=ranged(">= 0", "N"), default=0.0, help="N, Gaussian measurement noise"
    )
    s.add_argument(
        "--dropper-spans", default="identified",
        help="spans whose droppers get random deviations: identified, all or FIRST:LAST",
    )  # fmt: skip
    s.add_argument(
        "--bracket-masts", default="all",
        help="masts that keep the Table 3 bracket deviations: all, none or FIRST:LAST",
    )  # fmt: skip
    s.add_argument(
        "--dropper-draw", default="independent", choices=DROPPER_DRAWS,
        help="one random deviation per dropper, or per position shared by both wires",
    )  # fmt: skip
    s.add_argument(
        "--survey", default="none",
        help="also survey the as-built truth: droppers, masts, masts+midspan, every:DX, none",
    )  # fmt: skip
    s.add_argument(
        "--survey-std", type=ranged("> 0", "m"), default=2e-3, help="m, survey noise std"
    )
    s.add_argument("--survey-out", default=None, help="survey CSV (default: <out>.survey.csv)")
    s.add_argument("--survey-exact", action="store_true",
                   help="write the exact values (the std only as weights), no noise")  # fmt: skip
    s.add_argument(
        "--contact-height", action="store_true",
        help="add the contact-wire height under the pantograph to the record",
    )  # fmt: skip
    s.add_argument(
        "--speed",
        type=ranged(SPEED_RANGE, "km/h"),
        default=None,
        help="km/h of the run (case default)",
    )
    s.add_argument(
        "--speed-profile",
        default=None,
        metavar="FILE",
        help="CSV of the speed profile that drives the run: a header line 'x,speed_kmh', then "
        "rows of x (m along the track) and speed (km/h), x increasing, speeds > 0, covering "
        "the run (contact-start mast to 5 m past the sector); linear in x between rows. "
        "--speed is then the nominal speed the record states",
    )
    s.add_argument(
        "--contact-height-std", type=ranged("> 0", "m"), default=1e-3, help="m, its noise std"
    )
    add_modes(s)
    s.add_argument("--out", required=True, help="output netCDF file")
    s.set_defaults(func=run)


def check_options(args, case) -> None:
    """The survey plan and the span/mast ranges, refused before anything is computed."""
    from inverse.survey import survey_plan

    survey_plan(args.survey, case.mast_x, [])
    ranges = (
        (args.dropper_spans, "--dropper-spans", ("identified", "all"), "span", len(case.spans)),
        (args.bracket_masts, "--bracket-masts", ("all", "none"), "mast", case.n_masts),
    )
    for text, option, words, what, n in ranges:
        if text in words:
            continue
        first, last = parse_range(text, option)
        if not 1 <= first <= last <= n:
            raise UserError(
                f"{option}: {what}s of {case.name} are 1..{n}, got {text!r} "
                f"(or one of {', '.join(words)})"
            )


def run(args) -> int:
    case = check_case(args)
    check_options(args, case)
    profile = None
    if args.speed_profile is not None:
        from fem.speed_profile import read_speed_profile
        from fem.time_grid import time_grid

        grid = time_grid(case)
        profile = read_speed_profile(args.speed_profile, (grid.x_start, grid.x_end))
    comm = world()
    setup = build_setup(forward_spec(args), comm)
    ds = synthesise(
        setup, comm, seed=args.seed, noise_std=args.noise_std, dropper_spans=args.dropper_spans,
        bracket_masts=args.bracket_masts, dropper_draw=args.dropper_draw, speed_kmh=args.speed,
        speed_profile=profile,
    )  # fmt: skip
    if ds is None:
        return 0
    if args.contact_height:
        add_contact_height(ds, args.contact_height_std, args.seed)
    write_dataset_atomic(ds, args.out)
    print_run_summary(ds, args.out)
    if args.survey != "none":
        from pathlib import Path

        from inverse.survey import write_survey_csv

        path = args.survey_out or str(Path(args.out).with_suffix(".survey.csv"))
        sv = synthetic_survey(setup, ds.true_parameters.values, args.survey, args.survey_std,
                              args.seed, path, noise=not args.survey_exact)  # fmt: skip
        write_survey_csv(path, sv)
        print(f"survey ({args.survey}): {len(sv)} values, std {args.survey_std} m -> {path}")
    return 0
