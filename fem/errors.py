"""The case-file error (a :class:`common.errors.UserError` naming the file, key and problem)."""

from __future__ import annotations

from common.errors import UserError

__all__ = ["CaseError", "UserError"]


class CaseError(UserError):
    """A case file is invalid."""

    def __init__(self, file: str, key: str, problem: str):
        self.file, self.key, self.problem = file, key, problem
        super().__init__(f"{file}: {key}: {problem}")
