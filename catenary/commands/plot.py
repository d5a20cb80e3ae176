"""``catenary plot``: a figure of any result file (static.nc, run.nc, identify.nc,
ident.nc)."""

from __future__ import annotations

from pathlib import Path

from common.errors import UserError


def add_parser(sub) -> None:
    s = sub.add_parser("plot", help="plot a static.nc, run.nc or identify.nc file")
    s.add_argument("file")
    s.add_argument("--out", help="PNG file (default: next to the input)")
    s.set_defaults(func=run)


def plot_file(path: str | Path, out: str | None = None) -> str:
    """Write the figure of ``path`` (by its ``catenary_kind``) to ``out``; returns the PNG path."""
    from inverse.io import read_dataset

    path = Path(path)
    ds = read_dataset(path)
    kind = ds.attrs.get("catenary_kind", "")
    out = out or str(path.with_suffix(".png"))
    if kind == "static":
        from catenary.plot_static import plot_static

        plot_static(ds, out)
    elif kind == "run":
        from catenary.plot_run import plot_run

        plot_run(ds, out)
    elif kind in ("identify", "identify-gn"):  # the along-track figure of catenary report
        from catenary.plot_report import plot_report
        from problem.report import read_result

        plot_report(read_result(path), out)
    elif kind == "identifiability":
        from catenary.plot_identifiability import plot_identifiability

        plot_identifiability(ds, out)
    else:
        raise UserError(
            f"{path}: attribute catenary_kind: expected 'static', 'run', 'identify', "
            f"'identify-gn' or 'identifiability', got {kind!r}"
        )
    return out


def run(args) -> int:
    print(f"wrote {plot_file(args.file, args.out)}")
    return 0
