"""Every place where scene3d reaches into another library's internals, in one module.

Each entry names the upstream hook it needs (the class, attribute or method it
subclasses or calls), what it is for and what it was measured to save; each has a
test (``tests/flows/test_patches.py``) that fails when a Prefect / Dask release no
longer has the hook, instead of the change silently doing nothing.

``TemporaryServer`` — subclass of Prefect's ``prefect.server.api.server.SubprocessASGIServer``
    (the launcher of Prefect's own temporary API server) overriding its private
    ``_run_uvicorn_command``. Hook: ``SubprocessASGIServer.start`` calls
    ``self._run_uvicorn_command()`` and keeps a per-port singleton in ``_instances``.
    For: the server a run starts for itself gets :data:`flows.runtime.TEMPORARY_SERVER_ENV`
    (task-run recorder and event persister writing in batches of 200, automation triggers
    off) under the user's environment, and runs as ``python -m flows.api_server``. Saves:
    batched task-run writes took the server's CPU per image from 0.32-0.39 s to
    0.105-0.109 s (no-op stages, 30 images, three runs each), ~1.2 % of a 1-worker run of
    the paper's stages (18-19 s per image) on the core the stages run on; triggers off:
    idle server 1.55-1.68 -> 1.37 % of a core.

``QuietWorker`` — subclass of ``docket.Worker`` put in place of the name ``Worker`` of
    ``prefect.server.api.background_workers`` (:func:`quiet_background_worker`, in the
    temporary server's process only, before it builds the app). Hook: that module builds
    the server's background worker as ``Worker(docket, ...)``, and ``docket.Worker`` takes
    ``minimum_check_interval`` / ``scheduling_resolution``. For: the background worker
    (log clean-up, late-run and lease sweeps) polls every 2 s instead of every 0.25 s;
    Prefect has no setting for it. Saves: ~0.3 % of a core for the whole run, on the core
    a 1-worker flow's stages run on (idle server with triggers off as well: 1.6 -> 1.0 %).
    Below 1 % of a run, but kept: the 1-worker overhead it adds to (pooled +4.8 %) is
    measured against a 5 % target with about a point of run-to-run swing, and the
    difference would not be seen, only paid. If a Prefect release builds its worker
    otherwise, the server runs with Prefect's defaults (the hook test fails).

``refresh_global_settings_context`` — :func:`flows.runtime.ensure_prefect_api` calls
    ``prefect.context.refresh_global_settings_context()`` after exporting the URL of the
    server it started. Hook: that function (no arguments). For: Prefect reads its settings
    at import, before the run's server exists; without the refresh the flow engine and each
    Dask worker started temporary servers of their own (a 1-worker run had two servers, the
    second ~1 % of a core, and the stages' task runs were recorded on the worker's private
    server).

Settings, not patches, that a release could rename without an error (checked by the same
tests): the Prefect settings of :data:`flows.runtime.SERVER_ENV` / ``TEMPORARY_SERVER_ENV``
and the Dask keys of :data:`flows.runtime.WORKER_DASK_CONFIG` (profiler off, event-loop tick
0.5 s, monitors 2 s / 0.5 s: the plain loop inside a worker ran 4.5 % slower than a plain
process with Dask's defaults, 0.9 % with these) and ``distributed.nanny.pre-spawn-environ``
(workers spawned without ``MALLOC_TRIM_THRESHOLD_``: stages 1.6-1.8x slower with it).
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from datetime import timedelta
from typing import Any

__all__ = ["DOCKET_POLL", "HOOKS", "missing_hooks", "quiet_background_worker", "server_command",
           "temporary_server_class"]

#: How often the temporary server's background worker polls for work and for due tasks.
DOCKET_POLL = timedelta(seconds=2)


def server_command(port: int) -> list[str]:
    """The command of the temporary API server process (:func:`flows.api_server.main`)."""
    return [sys.executable, "-m", "flows.api_server", "--port", str(port)]


@functools.cache
def temporary_server_class():
    """``TemporaryServer``: Prefect's temporary-server launcher, starting
    :func:`server_command` with its ``extra_env`` under the user's environment (built on
    first use: importing Prefect's server module takes a while)."""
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
            return subprocess.Popen(server_command(self.port), env=env)

    return TemporaryServer


