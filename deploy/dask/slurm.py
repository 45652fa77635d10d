"""A Dask cluster on SLURM with dask-jobqueue, then a scene3d run on it (example).

    pip install dask-jobqueue
    python deploy/dask/slurm.py --jobs 8 -- --dataset nyu --run-id nyu-full

Each SLURM job runs one Dask worker process with one thread (the stages are
process-parallel); the workspace must be on storage every node sees (or an
s3:// URL), and PREFECT_API_URL must point at a Prefect server the nodes reach.
"""

from __future__ import annotations

import argparse
import shlex

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=4, help="SLURM jobs (one worker each)")
    ap.add_argument("--queue", default="normal")
    ap.add_argument("--memory", default="8GiB")
    ap.add_argument("--walltime", default="04:00:00")
    ap.add_argument("rest", nargs=argparse.REMAINDER, help="options of `scene3d evaluate` after --")
    args = ap.parse_args()

    from dask_jobqueue import SLURMCluster  # optional dependency, not installed by default

    from flows.cli import main

    from flows.runtime import worker_dask_env

    # the nannies on the nodes must spawn workers without Dask's MALLOC_TRIM_THRESHOLD_ (it made
    # every stage ~1.7x slower) and with the quiet event loop of flows/runtime.py WORKER_DASK_CONFIG
    prologue = [f"export {k}={shlex.quote(v)}" for k, v in worker_dask_env().items()]
    cluster = SLURMCluster(queue=args.queue, cores=1, processes=1, memory=args.memory,
                           walltime=args.walltime, job_extra_directives=["--cpus-per-task=1"],
                           job_script_prologue=prologue)
    cluster.scale(jobs=args.jobs)
    try:
        rest = [a for a in args.rest if a != "--"]
        raise SystemExit(main(["evaluate", "--scheduler", cluster.scheduler_address, *rest]))
    finally:
        cluster.close()
