"""The native thread budget: OMP_NUM_THREADS also bounds Open3D's (TBB) ray casting."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from scenelib.threads import native_threads


@pytest.mark.parametrize("value, expected", [(None, 0), ("1", 1), ("3", 3), ("4,2", 4), ("0", 0),
                                             ("-2", 0), ("many", 0), ("", 0)])
def test_native_threads_reads_omp_num_threads(monkeypatch, value, expected):
    if value is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", value)
    assert native_threads() == expected


# Casts rays through every scenelib wrapper of Open3D's RaycastingScene and reports how many OS
# threads the process gained: TBB starts its worker pool on the first parallel call.
_CHILD = r"""
import json, os
import numpy as np
from scenelib.camera import Camera
from scenelib.fitting import ObjectCaster
from scenelib.render import MeshSet
from scenelib.synth.mesh import box

def threads():
    return len(os.listdir("/proc/self/task"))

v, f = box((-0.5, -0.5, 2.0), (0.5, 0.5, 3.0))  # (vertices, faces)
cam = Camera(320, 240, 300.0, 300.0, 159.5, 119.5)
before = threads()
for _ in range(3):
    d = ObjectCaster(v, f).cast(np.eye(4), cam)
    d2, _m = MeshSet([(v, f)]).cast(cam)
print(json.dumps({"gained": threads() - before, "hit": int((d > 0).sum()), "hit2": int((d2 > 0).sum())}))
"""


def _gained_threads(omp: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    if omp is not None:
        env["OMP_NUM_THREADS"] = omp
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, check=True, capture_output=True,
                         text=True, timeout=120).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(not os.path.isdir("/proc/self/task") or (os.cpu_count() or 1) < 2,
                    reason="needs Linux /proc and at least two cores (TBB starts no pool on one)")
def test_one_thread_budget_starts_no_ray_casting_pool():
    one = _gained_threads("1")
    assert one["hit"] > 1000 and one["hit2"] == one["hit"], one
    assert one["gained"] == 0, f"ray casting started {one['gained']} threads under OMP_NUM_THREADS=1"
    # the check can fail: by default Open3D's TBB pool adds threads
    default = _gained_threads(None)
    assert default["hit"] == one["hit"]
    assert default["gained"] >= 1, default
