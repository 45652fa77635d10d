"""The ``scene3d`` Typer application and options shared by every command.

Command modules live in ``flows/commands/`` and register themselves on
:data:`app`; ``flows/cli.py`` imports them all.
"""

from __future__ import annotations

import typer

from service.errors import UserError
from service.workspace import workspace_url

__all__ = ["UserError", "WorkspaceOpt", "app", "fail", "workspace_url"]

app = typer.Typer(name="scene3d", add_completion=False, no_args_is_help=True,
                  help="Complete 3D scene models from single RGB-D images — a dataset service.")


@app.callback()
def _root() -> None:
    """Complete 3D scene models from single RGB-D images — a dataset service."""

WorkspaceOpt = typer.Option(None, "--workspace", "-w",
                            help="Workspace folder or fsspec URL (default: $SCENE3D_WORKSPACE or ./workspace).")


def fail(message: str, code: int = 2) -> "typer.Exit":
    """Print one clear error line to stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)
