"""``catenary`` command line: static, modes, simulate, synth, identify, identifiability, demo, plot.

Unknown options that start with ``-`` are handed to PETSc (e.g. ``-static_ksp_type gmres``).
Errors in user input are printed on one line (no traceback) with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from catenary import __version__
from common.errors import UserError

# command name -> module catenary.commands.<name>; imported only when needed (a command's
# imports are its own: ``simulate`` does not load the identification or Prefect)
COMMANDS = (
    "static", "modes", "simulate", "synth", "identify", "identifiability", "line", "demo", "plot",
    "report",
)  # fmt: skip
USER_ERRORS = (UserError,)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``catenary static: error: ...``, exit
    status 2), like the errors in user input found later; ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of the command ``only`` alone (the one being run)."""
    p = Parser(prog="catenary", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"catenary {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"catenary.commands.{name}").add_parser(sub)
    return p


def _follows_option(rest: list[str], i: int) -> bool:
    return i > 0 and rest[i - 1].startswith("-")


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    if issubclass(category, UserWarning):
        print(f"catenary: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args, rest = parser.parse_known_args(argv)
    bad = [a for i, a in enumerate(rest) if not a.startswith("-") and not _follows_option(rest, i)]
    if bad:
        parser.error(f"unrecognized arguments: {' '.join(bad)}")
    args.petsc_options = list(rest)
    try:
        with warnings.catch_warnings():  # a user-facing warning on one line, no source line
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except USER_ERRORS as e:
        print(f"catenary: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("catenary: interrupted (results written so far are kept)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
