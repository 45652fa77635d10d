"""Run the evaluate flow with the toy stages in a process of its own (killed by the tests).

    python drive_run.py WORKSPACE RUN_ID WORKERS SLEEP
"""

import sys

if __name__ == "__main__":
    import toy_stages

    from flows.evaluate import evaluate_dataset
    from flows.runtime import exit_on_sigterm

    exit_on_sigterm()  # as the scene3d command does: SIGTERM -> SystemExit, the attempt recorded

    ws, run_id, workers, sleep = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    res = evaluate_dataset(dataset="toy", workspace=ws, run_id=run_id, stages=toy_stages.NAMES,
                           workers=workers, configs={"toy_post": {"sleep": sleep}})
    print("DONE", res["stages_computed"], res["stages_reused"], flush=True)
