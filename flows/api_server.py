"""The temporary Prefect API server a run starts for itself when no ``PREFECT_API_URL`` is set.

It is Prefect's own server app (``prefect.server.api.server:create_app``), started the way
Prefect's ``SubprocessASGIServer`` starts it (same environment, port search, health check
and shutdown), with one difference: its background task worker (Docket) polls every 2 s
instead of every 0.25 s. That worker runs the server's housekeeping (log clean-up,
late-run and lease sweeps); a temporary server serving one run has no latency to lose there,
but the polling alone cost ~0.3 % of a core for the whole run, on the core a 1-worker flow's
stages run on (README, Speed). Prefect has no setting for these intervals, so the server
process (``python -m flows.api_server --port P``) gives Docket's ``Worker`` longer defaults
before it builds the app. If a Prefect release no longer constructs its worker the way this
expects, the server runs with Prefect's defaults, unchanged.

A real Prefect server (``deploy/``) is not touched by any of this.
"""

from __future__ import annotations

import argparse
import functools
import os
import subprocess
import sys
from datetime import timedelta
from typing import Any

__all__ = ["DOCKET_POLL", "main", "quiet_background_worker", "start_temporary_server"]

#: How often the temporary server's background worker polls for work and for due tasks.
DOCKET_POLL = timedelta(seconds=2)


def quiet_background_worker(poll: timedelta = DOCKET_POLL) -> bool:
    """Make the server's background worker poll every ``poll``; ``False`` (and nothing
    changed) if Prefect no longer builds it from :class:`docket.Worker`."""
    try:
        from docket import Worker
        from prefect.server.api import background_workers
    except ImportError:
        return False
    current = getattr(background_workers, "Worker", None)
    if getattr(current, "_scene3d_poll", None) is not None:
        return True  # already done in this process
    if current is not Worker:
        return False

    class QuietWorker(Worker):
        _scene3d_poll = poll

        def __init__(self, docket: Any, *args: Any, **kwargs: Any) -> None:
            kwargs.setdefault("minimum_check_interval", poll)
            kwargs.setdefault("scheduling_resolution", poll)
            super().__init__(docket, *args, **kwargs)

    background_workers.Worker = QuietWorker
    return True


def _command(port: int) -> list[str]:
    return [sys.executable, "-m", "flows.api_server", "--port", str(port)]


@functools.cache
def _launcher():
    """Prefect's temporary-server launcher, running :func:`main` instead of plain uvicorn
    (built on first use: importing Prefect's server module takes a while)."""
    from prefect.server.api.server import SubprocessASGIServer
    from prefect.settings import get_current_settings

    class TemporaryServer(SubprocessASGIServer):
        _instances: dict = {}  # not shared with Prefect's own launcher
        extra_env: dict[str, str] = {}

        def _run_uvicorn_command(self) -> subprocess.Popen[Any]:
            # the environment Prefect gives its own temporary server; ours under the user's
            env = {**self.extra_env, **os.environ,
                   "PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1",
                   "PREFECT__SERVER_FINAL": "1",
                   **get_current_settings().to_environment_variables(exclude_unset=True)}
            return subprocess.Popen(_command(self.port), env=env)

    return TemporaryServer


def start_temporary_server(env: dict[str, str], timeout: int):
    """Start a temporary API server (settings ``env`` unless the environment sets them) and
    wait until it answers; it is stopped at exit, or by its ``stop()``. Returns the launcher
    (``.api_url``, ``.server_process``, ``.stop()``)."""
    server = _launcher()()
    server.extra_env = dict(env)
    server.start(timeout=timeout)
    return server


def main(argv: list[str] | None = None) -> None:
    """Serve Prefect's API on 127.0.0.1 (exit status 3 if the port is taken, as uvicorn's)."""
    p = argparse.ArgumentParser(prog="python -m flows.api_server", description=__doc__.split("\n")[0])
    p.add_argument("--port", type=int, required=True, help="port on 127.0.0.1")
    args = p.parse_args(argv)
    quiet_background_worker()
    import uvicorn

    config = uvicorn.Config("prefect.server.api.server:create_app", factory=True, host="127.0.0.1",
                            port=args.port, log_level="error", lifespan="on")
    server = _server_class()(config)
    try:
        server.run()
    except KeyboardInterrupt:
        pass
    if not server.started:
        sys.exit(3)  # what uvicorn.run does when the server could not start (port taken)


@functools.cache
def _server_class():
    """``uvicorn.Server``, looking for its exit once a second instead of ten times.

    uvicorn's main loop wakes every 0.1 s to see whether a signal asked it to stop (and to
    refresh its ``Date`` header once a second): ~0.1 % of a core with nothing to serve, on the
    core a 1-worker flow's stages run on. Here it wakes once a second, and at once when a
    signal comes (:meth:`handle_exit` wakes it), so it stops as fast as before. If a uvicorn
    release no longer has the hooks this relies on, its own ``Server`` is used unchanged.
    """
    import asyncio

    import uvicorn

    if not all(callable(getattr(uvicorn.Server, name, None)) for name in ("main_loop", "on_tick", "handle_exit")):
        return uvicorn.Server

    class QuietServer(uvicorn.Server):
        _wake: asyncio.Event | None = None
        _loop: asyncio.AbstractEventLoop | None = None

        async def main_loop(self) -> None:
            self._loop, self._wake = asyncio.get_running_loop(), asyncio.Event()
            counter = 0
            should_exit = await self.on_tick(counter)
            while not should_exit:
                counter = (counter + 10) % 864000  # on_tick counts tenths of a second
                try:
                    await asyncio.wait_for(self._wake.wait(), timeout=1.0)
                except asyncio.TimeoutError:
                    pass
                should_exit = await self.on_tick(counter)

        def handle_exit(self, sig: int, frame: Any) -> None:
            super().handle_exit(sig, frame)
            if self._loop is not None and self._wake is not None:
                self._loop.call_soon_threadsafe(self._wake.set)

    return QuietServer


if __name__ == "__main__":
    main()
