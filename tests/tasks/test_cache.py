"""The worker's in-memory cache of frames and stage outputs (tasks.cache)."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.cache import WorkerCache, _max_bytes_from_env, stored_form


def test_hits_are_copies_and_misses_load_once():
    c = WorkerCache(1 << 20)
    calls = []

    def load():
        calls.append(1)
        return {"a": np.zeros(10)}

    v1 = c.get("k", load)
    v1["a"][:] = 5  # altering what a stage got must not alter the cache
    v2 = c.get("k", load)
    assert len(calls) == 1 and c.hits == 1 and c.misses == 1
    assert np.all(v2["a"] == 0)
    assert c.get("none", lambda: None) is None and c.get("none", lambda: 1 / 0) is None  # None is a value


def test_bounded_in_bytes_least_recently_used_first():
    c = WorkerCache(3 * 800 + 500)
    for k in "abc":
        c.put(k, np.zeros(100))  # 800 bytes each
    c.get("a", lambda: None)  # a is now the most recent
    c.put("d", np.zeros(100))
    assert len(c) == 3 and c.nbytes <= c.max_bytes
    assert c.get("b", lambda: "reloaded") == "reloaded"  # b was evicted
    c.put("huge", np.zeros(10_000))  # larger than the bound: not kept
    assert c.get("huge", lambda: "miss") == "miss"
    off = WorkerCache(0)
    off.put("x", 1)
    assert len(off) == 0


def test_stored_form_is_what_a_store_read_returns(tmp_path):
    from storage import Workspace

    arrays = {"f": np.arange(6, dtype=np.float32).reshape(2, 3)[:, ::2], "i": np.int16(3)}
    attrs = {"t": (1, 2), "n": np.float64(0.5), "nested": {"k": [np.int64(4)]}}
    st = Workspace(str(tmp_path / "ws")).stage("r", "img", "s")
    st.write(arrays, attrs, key="k", seconds=0.0)
    ra, rattrs = st.read()
    ca, cattrs = stored_form(arrays, attrs)
    assert cattrs == rattrs == {"t": [1, 2], "n": 0.5, "nested": {"k": [4]}}
    assert sorted(ca) == sorted(ra)
    for n in ra:
        assert ca[n].dtype == ra[n].dtype and ca[n].shape == ra[n].shape
        np.testing.assert_array_equal(ca[n], ra[n])
        assert ca[n].flags.c_contiguous


def test_size_from_environment(monkeypatch):
    monkeypatch.setenv("SCENE3D_WORKER_CACHE_MB", "1.5")
    assert _max_bytes_from_env() == int(1.5 * 2**20)
    monkeypatch.setenv("SCENE3D_WORKER_CACHE_MB", "lots")
    with pytest.raises(ValueError, match="SCENE3D_WORKER_CACHE_MB"):
        _max_bytes_from_env()
