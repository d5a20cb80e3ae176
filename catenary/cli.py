"""``catenary`` command line: static, modes, simulate, synth, identify, identifiability, demo, plot.

Unknown options that start with ``-`` are handed to PETSc (e.g. ``-static_ksp_type gmres``).
Errors in user input are printed on one line (no traceback) with exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from catenary import __version__
from catenary.commands import (
    demo,
    identifiability,
    identify,
    line,
    modes,
    plot,
    simulate,
    static,
    synth,
)
from fem.errors import UserError as ModelInputError
from inverse.errors import UserError as IdentificationInputError

COMMANDS = (static, modes, simulate, synth, identify, identifiability, line, demo, plot)
USER_ERRORS = (ModelInputError, IdentificationInputError)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="catenary", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"catenary {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def _follows_option(rest: list[str], i: int) -> bool:
    return i > 0 and rest[i - 1].startswith("-")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    bad = [a for i, a in enumerate(rest) if not a.startswith("-") and not _follows_option(rest, i)]
    if bad:
        parser.error(f"unrecognized arguments: {' '.join(bad)}")
    args.petsc_options = list(rest)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as e:
        print(f"catenary: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("catenary: interrupted (results written so far are kept)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
