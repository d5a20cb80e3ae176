"""The user-input error: each message names the file or option, the field and what is allowed."""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(Exception):
    """An error in user input; the CLI prints it on one line (no traceback), exit status 2."""
