"""Where flows run: the Prefect API and the Dask cluster.

Two measured pitfalls shape this module:

* with no ``PREFECT_API_URL`` every Dask worker process would start its own
  temporary Prefect server, so :func:`ensure_prefect_api` starts ONE ephemeral
  server per process (or keeps the configured one — a real server, or the test
  harness's) and exports its URL in the environment *before* any worker is
  spawned;
* ``DaskTaskRunner(cluster_kwargs=...)`` builds and tears down a cluster per
  flow run, so :func:`local_cluster` creates the ``LocalCluster`` once per process
  and :func:`task_runner` hands out ``DaskTaskRunner(address=...)``.

``--scheduler tcp://HOST:PORT`` uses an existing Dask cluster instead; nothing
else changes. Scripts that create a local cluster need the
``if __name__ == "__main__":`` guard (workers are spawned processes).
"""

from __future__ import annotations

import atexit
import json
import os
import threading
from dataclasses import dataclass

import psutil

__all__ = ["RuntimeSettings", "SERVER_ENV", "TEMPORARY_SERVER_ENV", "WORKER_DASK_CONFIG", "WORKER_ENVIRON", "close_local_cluster", "ensure_prefect_api",
           "worker_dask_env",
           "exit_on_sigterm", "local_cluster", "quiet_prefect_env", "task_runner", "worker_environ_config"]

_LOCK = threading.Lock()
_CLUSTER = None
_CLUSTER_ARGS: tuple | None = None
_SERVER = None


@dataclass(frozen=True)
class RuntimeSettings:
    """Settings read from the environment once, at the edge.

    ``SCENE3D_WORKERS`` (default: one per core), ``SCENE3D_WORKER_MEMORY``
    (default: the machine's memory split over the workers, e.g. ``"2GiB"``),
    ``SCENE3D_DASK_SCHEDULER`` (an existing cluster's address).
    """

    workers: int | None = None
    memory_limit: str | None = None
    scheduler: str | None = None

    @classmethod
    def from_env(cls) -> "RuntimeSettings":
        w = os.environ.get("SCENE3D_WORKERS")
        return cls(workers=int(w) if w else None,
                   memory_limit=os.environ.get("SCENE3D_WORKER_MEMORY") or None,
                   scheduler=os.environ.get("SCENE3D_DASK_SCHEDULER") or None)


def quiet_prefect_env() -> None:
    """Offline and quiet defaults (unless already set): no telemetry, a long
    ephemeral-server start timeout."""
    os.environ.setdefault("DO_NOT_TRACK", "1")
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")


#: Settings of the Prefect API servers this project starts (the ephemeral one; also given in
#: ``deploy/docker-compose.yml`` for a real one). The task-run recorder turns the state events
#: task runs emit into task-run rows; by default it writes each event in its own transaction.
#: A run emits about 30 per image (10 task runs: the image's and its stages', 3 states each),
#: which cost the server ~0.35 s of CPU per image, on the cores the stages run on (a 1-worker
#: flow pinned to one core ran 6-7 % longer than the plain loop). Written in batches of up
#: to 200, or every 5 s (the flush interval, unchanged), ~0.11 s (README, Speed): task runs
#: appear in the UI up to 5 s later. A final flush runs when the server stops. The event
#: persister (the same events, into the event feed) flushes every 20 by default; at 200 the
#: server's CPU per image went 117 -> 101 ms (40 images, no-op stages).
SERVER_ENV = {"PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE": "200",
              "PREFECT_SERVER_SERVICES_EVENT_PERSISTER_BATCH_SIZE": "200"}

#: Settings of the temporary API server a run starts for itself (:mod:`flows.api_server`;
#: :mod:`flows.patches` checks that Prefect still has each of them):
#: :data:`SERVER_ENV`, and no automation triggers. Their evaluation loop runs every few
#: seconds whether or not there are automations (~0.2 % of a core, idle server 1.55-1.68 ->
#: 1.37 %); nobody can have made automations on a server that lives for one run. A real
#: server (``deploy/``) keeps them.
TEMPORARY_SERVER_ENV = {**SERVER_ENV, "PREFECT_SERVER_SERVICES_TRIGGERS_ENABLED": "false"}


def ensure_prefect_api() -> str:
    """The Prefect API URL every process of this run talks to.

    A configured ``PREFECT_API_URL`` (environment, profile, or the test
    harness's temporary settings) is kept; otherwise one ephemeral API server
    is started for this process (once). Either way the URL is exported to
    ``os.environ`` so Dask worker processes spawned later inherit it.

    Returns
    -------
    str
        The API URL, e.g. ``http://127.0.0.1:8431/api``.
    """
    global _SERVER
    quiet_prefect_env()
    from prefect.settings import get_current_settings

    with _LOCK:
        url = get_current_settings().api.url
        started = not url
        if started:
            from .api_server import start_temporary_server

            if _SERVER is None:
                _SERVER = start_temporary_server(
                    TEMPORARY_SERVER_ENV,
                    timeout=int(os.environ["PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"]))
            url = _SERVER.api_url
        os.environ["PREFECT_API_URL"] = str(url)
        if started:
            # Prefect read its settings when it was imported (before the server existed);
            # without this its flow engine starts a server of its own, and so does each
            # worker, from the settings the flow hands to its tasks (README, Speed). The
            # hook is checked with the others of flows.patches.
            from prefect.context import refresh_global_settings_context

            refresh_global_settings_context()
        return str(url)


