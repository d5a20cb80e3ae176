"""What several commands share: the forward spec from the options, the communicator."""

from __future__ import annotations

import argparse

from catenary.commands.arguments import check_model_size, ranged
from problem.spec import ForwardSpec, default_cache_dir

__all__ = ["add_case", "add_modes", "check_case", "check_files", "check_spans", "forward_spec",
           "world"]  # fmt: skip

ELEMENT_SIZE_RANGE = "(0, 10]"  # m, as the case key simulation.element_size


def world():
    """The communicator of a command: all ranks of ``mpirun`` (the CLI is the entry point)."""
    from mpi4py import MPI

    return MPI.COMM_WORLD


def add_case(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "case", help="built-in case name (ca220, ca220-small, ca220-per-wire) or a TOML case file"
    )
    p.add_argument("--element-size", type=ranged(ELEMENT_SIZE_RANGE, "m"), default=None,
                   help="m (default: case)")  # fmt: skip


def add_modes(p: argparse.ArgumentParser, modes_file: bool = True) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--n-modes", type=ranged(">= 1", integer=True), default=None,
                   help="number of modes")  # fmt: skip
    g.add_argument("--f-max", type=ranged("> 0", "Hz"), default=None,
                   help="Hz, keep modes below (default 60)")  # fmt: skip
    p.add_argument("--cache-dir", default=None, help="modal basis cache folder")
    p.add_argument("--no-cache", action="store_true", help="do not use the basis cache")
    if modes_file:
        p.add_argument("--modes", default=None, help="modal basis file from `catenary modes`")


def check_case(args: argparse.Namespace):
    """The case of ``args.case`` (its keys checked when read), refused if its model (and the
    ``--n-modes`` basis) would not fit this machine's memory."""
    from fem.case import load_case

    case = load_case(args.case)
    check_model_size(case, args.element_size, getattr(args, "n_modes", None))
    return case


def check_spans(text: str | None, case, option: str = "--spans") -> None:
    """``FIRST:LAST`` spans of ``case`` (1..number of spans), or None (the case default)."""
    from common.errors import UserError
    from problem.runs import parse_range

    span_range = parse_range(text, option)
    n = len(case.spans)
    if span_range is not None and not 1 <= span_range[0] <= span_range[1] <= n:
        raise UserError(f"{option}: spans of {case.name} are 1..{n}, got {text!r}")


def check_files(option: str, *paths: str | None) -> None:
    """Each given input file exists."""
    from pathlib import Path

    from common.errors import UserError

    for p in paths:
        if p is not None and not Path(p).is_file():
            raise UserError(f"{option}: {p}: file not found")


def forward_spec(args: argparse.Namespace, restart: bool = True) -> ForwardSpec:
    """The :class:`ForwardSpec` of a command's options (and the PETSc options it was given),
    the case checked first (:func:`check_case`)."""
    check_case(args)
    if getattr(args, "no_cache", False):
        cache = None
    else:
        cache = getattr(args, "cache_dir", None) or default_cache_dir()
    return ForwardSpec(
        case=args.case,
        element_size=args.element_size,
        n_modes=getattr(args, "n_modes", None),
        f_max=getattr(args, "f_max", None),
        cache_dir=cache,
        modes_file=getattr(args, "modes", None),
        restart=restart,
        petsc_options=tuple(getattr(args, "petsc_options", ())),
    )
