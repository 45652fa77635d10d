"""Test tiers: ``pytest -m "not slow"`` for daily work, the whole suite in CI.

A test is ``slow`` when it is marked so, or when it uses a fixture that trains models
on generated scenes, starts a Dask cluster or a Prefect server, or parses the real
frames (the fixtures below); everything else runs on tiny synthetic frames in seconds.
"""

from __future__ import annotations

import pytest

#: Fixtures whose set-up costs tens of seconds or more (training, clusters, real frames).
HEAVY_FIXTURES = frozenset({"synth_base", "synth_ws", "trained", "trained_640", "parsed", "cluster",
                            "models", "model", "populated"})


def pytest_collection_modifyitems(config, items):
    slow = pytest.mark.slow
    for item in items:
        if HEAVY_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(slow)
