"""Test tiers: ``pytest -m "not slow"`` for daily work, the whole suite in CI.

A test is ``slow`` when it is marked so, when it uses a fixture that trains models on
generated scenes, starts a Dask cluster or parses the real frames (:data:`HEAVY_FIXTURES`),
or when it runs the orchestration for real (flows with a Prefect server, signals,
subprocesses: :data:`SLOW_FILES`) or generates dozens of full-size scenes
(:data:`SLOW_TESTS`). The rest runs on tiny synthetic frames: the algorithms, storage,
metrics, the stage machinery and the command line's input checks.
"""

from __future__ import annotations

from pathlib import Path

import pytest

#: Fixtures whose set-up costs tens of seconds or more (training, clusters, real frames).
HEAVY_FIXTURES = frozenset({"synth_base", "synth_ws", "trained", "trained_640", "parsed", "cluster",
                            "models", "model", "populated"})


#: Test files that run the orchestration (Prefect server, Dask, subprocesses, signals).
SLOW_FILES = frozenset({"flows/test_cli.py", "flows/test_deploy.py", "flows/test_distributed.py",
                        "flows/test_machinery.py", "flows/test_order.py", "flows/test_other_flows.py",
                        "flows/test_pipeline.py", "flows/test_resume.py", "flows/test_sigterm.py",
                        "flows/test_temporary_server.py", "tasks/test_object_stages.py"})
#: Single tests over tens of full-size scenes or a whole training run.
SLOW_TESTS = frozenset({"test_variety_over_40_scenes", "test_difficulty_knob_orders_occlusion",
                        "test_camera_pose_ranges", "test_noisy_gravity_is_one_to_three_degrees_off",
                        "test_small_objects_rest_on_surfaces", "test_cli_synth_writes_dataset",
                        "test_scene3d_train_stores_models", "test_one_thread_budget_starts_no_ray_casting_pool"})


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    root = Path(__file__).resolve().parent
    for item in items:
        try:
            rel = Path(str(item.fspath)).resolve().relative_to(root).as_posix()
        except ValueError:
            rel = ""
        heavy = bool(HEAVY_FIXTURES & set(getattr(item, "fixturenames", ())))
        if heavy or rel in SLOW_FILES or getattr(item, "originalname", item.name) in SLOW_TESTS:
            item.add_marker(slow)
