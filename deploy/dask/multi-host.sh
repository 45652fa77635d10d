#!/usr/bin/env bash
# Several machines: one Dask scheduler, workers on other hosts; then point scene3d at it.
# Every host needs: the same checkout/venv (pip install . — a regular, non-editable
# install is safest on workers), the same SCENE3D_WORKSPACE (shared folder or s3:// URL),
# and PREFECT_API_URL of the Prefect server (deploy/docker-compose.yml).
set -euo pipefail

SCHED_HOST=${SCHED_HOST:-scheduler-host}
PORT=${PORT:-8786}

case "${1:-}" in
  scheduler)
    # on $SCHED_HOST
    exec dask scheduler --host 0.0.0.0 --port "$PORT" --dashboard-address :8787
    ;;
  worker)
    # on each worker host: one process per core, one thread each, a memory limit.
    # The nanny must not set MALLOC_TRIM_THRESHOLD_ (Dask's default 65536 makes the
    # stages ~1.7x slower: see flows/runtime.py WORKER_ENVIRON); this config drops it.
    # OMP_NUM_THREADS=1 also bounds Open3D's ray casting (scenelib/threads.py). The worker's
    # event loop takes the GIL from the stages less often (flows/runtime.py WORKER_DASK_CONFIG:
    # no 10 ms stack profiler, a 0.5 s health tick instead of 20 ms, quieter monitors).
    # These lines equal flows.runtime.worker_dask_env() (a test checks it).
    export DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON='{"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}'
    export DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False
    export DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=500ms
    export DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL=2s
    export DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__DISK=False
    export DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL=500ms
    NPROC=${NPROC:-$(nproc)}
    exec dask worker "tcp://$SCHED_HOST:$PORT" --nworkers "$NPROC" --nthreads 1 \
      --memory-limit "${MEMORY_LIMIT:-4GiB}" --local-directory "${LOCAL_DIR:-/tmp/dask-scene3d}"
    ;;
  run)
    # anywhere with the checkout: the same command as on one machine, a different address
    exec scene3d evaluate --scheduler "tcp://$SCHED_HOST:$PORT" "${@:2}"
    ;;
  *)
    echo "usage: $0 scheduler | worker | run [scene3d evaluate options]" >&2
    exit 2
    ;;
esac
