# One machine: what `scene3d evaluate` builds by default (flows/runtime.py:local_cluster).
# Use it as is (nothing to start), or tune with SCENE3D_WORKERS / SCENE3D_WORKER_MEMORY.
#
#   distributed.LocalCluster(n_workers=<cores>, threads_per_worker=1, processes=True,
#                            memory_limit=<0.8 * RAM / n_workers>, host="127.0.0.1",
#                            dashboard_address=None)
#
# One thread per worker: the stages are numpy/Open3D heavy and hold the GIL in places;
# processes give real parallelism and a per-worker memory limit. Workers are spawned
# with OMP/MKL/OpenBLAS at one thread and WITHOUT Dask's MALLOC_TRIM_THRESHOLD_=65536
# (distributed.nanny.pre-spawn-environ; it made every stage ~1.7x slower in a worker), and
# with an event loop that takes the GIL from the stages less often (flows/runtime.py
# WORKER_DASK_CONFIG): no 10 ms stack profiler, the health tick every 0.5 s instead of 20 ms
# (it woke the worker 50 times a second: stages ran 4.5 % slower in a worker, 0.9 % without),
# system / memory monitors every 2 s / 0.5 s. OMP_NUM_THREADS=1 also bounds Open3D's ray
# casting (scenelib/threads.py), whose TBB pool otherwise runs a second thread in every worker.
cluster:
  class: distributed.LocalCluster
  n_workers: null            # null = one per core (SCENE3D_WORKERS overrides)
  threads_per_worker: 1
  processes: true
  memory_limit: null         # null = 0.8 * RAM / n_workers (SCENE3D_WORKER_MEMORY="4GiB" overrides)
  host: 127.0.0.1
