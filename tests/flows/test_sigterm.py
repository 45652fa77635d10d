"""``kill PID`` of a scene3d process stops its Dask workers and temporary Prefect server too."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import psutil
import pytest

from helpers import kill_tree

# A process like `scene3d evaluate` between two flow runs: its own temporary Prefect API
# server (no PREFECT_API_URL) and a one-worker LocalCluster, then idle until killed.
_CHILD = r"""
import sys, time
from flows.runtime import ensure_prefect_api, exit_on_sigterm, local_cluster
if sys.argv[1] == "handler":
    exit_on_sigterm()
ensure_prefect_api()
local_cluster(1)
print("ready", flush=True)
time.sleep(600)
"""


def _start(mode: str):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API_")}
    env["PREFECT_LOGGING_LEVEL"] = "WARNING"
    p = subprocess.Popen([sys.executable, "-c", _CHILD, mode], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True)
    line = p.stdout.readline()
    assert line.strip() == "ready", f"child did not start: {line!r}"
    kids = psutil.Process(p.pid).children(recursive=True)
    assert len(kids) >= 2, kids  # the API server and the worker's nanny (and the worker)
    return p, kids


@pytest.mark.timeout(240)
def test_sigterm_stops_the_cluster_and_the_prefect_server():
    p, kids = _start("handler")
    os.kill(p.pid, signal.SIGTERM)
    assert p.wait(timeout=60) == 128 + signal.SIGTERM
    gone, alive = psutil.wait_procs(kids, timeout=30)
    for q in alive:
        kill_tree(q.pid)
    assert not alive, f"left behind: {[q.pid for q in alive]}"


@pytest.mark.timeout(240)
def test_the_temporary_server_gets_the_server_settings():
    """The API server a process starts for itself is flows.api_server, run with
    flows.runtime.TEMPORARY_SERVER_ENV (the task-run recorder writing in batches, no
    automation triggers)."""
    from flows.runtime import SERVER_ENV, TEMPORARY_SERVER_ENV

    p, kids = _start("handler")
    try:
        servers = [q for q in kids if "flows.api_server" in q.cmdline()]
        assert len(servers) == 1, [q.cmdline() for q in kids]
        env = servers[0].environ()
        assert SERVER_ENV.items() <= TEMPORARY_SERVER_ENV.items()
        assert {k: str(env.get(k)).lower() for k in TEMPORARY_SERVER_ENV} == TEMPORARY_SERVER_ENV
    finally:
        os.kill(p.pid, signal.SIGTERM)
        p.wait(timeout=60)
        for q in psutil.wait_procs(kids, timeout=30)[1]:
            kill_tree(q.pid)


@pytest.mark.timeout(240)
def test_without_the_handler_sigterm_leaves_orphans():
    """The check above can fail: the default SIGTERM action skips the exit handlers."""
    p, kids = _start("default")
    os.kill(p.pid, signal.SIGTERM)
    assert p.wait(timeout=60) == -signal.SIGTERM
    gone, alive = psutil.wait_procs(kids, timeout=5)
    for q in alive:
        kill_tree(q.pid)
    assert alive, "expected the temporary server (at least) to outlive a plain SIGTERM"
