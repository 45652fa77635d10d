"""Entry point of the ``scene3d`` console script.

Every module in ``flows/commands/`` registers its commands on ``flows.app.app``.
User mistakes (``ValueError``, ``FileNotFoundError``, ``UserError`` …) print one
line naming the input and exit with status 2, never a traceback.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

from . import commands
from .app import app


def _load_commands() -> None:
    for mod in sorted(m.name for m in pkgutil.iter_modules(commands.__path__)):
        importlib.import_module(f"{commands.__name__}.{mod}")


def main(argv: list[str] | None = None) -> int:
    from service.errors import UserError

    from .runtime import exit_on_sigterm

    exit_on_sigterm()  # `kill PID` stops the command's Dask cluster and Prefect server too
    _load_commands()
    try:
        rv = app(args=argv, standalone_mode=False, prog_name="scene3d")
        return int(rv) if isinstance(rv, int) else 0
    except SystemExit as e:
        return int(e.code or 0) if not isinstance(e.code, str) else 1
    except (UserError, ValueError, FileNotFoundError, KeyError, OSError) as e:
        msg = str(e) if not isinstance(e, KeyError) else str(e.args[0] if e.args else e)
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except Exception as e:  # Typer's vendored click: usage errors, Exit, Abort
        if hasattr(e, "exit_code"):
            if hasattr(e, "show"):
                e.show()
            return int(e.exit_code)
        if type(e).__name__ == "Abort":
            print("aborted", file=sys.stderr)
            return 1
        raise


if __name__ == "__main__":
    sys.exit(main())


def entry() -> None:
    """Console-script wrapper: exits with :func:`main`'s status."""
    sys.exit(main())
