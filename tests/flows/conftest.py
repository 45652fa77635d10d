"""Flow tests: ONE Prefect test harness for the session, one 2-worker LocalCluster.

Prefect settings are set before Prefect is imported: quiet, offline, a temp
PREFECT_HOME and a long server start timeout.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

_HOME = tempfile.mkdtemp(prefix="scene3d-prefect-home-")
os.environ["PREFECT_HOME"] = _HOME
os.environ["DO_NOT_TRACK"] = "1"
os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
os.environ["PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"] = "120"
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
os.environ.pop("PREFECT_API_URL", None)
from flows.runtime import TEMPORARY_SERVER_ENV  # noqa: E402 - the harness's server: as the product's

os.environ.update(TEMPORARY_SERVER_ENV)
HERE = Path(__file__).resolve().parent
# Dask workers started by the tests import the toy stages from here
os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import pytest  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def prefect_harness():
    from prefect.testing.utilities import prefect_test_harness

    from flows.runtime import close_local_cluster

    with prefect_test_harness(server_startup_timeout=120):
        yield
        close_local_cluster()


@pytest.fixture(scope="session")
def synth_base(tmp_path_factory):
    """8 SynthRooms scenes at 160×120 (about half test) and models trained on the train half."""
    from helpers import synth_workspace

    from storage import Workspace

    ws = Workspace(str(tmp_path_factory.mktemp("synth") / "ws"))
    synth_workspace(ws, 8)
    return ws


@pytest.fixture()
def synth_ws(synth_base, tmp_path):
    """A private copy of the SynthRooms workspace (tests may damage it)."""
    import shutil

    from storage import Workspace

    dst = tmp_path / "synth-ws"
    shutil.copytree(synth_base.url, dst)
    return Workspace(str(dst))