def exit_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit(143)`` so that ``kill PID`` of a scene3d command runs its
    exit handlers: the local Dask cluster and the temporary Prefect API server are stopped
    instead of being left behind as orphans (SIGKILL cannot be caught: a killed command's
    run resumes on the next call, but its server process must be stopped by hand).

    Only from the main thread, and only where SIGTERM still has its default action.
    """
    import signal

    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        def _exit(signum, frame):  # noqa: ARG001 - signal handler signature
            raise SystemExit(128 + signum)

        signal.signal(signal.SIGTERM, _exit)


def _default_memory_limit(n_workers: int) -> str:
    total = psutil.virtual_memory().total
    per = int(total * 0.8 / max(1, n_workers))
    return f"{per // 2**20}MiB"


#: Environment of spawned worker processes: one thread for each numeric library (one
#: task thread per worker), and *no* ``MALLOC_TRIM_THRESHOLD_``. Dask's default sets it to
#: 65536, which also fixes glibc's mmap threshold, so every numpy temporary over 128 KiB
#: is mapped and unmapped afresh: the pipeline's stages ran 1.6-1.8x slower inside a
#: worker than in a plain process (20 images at paper settings: 700 s against 431 s of
#: stage time; README, Speed).
WORKER_ENVIRON = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}


#: Dask settings of workers started from this process. Everything the worker's event loop
#: does runs in its main thread and takes the GIL from the stage running in the task thread:
#:
#: * the statistical profiler is off: it samples the task thread's stack every 10 ms; with it
#:   the main thread used 2.2-2.7 s of CPU per 45 s of stages instead of 0.9-1.1 s, and
#:   2-image flows ran 5-9 % longer (README, Speed). The dashboard's Profile page stays
#:   empty; turn it back on to use it;
#: * the event loop's health tick runs every 0.5 s instead of every 20 ms: it woke the main
#:   thread 50 times a second (1.8 % of a core, idle or busy) to check that the loop is not
#:   blocked; it still warns when the loop is stuck for 3 s;
#: * the system monitor samples every 2 s instead of 0.5 s, without host-wide disk counters,
#:   and the memory monitor (spill / pause) checks every 0.5 s instead of 0.1 s: sampled with
#:   py-spy, these psutil reads were most of what the main thread did between ticks. The
#:   dashboard's system graphs get coarser; the nanny still enforces the memory limit.
WORKER_DASK_CONFIG = {"distributed.worker.profile.enabled": False,
                      "distributed.admin.tick.interval": "500ms",
                      "distributed.admin.system-monitor.interval": "2s",
                      "distributed.admin.system-monitor.disk": False,
                      "distributed.worker.memory.monitor-interval": "500ms"}


def worker_dask_env() -> dict[str, str]:
    """:data:`WORKER_ENVIRON` and :data:`WORKER_DASK_CONFIG` as ``DASK_*`` environment variables,
    for workers started elsewhere (``dask worker`` on other hosts, dask-jobqueue job scripts):
    Dask reads them into its configuration at import."""
    env = {"DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": json.dumps(WORKER_ENVIRON)}
    for key, value in WORKER_DASK_CONFIG.items():
        env["DASK_" + "__".join(part.upper().replace("-", "_") for part in key.split("."))] = str(value)
    return env


def worker_environ_config() -> None:
    """Make Dask nannies started by this process spawn workers with :data:`WORKER_ENVIRON`
    and :data:`WORKER_DASK_CONFIG` (process-wide, so workers a nanny restarts after a loss
    get them too: a nanny hands its configuration to the worker it spawns)."""
    import dask

    dask.config.set({"distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON), **WORKER_DASK_CONFIG})


def local_cluster(workers: int | None = None, memory_limit: str | None = None):
    """The process's Dask ``LocalCluster``, created on first use.

    One worker process per core (or ``workers``), one thread each, a memory limit
    per worker, listening on 127.0.0.1 only. Asking again with the same arguments
    returns the same cluster; different arguments replace it.
    """
    global _CLUSTER, _CLUSTER_ARGS
    from distributed import LocalCluster

    settings = RuntimeSettings.from_env()
    n = int(workers or settings.workers or os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers must be >= 1, got {n}")
    mem = memory_limit or settings.memory_limit or _default_memory_limit(n)
    ensure_prefect_api()  # before spawning workers: they inherit PREFECT_API_URL
    with _LOCK:
        if _CLUSTER is not None and _CLUSTER_ARGS == (n, mem) and _CLUSTER.status.name == "running":
            return _CLUSTER
        if _CLUSTER is not None:
            _close_locked()
        worker_environ_config()
        _CLUSTER = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, memory_limit=mem,
                                host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=40)
        _CLUSTER_ARGS = (n, mem)
        return _CLUSTER


def _close_locked() -> None:
    global _CLUSTER, _CLUSTER_ARGS
    if _CLUSTER is not None:
        try:
            _CLUSTER.close()
        except Exception:  # noqa: BLE001 - best effort at shutdown
            pass
    _CLUSTER, _CLUSTER_ARGS = None, None


def close_local_cluster() -> None:
    """Shut the process's ``LocalCluster`` down (also done at exit)."""
    with _LOCK:
        _close_locked()


atexit.register(close_local_cluster)


def task_runner(workers: int | None = None, scheduler: str | None = None,
                memory_limit: str | None = None):
    """A ``DaskTaskRunner`` on an existing scheduler or the process's local cluster.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default one per core). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a running Dask scheduler, ``tcp://HOST:PORT``.
    """
    from prefect_dask import DaskTaskRunner

    if workers is not None and scheduler:
        raise ValueError("give either --workers or --scheduler, not both")
    scheduler = scheduler or RuntimeSettings.from_env().scheduler
    ensure_prefect_api()
    if scheduler:
        if "://" not in scheduler:
            scheduler = f"tcp://{scheduler}"
        return DaskTaskRunner(address=scheduler)
    return DaskTaskRunner(address=local_cluster(workers, memory_limit).scheduler_address)
