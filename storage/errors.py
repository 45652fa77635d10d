"""Errors raised by the workspace storage layer.

All are ``ValueError`` / ``LookupError`` subclasses carrying a message that
names the dataset, image and array concerned, so the CLI prints them as one
``error:`` line.
"""

from __future__ import annotations

__all__ = ["CorruptEntry", "DatasetNotFound", "EntryNotFound"]


class DatasetNotFound(ValueError):
    """A dataset name that the workspace does not hold."""

    def __init__(self, name: str, available: list[str] | None = None, where: str = "") -> None:
        self.name = name
        self.available = list(available or [])
        avail = ", ".join(self.available) if self.available else "none"
        loc = f" in workspace {where}" if where else ""
        super().__init__(f"unknown dataset {name!r}{loc} (available: {avail})")


class CorruptEntry(ValueError):
    """A stored entry (array chunk or metadata) that cannot be decoded."""

    def __init__(self, message: str, *, image_id: str = "", array: str = "") -> None:
        self.image_id = image_id
        self.array = array
        super().__init__(message)


class EntryNotFound(KeyError):
    """A requested entry (image, array, stage output, model) that is absent or incomplete."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