def quiet_background_worker(poll: timedelta = DOCKET_POLL) -> bool:
    """Make the server's background worker poll every ``poll`` (``QuietWorker``); ``False``
    (and nothing changed) if Prefect no longer builds it from :class:`docket.Worker`."""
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


def _docket_worker_hook() -> str | None:
    import inspect

    try:
        from docket import Worker
        from prefect.server.api import background_workers
    except ImportError as e:
        return f"docket.Worker or prefect.server.api.background_workers is gone ({e})"
    current = getattr(background_workers, "Worker", None)
    if current is not Worker and getattr(current, "_scene3d_poll", None) is None:
        return f"prefect.server.api.background_workers.Worker is {current!r}, not docket.Worker"
    params = inspect.signature(Worker.__init__).parameters
    missing = [p for p in ("minimum_check_interval", "scheduling_resolution") if p not in params]
    if missing:
        return f"docket.Worker() no longer takes {missing}"
    if "Worker(" not in inspect.getsource(background_workers):
        return "prefect.server.api.background_workers no longer builds its worker as Worker(...)"
    return None


def _server_launcher_hook() -> str | None:
    import inspect

    try:
        from prefect.server.api.server import SubprocessASGIServer
    except ImportError as e:
        return f"prefect.server.api.server.SubprocessASGIServer is gone ({e})"
    for name in ("_run_uvicorn_command", "start", "stop"):
        if not callable(getattr(SubprocessASGIServer, name, None)):
            return f"SubprocessASGIServer.{name} is gone"
    if not isinstance(getattr(SubprocessASGIServer, "_instances", None), dict):
        return "SubprocessASGIServer._instances (its per-port singletons) is gone"
    params = list(inspect.signature(SubprocessASGIServer._run_uvicorn_command).parameters)
    if params != ["self"]:
        return f"SubprocessASGIServer._run_uvicorn_command takes {params}, expected (self)"
    if "self._run_uvicorn_command(" not in inspect.getsource(SubprocessASGIServer.start):
        return "SubprocessASGIServer.start no longer calls self._run_uvicorn_command()"
    return None


def _refresh_settings_hook() -> str | None:
    import inspect

    try:
        from prefect.context import refresh_global_settings_context
    except ImportError as e:
        return f"prefect.context.refresh_global_settings_context is gone ({e})"
    if any(p.default is inspect.Parameter.empty
           for p in inspect.signature(refresh_global_settings_context).parameters.values()):
        return "prefect.context.refresh_global_settings_context needs arguments now"
    return None


def _prefect_settings_hook() -> str | None:
    from unittest import mock

    from prefect.settings import Settings

    from . import runtime

    TEMPORARY_SERVER_ENV = runtime.TEMPORARY_SERVER_ENV
    with mock.patch.dict(os.environ, TEMPORARY_SERVER_ENV):
        known = Settings().to_environment_variables(exclude_unset=True)
    unknown = sorted(k for k in TEMPORARY_SERVER_ENV if k not in known)
    return f"Prefect no longer has the setting(s) {unknown}" if unknown else None


def _dask_config_hook() -> str | None:
    import dask
    import distributed  # noqa: F401 - loads distributed's configuration defaults

    from . import runtime

    WORKER_DASK_CONFIG = runtime.WORKER_DASK_CONFIG

    gone = object()
    unknown = sorted(k for k in [*WORKER_DASK_CONFIG, "distributed.nanny.pre-spawn-environ"]
                     if dask.config.get(k, default=gone) is gone)
    return f"Dask no longer has the configuration key(s) {unknown}" if unknown else None


#: name -> check returning ``None`` when the upstream hook is there, else what is missing
HOOKS = {"TemporaryServer": _server_launcher_hook,
         "QuietWorker": _docket_worker_hook,
         "refresh_global_settings_context": _refresh_settings_hook,
         "prefect server settings": _prefect_settings_hook,
         "dask worker settings": _dask_config_hook}


def missing_hooks() -> dict[str, str]:
    """The hooks of :data:`HOOKS` that the installed libraries no longer have (name -> what)."""
    out = {}
    for name, check in HOOKS.items():
        problem = check()
        if problem:
            out[name] = problem
    return out
