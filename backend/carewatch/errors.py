"""Errors that reach users as a clear message instead of a traceback."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class InputError(ValueError):
    """Bad user input: names the file, line and field where known."""

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = str(path) if path is not None else None
        self.line = line
        self.field = field
        self.detail = message
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field {field!r}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class NotFoundError(LookupError):
    """A named thing does not exist (or the caller may not know that it does): HTTP 404."""

    def __init__(self, message: str) -> None:
        self.detail = message
        super().__init__(message)


class ConflictError(Exception):
    """The request is valid but clashes with the current state (a duplicate, a closed session): HTTP 409."""

    def __init__(self, message: str) -> None:
        self.detail = message
        super().__init__(message)


class UnauthorizedError(Exception):
    """The caller is not who they claim (wrong credentials): HTTP 401."""

    def __init__(self, message: str) -> None:
        self.detail = message
        super().__init__(message)


class ForbiddenError(PermissionError):
    """The caller is known but may not do this (a nurse changing what only admins change): HTTP 403."""

    def __init__(self, message: str) -> None:
        self.detail = message
        super().__init__(message)


class ThrottledError(Exception):
    """Refused for now (too many failures lately); retry after ``retry_after_s``: HTTP 429 with ``Retry-After``."""

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        self.detail = message
        self.retry_after_s = retry_after_s
        super().__init__(message)


class RefusedError(Exception):
    """A valid request that the data at hand cannot serve: HTTP 422 with its own problem ``type``.

    ``problem_type`` is the last part of the problem type URI; ``figures`` (numbers and codes that
    explain the refusal) become extension members of the problem.
    """

    def __init__(self, message: str, *, problem_type: str, **figures: Any) -> None:
        self.detail = message
        self.problem_type = problem_type
        self.figures: dict[str, Any] = figures
        super().__init__(message)
