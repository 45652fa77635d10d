"""The error type of a user's mistake."""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(Exception):
    """A user mistake (bad input): printed as one line, exit code 2, no traceback."""
