"""Where the workspace is when the caller does not say."""

from __future__ import annotations

import os

__all__ = ["workspace_url"]


def workspace_url(value: str | None) -> str:
    """The workspace location: the option, else $SCENE3D_WORKSPACE, else ./workspace."""
    return value or os.environ.get("SCENE3D_WORKSPACE") or os.path.abspath("workspace")
