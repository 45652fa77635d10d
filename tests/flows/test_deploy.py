"""A deployment of ``deploy/prefect.yaml`` served locally and triggered once runs to completion."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from helpers import FAST, kill_tree, synth_workspace

from storage import Workspace

ROOT = Path(__file__).resolve().parents[2]


def test_prefect_yaml_declares_evaluate_and_nightly():
    spec = yaml.safe_load((ROOT / "deploy" / "prefect.yaml").read_text())
    deps = {d["name"]: d for d in spec["deployments"]}
    assert deps["evaluate"]["entrypoint"] == "flows/evaluate.py:evaluate_dataset"
    assert deps["nightly"]["entrypoint"] == "flows/nightly.py:nightly"
    assert deps["nightly"]["schedules"][0]["cron"] == "0 2 * * *"
    assert deps["nightly"]["work_pool"]["name"] == "scene3d-process"
    # the parameters are those the flows take
    import inspect

    from flows.evaluate import evaluate_dataset
    from flows.nightly import nightly

    for name, fl in (("evaluate", evaluate_dataset), ("nightly", nightly)):
        assert set(deps[name]["parameters"]) <= set(inspect.signature(fl.fn).parameters)


def test_multi_host_workers_get_the_local_workers_settings():
    """deploy/dask/multi-host.sh exports what flows.runtime gives local workers, and Dask reads
    those variables back into the same configuration."""
    import re

    import dask

    from flows.runtime import WORKER_DASK_CONFIG, WORKER_ENVIRON, worker_dask_env

    script = (ROOT / "deploy" / "dask" / "multi-host.sh").read_text()
    exported = {k: v.strip("'") for k, v in re.findall(r"^\s*export (DASK_\w+)=(.*)$", script, re.M)}
    assert exported == worker_dask_env()
    cfg = dask.config.collect_env(exported)
    with dask.config.set(cfg):
        assert dask.config.get("distributed.nanny.pre-spawn-environ") == WORKER_ENVIRON
        for key, value in WORKER_DASK_CONFIG.items():
            assert dask.config.get(key) == value, key


def test_compose_server_gets_the_server_settings():
    """The real server of deploy/docker-compose.yml runs with what the temporary one gets."""
    from flows.runtime import SERVER_ENV

    compose = yaml.safe_load((ROOT / "deploy" / "docker-compose.yml").read_text())
    env = compose["services"]["prefect-server"]["environment"]
    assert {k: env.get(k) for k in SERVER_ENV} == SERVER_ENV


@pytest.mark.slow
def test_served_deployment_triggered_once_completes(tmp_path):
    from prefect.deployments import run_deployment

    from flows.runtime import ensure_prefect_api

    ws = Workspace(str(tmp_path / "ws"))
    synth_workspace(ws, 6)
    test_ids = ws.dataset("synthrooms").image_ids("test")
    assert test_ids
    env = dict(os.environ, PREFECT_API_URL=ensure_prefect_api(), SCENE3D_WORKSPACE=ws.url,
               SCENE3D_WORKERS="1")
    log = open(tmp_path / "serve.log", "wb")
    served = subprocess.Popen([sys.executable, str(ROOT / "deploy" / "serve.py"), "--only", "evaluate",
                               "--no-schedules"], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(tmp_path))
    try:
        from prefect.client.orchestration import get_client

        # wait until the deployment is registered
        t0 = time.time()
        while True:
            with get_client(sync_client=True) as c:
                try:
                    c.read_deployment_by_name("evaluate/evaluate")
                    break
                except Exception:  # noqa: BLE001 - not there yet
                    pass
            assert time.time() - t0 < 120 and served.poll() is None, (tmp_path / "serve.log").read_text()[-3000:]
            time.sleep(0.5)
        run = run_deployment("evaluate/evaluate", parameters={"limit": 1, "run_id": "deployed", "configs": FAST}, timeout=300)
        assert run.state is not None and run.state.is_completed(), (run.state, (tmp_path / "serve.log").read_text()[-3000:])
    finally:
        kill_tree(served.pid)
        log.close()
    runs = {r["run_id"]: r for r in ws.read_runs().to_pylist()}
    assert runs["deployed"]["n_ok"] == 1, (runs["deployed"], ws.read_errors("deployed").to_pylist())
    assert ws.stage("deployed", test_ids[0], "scoring").marker()["status"] == "ok"
