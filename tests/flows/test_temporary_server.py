"""The temporary Prefect API server a run starts for itself (flows.api_server)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


# `scene3d evaluate` without PREFECT_API_URL: Prefect imported first (as every flow module
# does), then the run's server, a one-worker LocalCluster and a flow with one task on it.
_CHILD = r"""
import json, sys
import psutil
from prefect import flow, task
from prefect.cache_policies import NO_CACHE


@task(cache_policy=NO_CACHE)
def where():
    from prefect.settings import get_current_settings
    return str(get_current_settings().api.url)


@flow
def probe():
    return where.submit().result()


if __name__ == "__main__":
    from prefect.client.orchestration import get_client
    from prefect_dask import DaskTaskRunner
    from flows.runtime import close_local_cluster, ensure_prefect_api, local_cluster
    url = ensure_prefect_api()
    cluster = local_cluster(1)
    seen = probe.with_options(task_runner=DaskTaskRunner(address=cluster.scheduler_address))()
    servers = [" ".join(p.cmdline()) for p in psutil.Process().children(recursive=True)
               if "uvicorn" in p.cmdline() or "flows.api_server" in p.cmdline()]
    import time
    with get_client(sync_client=True) as client:
        for _ in range(60):  # the task-run recorder writes in batches, every 5 s at most
            names = sorted(t.name for t in client.read_task_runs())
            if names:
                break
            time.sleep(0.5)
        api = str(client.api_url)
    close_local_cluster()
    print(json.dumps({"url": url, "seen_by_task": seen, "client": api, "servers": servers,
                      "task_runs": names}), flush=True)
"""


@pytest.mark.timeout(300)
def test_the_flow_and_its_workers_use_the_one_server_the_run_started(tmp_path):
    """Prefect reads its settings at import, before the run's server exists: the flow engine
    and every worker must still talk to that server, not start temporary servers of their own
    (each worker did: its task runs were recorded on its own server)."""
    script = tmp_path / "probe.py"
    script.write_text(_CHILD)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API_")}
    env["PREFECT_LOGGING_LEVEL"] = "WARNING"
    p = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True,
                       timeout=280)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert len(out["servers"]) == 1 and "flows.api_server" in out["servers"][0], out["servers"]
    assert out["seen_by_task"] == out["url"]
    assert out["client"].rstrip("/") == out["url"].rstrip("/")
    assert any(n.startswith("where") for n in out["task_runs"]), out["task_runs"]


def test_the_server_module_refuses_a_missing_port():
    p = subprocess.run([sys.executable, "-m", "flows.api_server"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and "--port" in p.stderr
