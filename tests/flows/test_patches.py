"""flows.patches: every hook into another library's internals is still there upstream, and
the checks fail loudly when one is gone."""

from __future__ import annotations

import pytest

from flows import patches


@pytest.mark.parametrize("name", sorted(patches.HOOKS))
def test_the_upstream_hook_is_there(name):
    assert patches.HOOKS[name]() is None


def test_the_temporary_server_launcher_is_prefects_with_our_command():
    from prefect.server.api.server import SubprocessASGIServer

    cls = patches.temporary_server_class()
    assert issubclass(cls, SubprocessASGIServer)
    assert cls._run_uvicorn_command is not SubprocessASGIServer._run_uvicorn_command
    assert cls._instances is not SubprocessASGIServer._instances  # its own singletons
    assert patches.server_command(8123)[-3:] == ["flows.api_server", "--port", "8123"]


def test_a_missing_launcher_hook_is_reported(monkeypatch):
    from prefect.server.api import server

    monkeypatch.delattr(server.SubprocessASGIServer, "_run_uvicorn_command")
    assert "SubprocessASGIServer._run_uvicorn_command is gone" in patches.missing_hooks()["TemporaryServer"]


def test_a_changed_launcher_signature_is_reported(monkeypatch):
    from prefect.server.api import server

    monkeypatch.setattr(server.SubprocessASGIServer, "_run_uvicorn_command", lambda self, extra: None)
    assert "expected (self)" in patches.missing_hooks()["TemporaryServer"]


def test_a_missing_settings_refresh_is_reported(monkeypatch):
    import prefect.context

    monkeypatch.delattr(prefect.context, "refresh_global_settings_context")
    assert "refresh_global_settings_context is gone" in patches.missing_hooks()["refresh_global_settings_context"]


def test_a_renamed_setting_is_reported(monkeypatch):
    from flows import runtime

    monkeypatch.setattr(runtime, "TEMPORARY_SERVER_ENV", {**runtime.TEMPORARY_SERVER_ENV,
                                                          "PREFECT_SERVER_SERVICES_NO_SUCH_BATCH_SIZE": "1"})
    monkeypatch.setattr(runtime, "WORKER_DASK_CONFIG", {**runtime.WORKER_DASK_CONFIG,
                                                        "distributed.admin.no-such-interval": "1s"})
    missing = patches.missing_hooks()
    assert "PREFECT_SERVER_SERVICES_NO_SUCH_BATCH_SIZE" in missing["prefect server settings"]
    assert "distributed.admin.no-such-interval" in missing["dask worker settings"]


def test_quiet_background_worker_lengthens_the_docket_polls(monkeypatch):
    from datetime import timedelta

    from docket import Docket, Worker
    from prefect.server.api import background_workers

    monkeypatch.setattr(background_workers, "Worker", Worker)
    assert patches.quiet_background_worker() is True
    quiet = background_workers.Worker
    assert issubclass(quiet, Worker) and quiet is not Worker
    w = quiet(Docket(name="probe", url="memory://"))
    assert w.minimum_check_interval == patches.DOCKET_POLL == w.scheduling_resolution
    assert patches.DOCKET_POLL > Worker(Docket(name="probe", url="memory://")).minimum_check_interval
    # explicit arguments still win, and a second call changes nothing
    w2 = quiet(Docket(name="probe", url="memory://"), minimum_check_interval=timedelta(seconds=7))
    assert w2.minimum_check_interval == timedelta(seconds=7)
    assert patches.quiet_background_worker() is True and background_workers.Worker is quiet
    assert patches.HOOKS["QuietWorker"]() is None  # the patched state still passes its check


def test_an_unknown_background_worker_is_left_alone_and_reported(monkeypatch):
    from prefect.server.api import background_workers

    class Other:  # as if a Prefect release built its worker some other way
        pass

    monkeypatch.setattr(background_workers, "Worker", Other)
    assert patches.quiet_background_worker() is False
    assert background_workers.Worker is Other
    assert "not docket.Worker" in patches.missing_hooks()["QuietWorker"]
