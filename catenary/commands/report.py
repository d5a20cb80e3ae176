"""``catenary report``: the tables and the along-track figure of an identification result."""

from __future__ import annotations


def add_parser(sub) -> None:
    s = sub.add_parser(
        "report", help="tables and along-track figure of an identification result (BO or GN)"
    )
    s.add_argument("result", help="identify.nc written by catenary identify")
    s.add_argument("--truth", help="synthetic reference (its true_parameters) to compare with")
    s.add_argument("--out", help="PNG of the along-track figure (default: none)")
    s.add_argument(
        "--samples", type=int, default=16,
        help="posterior draws for the 95 %% band of the wire heights (GN; 0-1000)",
    )  # fmt: skip
    s.set_defaults(func=run)


def run(args) -> int:
    from common.errors import UserError
    from problem.report import read_result, report_text

    if not 0 <= args.samples <= 1000:
        raise UserError(f"--samples: must be in 0..1000, got {args.samples}")
    res = read_result(args.result, args.truth)
    print(report_text(res))
    if args.out:
        from catenary.plot_report import plot_report

        plot_report(res, args.out, n_samples=args.samples)
        print(f"wrote {args.out}")
    return 0
