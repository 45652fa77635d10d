"""The native thread budget of this process, for libraries with their own thread pools.

BLAS and OpenMP read ``OMP_NUM_THREADS`` (and friends) themselves. Open3D's
ray casting does not: it runs on oneTBB, which by default starts one thread per
core in *every* process. A Dask worker is given one thread (``threads_per_worker=1``
and ``OMP_NUM_THREADS=1``, :data:`flows.runtime.WORKER_ENVIRON`), so with two
workers on two cores each worker's TBB pool ran a second thread on the other
worker's core: four busy threads on two cores, and two processes gained only
1.6× over one (README, Speed). :func:`native_threads` makes ``OMP_NUM_THREADS``
the one knob for all of them.
"""

from __future__ import annotations

import os

__all__ = ["native_threads", "raycasting_scene"]


def native_threads() -> int:
    """Threads a native library may use here: ``OMP_NUM_THREADS`` when it is a
    positive integer, else 0 (the library's default, every core).

    Read on each call (a dictionary lookup), so a process that changes its
    environment before work starts is honoured.
    """
    raw = os.environ.get("OMP_NUM_THREADS", "").strip()
    try:
        n = int(raw.split(",")[0])  # OpenMP allows a per-level list, "4,2"
    except ValueError:
        return 0
    return n if n > 0 else 0


def raycasting_scene():
    """A new Open3D ``RaycastingScene`` that builds with :func:`native_threads` threads.

    Cast with ``scene.cast_rays(rays, nthreads=native_threads())`` (and the same
    for ``compute_occupancy``): the build and each query take their own count.
    """
    import open3d as o3d

    return o3d.t.geometry.RaycastingScene(nthreads=native_threads())
