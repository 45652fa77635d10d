"""``scene3d version``."""

import typer

from ..app import app


@app.command()
def version() -> None:
    """Print the scene3d version."""
    import scenelib

    typer.echo(f"scene3d {scenelib.__version__}")
