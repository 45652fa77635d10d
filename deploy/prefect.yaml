# scene3d deployments (Prefect 3).
#
#   Local, no work pool / worker needed:      python deploy/serve.py            (serves both, keeps the cron)
#   With a Prefect server and a work pool:    cd <checkout> && prefect deploy --prefect-file deploy/prefect.yaml --all
#                                             prefect worker start --pool scene3d-process
# Entrypoints are relative to the checkout root (the pull step sets the working directory).
# Parameters: see flows/evaluate.py:evaluate_dataset and flows/nightly.py:nightly.
# The workspace is a folder every flow-run process and Dask worker can read and write
# (shared storage), or an fsspec URL (s3://bucket/scene3d) — set SCENE3D_WORKSPACE or the
# `workspace` parameter.

name: scene3d
prefect-version: 3.9.4

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $SCENE3D_CHECKOUT }}"

definitions:
  work_pools:
    process_pool: &process_pool
      name: scene3d-process          # prefect work-pool create scene3d-process --type process
      work_queue_name: default
  schedules:
    nightly_cron: &nightly_cron
      cron: "0 2 * * *"              # every night at 02:00
      timezone: "UTC"
  parameters:
    dataset: &dataset_params
      dataset: synthrooms
      split: test
      model_id: default
      proposals: auto
      limit: null
      workers: null                  # a LocalCluster with one worker per core ...
      scheduler: null                # ... or an existing Dask cluster: "tcp://scheduler-host:8786"
      workspace: null                # null -> $SCENE3D_WORKSPACE

deployments:
  - name: evaluate
    description: Run the pipeline over a dataset split and record metrics (resumable with run_id).
    entrypoint: flows/evaluate.py:evaluate_dataset
    tags: [scene3d, evaluate]
    parameters:
      <<: *dataset_params
      run_id: null                   # a new run; pass an existing id to resume / re-process it
      force: null
      configs: null
    work_pool: *process_pool

  - name: nightly
    description: Every night, evaluate the dataset (one resumable run per date) and build its report.
    entrypoint: flows/nightly.py:nightly
    tags: [scene3d, nightly]
    schedules:
      - *nightly_cron
    parameters:
      <<: *dataset_params
    work_pool: *process_pool
