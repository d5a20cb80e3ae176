"""``catenary line``: identify every section of a line manifest, without a Prefect server."""

from __future__ import annotations

from catenary.commands.arguments import ranged
from problem.line.run import direct_runner, run_line


def add_parser(sub) -> None:
    s = sub.add_parser("line", help="identify the sections of a line manifest -> line.nc")
    s.add_argument("manifest", help="line manifest (TOML: [line] and [[section]] tables)")
    s.add_argument("--out", required=True, help="line dataset (netCDF)")
    s.add_argument(
        "--max-concurrent", type=ranged(">= 1", integer=True), default=1, help="sections at once"
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--n-modes", type=ranged(">= 1", integer=True), default=None, help="modes of every section"
    )
    g.add_argument(
        "--f-max", type=ranged("> 0", "Hz"), default=None, help="Hz, modes below (default 60)"
    )
    s.add_argument("--cache-dir", default=None, help="modal basis cache folder")
    s.set_defaults(func=run)


def run(args) -> int:
    opts = {k: v for k, v in (("n_modes", args.n_modes), ("f_max", args.f_max),
                              ("cache_dir", args.cache_dir)) if v is not None}  # fmt: skip
    result = run_line(args.manifest, args.out, direct_runner,
                      max_concurrent=args.max_concurrent, forward_options=opts)  # fmt: skip
    print(result.summary)
    n_failed = sum(v.startswith("failed") for v in result.status.values())
    print(f"line: {len(result.status)} sections ({n_failed} failed) in "
          f"{result.wall_time:.0f} s -> {result.out}")  # fmt: skip
    return 1 if n_failed else 0
