"""The temporary Prefect API server a run starts for itself when no ``PREFECT_API_URL`` is set.

It is Prefect's own server app (``prefect.server.api.server:create_app``) served by uvicorn,
started the way Prefect's ``SubprocessASGIServer`` starts it (same environment, port search,
health check and shutdown), with the settings of :data:`flows.runtime.TEMPORARY_SERVER_ENV`
(batched writes, no automation triggers) under the user's environment, and its background
task worker (Docket) polling every 2 s instead of every 0.25 s. The launcher and the
worker's longer polls are in :mod:`flows.patches`; the server process is
``python -m flows.api_server --port P``.

A real Prefect server (``deploy/``) is not touched by any of this.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "start_temporary_server"]


def start_temporary_server(env: dict[str, str], timeout: int):
    """Start a temporary API server (settings ``env`` unless the environment sets them) and
    wait until it answers; it is stopped at exit, or by its ``stop()``. Returns the launcher
    (``.api_url``, ``.server_process``, ``.stop()``)."""
    from .patches import temporary_server_class

    server = temporary_server_class()()
    server.extra_env = dict(env)
    server.start(timeout=timeout)
    return server


def main(argv: list[str] | None = None) -> None:
    """Serve Prefect's API on 127.0.0.1 (exit status 3 if the port is taken, as uvicorn's)."""
    p = argparse.ArgumentParser(prog="python -m flows.api_server", description=__doc__.split("\n")[0])
    p.add_argument("--port", type=int, required=True, help="port on 127.0.0.1")
    args = p.parse_args(argv)
    from .patches import quiet_background_worker

    quiet_background_worker()
    import uvicorn

    config = uvicorn.Config("prefect.server.api.server:create_app", factory=True, host="127.0.0.1",
                            port=args.port, log_level="error", lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    if not server.started:
        sys.exit(3)  # what uvicorn.run does when the server could not start (port taken)


if __name__ == "__main__":
    main()
