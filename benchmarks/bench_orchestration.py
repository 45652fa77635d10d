"""Cost and speed-up of the orchestration (the orchestrated dataset service).

On the same N SynthRooms test images (default 20, 640×480, the paper's stage configs):

* the plain sequential loop over the registered scenelib stages (in memory,
  no storage, no Prefect, no Dask) in child processes, each warmed up on one
  image first: with one BLAS/OpenMP/ray-casting thread — what each Dask worker
  gets (``threads_per_worker=1``; the nanny sets ``OMP_NUM_THREADS=1`` etc.) —
  and with each library's default;
* the orchestrated ``evaluate`` flow on a LocalCluster with 1 and with 2
  workers (Zarr outputs + markers, Parquet rows, Prefect task runs);
* paired (``--pairs``): the single-thread plain loop and the 1-worker flow at the
  same time, each confined to one core (the flow with its own Prefect server,
  scheduler and worker), the cores swapped each time — both sides see the same
  spell of a shared machine, so their ratio is the steadiest figure here;
* alternating (``--blocks``, 0 to skip): the single-thread plain loop and the
  1-worker flow take turns over blocks of the images (the flow resuming one
  run), then the loop with each library's default threads;
* rounds (``--rounds``): two single-thread plain loops at once on alternate halves
  of the images — the most two cores give two independent processes on this
  machine — then the 2-worker flow in a process of its own (its own server and
  cluster; nothing else runs meanwhile): both cores busy on both sides;
* a re-run of the finished 2-worker run of the last round (every marker valid);
* peak RSS per worker process.

Figures: per-image orchestration overhead, ``(T_1worker − T_plain_1thread) / N``
and as a fraction of the single-thread stage time (the same CPU budget on both
sides); with 2 workers, the flow's core-seconds ``2 T_2workers`` (its idle tail
included) against the two plain loops' sum; speed-up of 2 workers over 1 and over the default-thread loop; re-run
time as a fraction of the original. Targets: overhead < 5 %, speed-up ≥ 1.8×
on 2 cores, re-run < 5 %.

    python benchmarks/bench_orchestration.py [--images 20] [--size 640] [--fast]
        [--granularity image|stage] [--workspace WS] [--pairs 2] [--blocks 4] [--rounds 2]

``--fast`` uses the tests' fast config (fewer proposals / exemplars / poses;
about 5 s of stages per image instead of 23 s). The Prefect API server and the
cluster are started before timing (their start-up is reported separately).
Writes ``timing`` rows to the workspace.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

FAST = {"regions": {"num_proposals": 6}, "retrieval": {"k": 3},
        "fitting": {"keep": 1, "scales": [0.9, 1.1], "rotations_deg": [0.0, 90.0]}}


def make_workspace(url: str, n_test: int, size: int) -> None:
    """SynthRooms scenes until ``n_test`` test images exist, and models trained on the train split."""
    from scenelib.synth import SynthConfig, generate_scene, image_id_of
    from scenelib.training import train_models
    from scenelib.training_objects import ObjectTrainConfig, train_object_models
    from storage import Workspace

    ws = Workspace(url)
    ds = ws.dataset("synthrooms", create=True)
    cfg = SynthConfig(width=size, height=size * 3 // 4)
    i = 0
    while len(ds.image_ids("test")) < n_test:
        s = generate_scene(0, i, cfg)
        ds.write_image(image_id_of(i), s.frame, split=s.split, gt=s.gt, extra=s.extra(), attrs=s.attrs)
        i += 1
    train = [(ds.read_frame(j), ds.read_gt(j)) for j in ds.image_ids("train")]
    for name, (a, m) in train_models(train).to_parts().items():
        ws.save_model("default", name, a, m)
    for name, (a, m) in train_object_models(train, ObjectTrainConfig()).to_parts().items():
        ws.save_model("default", name, a, m)


def plain_loop(url: str, ids: list[str], configs: dict, model_id: str = "default",
               warmup: bool = False, before=None) -> tuple[float, dict]:
    """The stages called one after another per image, results kept in memory.

    ``warmup`` runs the first image once, untimed, before the timed loop (first calls pay
    for lazy imports and caches; the flow's workers are warmed the same way). ``before``,
    if given, is called just before the timed loop starts.
    """
    from service.runs import build_spec
    from storage import Workspace
    from tasks.frame import run_frame, stage_models

    ws = Workspace(url)
    ds = ws.dataset("synthrooms")
    spec = build_spec(workspace=url, dataset="synthrooms", run_id="plain", configs=configs, model_id=model_id)
    for s in spec.stages:  # loading models is per worker in the flow too: not timed
        stage_models(s, ws, model_id)

    def run(image_id, per_stage):
        res = run_frame(ds.read_frame(image_id), spec.stages, spec.configs, workspace=ws, model_id=model_id,
                        seed=0, gt=ds.read_gt(image_id))
        for name, sec in res.seconds.items():
            per_stage[name] += sec

    if warmup and ids:
        run(ids[0], defaultdict(float))
    if before is not None:
        before()
    per_stage = defaultdict(float)
    t0 = time.perf_counter()
    for image_id in ids:
        run(image_id, per_stage)
    return time.perf_counter() - t0, dict(per_stage)


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
               "NUMEXPR_NUM_THREADS")


def plain_loop_child(url: str, ids: list[str], configs: dict, threads: int | None,
                     warmup: bool = False) -> tuple[float, dict]:
    """:func:`plain_loop` in a fresh process, with ``threads`` BLAS/OpenMP/ray-casting threads
    (None: each library's default)."""
    env = dict(os.environ)
    for v in THREAD_VARS:
        env.pop(v, None)
        if threads is not None:
            env[v] = str(threads)
    arg = json.dumps({"url": url, "ids": ids, "configs": configs, "warmup": warmup})
    out = subprocess.run([sys.executable, __file__, "--plain-child", arg], env=env, check=True,
                         stdout=subprocess.PIPE, text=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    return res["seconds"], res["per_stage"]


def plain_two_processes(url: str, ids: list[str], configs: dict) -> tuple[float, list[float]]:
    """Two single-thread plain loops at once, on alternate halves of ``ids``: what two
    cores give two independent processes here (no orchestration at all)."""
    env = dict(os.environ)
    for v in THREAD_VARS:
        env[v] = "1"
    procs = [subprocess.Popen([sys.executable, __file__, "--plain-child",
                               json.dumps({"url": url, "ids": half, "configs": configs, "warmup": True})],
                              env=env, stdout=subprocess.PIPE, text=True) for half in (ids[0::2], ids[1::2])]
    each = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode:
            raise RuntimeError(f"plain loop child failed with exit code {p.returncode}")
        each.append(json.loads(out.strip().splitlines()[-1])["seconds"])
    # each child times its own loop (not its start-up and model loading), as plain_loop_child does
    return max(each), each


def _wait_for_go() -> None:
    """Child side of the start barrier of :func:`paired_plain_and_flow`."""
    print("ready", flush=True)
    sys.stdin.readline()


def _pin(cpu: int):
    return lambda: os.sched_setaffinity(0, {cpu})


def paired_plain_and_flow(url: str, ids: list[str], configs: dict, granularity: str, run_id: str,
                          plain_cpu: int, flow_cpu: int) -> tuple[float, float, float]:
    """The single-thread plain loop and the 1-worker flow over the same images *at the same
    time*, each confined to its own core.

    Identical runs on this shared VM differ by 5-15 % over minutes; running both sides at
    once exposes them to the same spell, so their ratio is steadier than that of runs taken
    one after the other. The flow's side is confined whole to one core: its own Prefect API
    server, the flow process, the scheduler and the worker (children inherit the affinity),
    so everything orchestration costs competes with the stages for that core — an upper
    bound. Both sides warm up on one image first and start their timed part together.

    Returns
    -------
    (plain seconds, flow seconds, stage seconds inside the flow's worker)
    """
    env = dict(os.environ)
    for v in THREAD_VARS:
        env[v] = "1"
    flow_env = {k: v for k, v in env.items() if k != "PREFECT_API_URL"}  # its own server, on its core
    procs = [
        subprocess.Popen([sys.executable, __file__, "--plain-child",
                          json.dumps({"url": url, "ids": ids, "configs": configs, "warmup": True, "barrier": True})],
                         env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         preexec_fn=_pin(plain_cpu)),
        subprocess.Popen([sys.executable, __file__, "--flow-child",
                          json.dumps({"url": url, "n": len(ids), "configs": configs, "granularity": granularity,
                                      "run_id": run_id})],
                         env=flow_env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                         preexec_fn=_pin(flow_cpu)),
    ]
    try:
        for p in procs:
            for line in p.stdout:
                if line.strip() == "ready":
                    break
            else:
                raise RuntimeError(f"paired child {p.args[2]} ended before it was ready (exit {p.wait()})")
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        res = []
        for p in procs:
            out, _ = p.communicate()
            if p.returncode:
                raise RuntimeError(f"paired child {p.args[2]} failed with exit code {p.returncode}")
            res.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait()
    return res[0]["seconds"], res[1]["seconds"], res[1]["stage_seconds"]


def _flow_child(a: dict) -> dict:
    """A flow run in a process of its own: its own Prefect API server and LocalCluster of
    ``workers`` (default 1) workers, a warm-up run, then the timed run (after the start
    barrier if ``barrier``), then (``rerun``) the same run again with every marker valid."""
    from flows.runtime import close_local_cluster, ensure_prefect_api, local_cluster

    w = int(a.get("workers", 1))
    t = time.perf_counter()
    ensure_prefect_api()
    t_api = time.perf_counter() - t
    t = time.perf_counter()
    local_cluster(w)
    t_cluster = time.perf_counter() - t
    try:
        flow_run(a["url"], f"{a['run_id']}-warmup", w, w, a["configs"], a["granularity"])
        if a.get("barrier", True):
            _wait_for_go()
        t, r = flow_run(a["url"], a["run_id"], a["n"], w, a["configs"], a["granularity"])
        tr, rr = (flow_run(a["url"], a["run_id"], a["n"], w, a["configs"], a["granularity"])
                  if a.get("rerun") else (None, None))
    finally:
        close_local_cluster()
    computed = [o for o in r["outcomes"] if o["computed"]]
    if len(computed) != a["n"] * len(r["stages"]):
        raise RuntimeError(f"flow child computed {len(computed)} stages, expected {a['n'] * len(r['stages'])}")
    if rr is not None and rr["stages_computed"] != 0:
        raise RuntimeError(f"re-run of a finished run computed {rr['stages_computed']} stages")
    return {"seconds": t, "stage_seconds": sum(o["seconds"] for o in computed), "rerun_seconds": tr,
            "busy": {str(k): v for k, v in busy_per_worker(r).items()},
            "peaks": {str(k): v for k, v in peak_per_worker(r).items()},
            "api_start_s": t_api, "cluster_start_s": t_cluster}


def flow_in_child(url: str, n: int, workers: int, configs: dict, granularity: str, run_id: str,
                  rerun: bool = False) -> dict:
    """:func:`_flow_child` without a barrier or pinning (what ``scene3d evaluate`` does)."""
    env = {k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"}
    arg = json.dumps({"url": url, "n": n, "configs": configs, "granularity": granularity, "run_id": run_id,
                      "workers": workers, "barrier": False, "rerun": rerun})
    out = subprocess.run([sys.executable, __file__, "--flow-child", arg], env=env, check=True,
                         stdout=subprocess.PIPE, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def flow_run(url: str, run_id: str, n: int, workers: int, configs: dict,
             granularity: str = "image") -> tuple[float, dict]:
    from flows.evaluate import evaluate_dataset

    t0 = time.perf_counter()
    res = evaluate_dataset(dataset="synthrooms", workspace=url, run_id=run_id, limit=n, workers=workers,
                           configs=configs, granularity=granularity)
    return time.perf_counter() - t0, res


def peak_per_worker(res: dict) -> dict[int, float]:
    out: dict[int, float] = {}
    for o in res["outcomes"]:
        if not o["computed"]:
            continue
        out[o["pid"]] = max(out.get(o["pid"], 0.0), o["peak_rss_mb"])
    return out


def busy_per_worker(res: dict) -> dict[int, float]:
    """Stage seconds computed by each worker process of a run."""
    out: dict[int, float] = defaultdict(float)
    for o in res["outcomes"]:
        if o["computed"]:
            out[o["pid"]] += o["seconds"]
    return dict(out)


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--plain-child":
        a = json.loads(sys.argv[2])
        t, per = plain_loop(a["url"], a["ids"], a["configs"], warmup=a.get("warmup", False),
                            before=_wait_for_go if a.get("barrier") else None)
        print(json.dumps({"seconds": t, "per_stage": per}))
        return
    if len(sys.argv) == 3 and sys.argv[1] == "--flow-child":
        os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
        print(json.dumps(_flow_child(json.loads(sys.argv[2]))))
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--size", type=int, default=640, help="image width (4:3)")
    ap.add_argument("--fast", action="store_true", help="the tests' fast stage configs")
    ap.add_argument("--granularity", default="image", choices=["image", "stage"],
                    help="one Dask task per image (default) or per (image, stage)")
    ap.add_argument("--workspace", default=None, help="default: a new temporary folder")
    ap.add_argument("--blocks", type=int, default=4,
                    help="alternate the plain loop and the 1-worker flow over this many blocks of images")
    ap.add_argument("--rounds", type=int, default=2,
                    help="times to run two plain loops at once and then the 2-worker flow")
    ap.add_argument("--pairs", type=int, default=2,
                    help="times to run the plain loop and the 1-worker flow at once, on one core each "
                         "(the cores swap every time); 0: skip")
    args = ap.parse_args()
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

    from common import machine, run_id as bench_run_id, write_timing

    from flows.runtime import close_local_cluster, ensure_prefect_api, local_cluster

    url = args.workspace or tempfile.mkdtemp(prefix="bench-orch-")
    configs = FAST if args.fast else {}
    t = time.perf_counter()
    make_workspace(url, args.images, args.size)
    print(f"workspace {url}: {args.images} test images at {args.size}x{args.size * 3 // 4} "
          f"(set-up {time.perf_counter() - t:.0f} s); configs: {'fast' if args.fast else 'paper'}; "
          f"granularity {args.granularity}", flush=True)
    from storage import Workspace

    ids = Workspace(url).dataset("synthrooms").image_ids("test")[: args.images]
    n = len(ids)
    tag = time.strftime("%Y%m%d-%H%M%S")  # fresh run ids: nothing reused from an earlier benchmark
    g = args.granularity

    # Paired: both sides at once, one core each, before anything else is started here.
    cpus = sorted(os.sched_getaffinity(0))[:2]
    paired = []
    for k in range(args.pairs if len(cpus) == 2 else 0):
        pc, fc = (cpus[0], cpus[1]) if k % 2 == 0 else (cpus[1], cpus[0])
        t_p, t_f, st_f = paired_plain_and_flow(url, ids, configs, g, f"pair{k}-{tag}", pc, fc)
        paired.append((t_p, t_f, st_f))
        print(f"pair {k + 1}/{args.pairs} (plain on cpu {pc}, flow on cpu {fc}): plain loop 1 thread {t_p:.1f} s, "
              f"flow 1 worker {t_f:.1f} s ({100 * (t_f / t_p - 1):+.1f} %; stages in the worker "
              f"{st_f:.1f} s, orchestration proper {100 * (t_f / st_f - 1):+.1f} %)", flush=True)

    rows: list[tuple[str, str, float]] = []
    t_plain = None  # the default-thread plain loop: measured with the alternating blocks only
    api, t_api, t_c1 = None, None, None
    if args.blocks > 0:
        t = time.perf_counter()
        api = ensure_prefect_api()
        t_api = time.perf_counter() - t
        t = time.perf_counter()
        local_cluster(1)
        t_c1 = time.perf_counter() - t
        flow_run(url, f"warmup-{tag}", 1, 1, configs, g)  # first flow run: imports, model loading on the worker

        # The plain loop and the 1-worker flow alternate over --blocks consecutive blocks of the
        # images: identical runs on this shared VM differ by 5-12 % over minutes, and alternating
        # every block keeps a slow spell from landing on one side only. The flow resumes one run
        # (limit = images so far: earlier blocks are valid and skipped), so its total also pays
        # one flow start-up and the marker checks per block: an upper bound on a single run.
        bounds = [round(k * n / args.blocks) for k in range(args.blocks + 1)]
        t_plain1 = t1 = 0.0
        per_stage: dict[str, float] = defaultdict(float)
        outcomes: list[dict] = []
        for k in range(args.blocks):
            block = ids[bounds[k]:bounds[k + 1]]
            t_p, per = plain_loop_child(url, block, configs, threads=1, warmup=True)
            t_f, r = flow_run(url, f"w1-{tag}", bounds[k + 1], 1, configs, g)
            t_plain1, t1 = t_plain1 + t_p, t1 + t_f
            for st, v in per.items():
                per_stage[st] += v
            outcomes += [o for o in r["outcomes"] if o["computed"]]
            print(f"block {k + 1}/{args.blocks} ({len(block)} images): plain loop 1 thread {t_p:.1f} s, "
                  f"flow 1 worker {t_f:.1f} s", flush=True)
        close_local_cluster()
        r1 = dict(r, outcomes=outcomes, stages_computed=len(outcomes))
        assert r1["stages_computed"] == n * len(r1["stages"])
        flow_stage_s = sum(o["seconds"] for o in r1["outcomes"])
        t_plain, per_stage_default = plain_loop_child(url, ids, configs, threads=None, warmup=True)
        print(f"stages: {', '.join(r1['stages'])}")
        in_worker = defaultdict(float)
        for o in r1["outcomes"]:
            in_worker[o["stage"]] += o["seconds"]
        for st, v in per_stage.items():
            print(f"  plain {st:15s} {v / n:8.3f} s/image (1 thread)  {per_stage_default[st] / n:8.3f} (default)"
                  f"  {in_worker[st] / n:8.3f} (1 worker, with its input/output conversion)")
        rows += [("plain_loop_s", "s", t_plain), ("plain_stage_1thread_s", "s", sum(per_stage.values()))]
    elif paired:  # the 1-worker figures are the pairs' means
        t_plain1, t1, flow_stage_s = (sum(x[i] for x in paired) / len(paired) for i in range(3))
    else:
        raise SystemExit("nothing measures the 1-worker flow: give --blocks or --pairs")

    # Both cores busy on both sides: two single-thread plain loops at once on halves of the
    # images, then the 2-worker flow (a process of its own: server, cluster), --rounds times.
    # Nothing else runs meanwhile. The 2-worker overhead compares core-seconds: twice the
    # flow's wall time (its idle tail included) against the two plain loops' sum.
    two: list[tuple[float, list[float], float]] = []
    res2: dict = {}
    for k in range(args.rounds):
        t_pair_k, each_k = plain_two_processes(url, ids, configs)
        res2 = flow_in_child(url, n, 2, configs, g, f"w2-{tag}-{k}", rerun=(k == args.rounds - 1))
        two.append((t_pair_k, each_k, res2["seconds"]))
        print(f"round {k + 1}/{args.rounds}: two plain loops at once {t_pair_k:.1f} s (each "
              f"{', '.join(f'{e:.1f}' for e in each_k)} s); flow 2 workers {res2['seconds']:.1f} s "
              f"({100 * (2 * res2['seconds'] / sum(each_k) - 1):+.1f} % core-seconds)", flush=True)
    t_pair = sum(x[0] for x in two) / len(two)
    pair_sum = sum(sum(x[1]) for x in two) / len(two)
    t2 = sum(x[2] for x in two) / len(two)
    tr = res2["rerun_seconds"]
    print(f"plain loop: {t_plain1:.1f} s with 1 thread" + ("" if t_plain is None else
          f", {t_plain:.1f} s with the default threads") +
          f"; two at once on halves: {t_pair:.1f} s ({t_plain1 / t_pair:.2f}x)", flush=True)
    t_c2 = res2["cluster_start_s"]
    if t_api is None:
        t_api = res2["api_start_s"]
        api = "a temporary server per flow process"

    overhead = (t1 - t_plain1) / n
    rows += [
        ("plain_loop_1thread_s", "s", t_plain1),
        ("flow_1worker_s", "s", t1), ("flow_2workers_s", "s", t2), ("rerun_finished_s", "s", tr),
        ("overhead_per_image_s", "s", overhead), ("overhead_frac", "", (t1 - t_plain1) / t_plain1),
        ("overhead_2workers_frac", "", 2 * t2 / pair_sum - 1),
        ("speedup_2_workers", "x", t1 / t2),
        ("speedup_2_workers_vs_plain_1thread", "x", t_plain1 / t2),
        ("plain_two_processes_s", "s", t_pair), ("plain_two_processes_sum_s", "s", pair_sum),
        ("hardware_scaling_2_processes", "x", t_plain1 / t_pair),
        ("rerun_frac", "", tr / t2), ("prefect_api_start_s", "s", t_api),
        ("cluster_start_2_s", "s", t_c2),
        ("flow_1worker_stage_s", "s", flow_stage_s),
    ]
    if t_c1 is not None:
        rows.append(("cluster_start_1_s", "s", t_c1))
    if t_plain is not None:
        rows.append(("speedup_2_workers_vs_plain", "x", t_plain / t2))
    for k, (t_p, t_f, st_f) in enumerate(paired):
        rows += [(f"paired{k}_plain_1thread_s", "s", t_p), (f"paired{k}_flow_1worker_s", "s", t_f),
                 (f"paired{k}_flow_stage_s", "s", st_f), (f"paired{k}_overhead_frac", "", t_f / t_p - 1)]
    if paired:
        rows.append(("paired_overhead_frac", "", sum(f for _, f, _ in paired) / sum(p for p, _, _ in paired) - 1))
    for k, (t_p, each, t_f) in enumerate(two):
        rows += [(f"round{k}_plain_two_sum_s", "s", sum(each)), (f"round{k}_flow_2workers_s", "s", t_f),
                 (f"round{k}_overhead_2workers_frac", "", 2 * t_f / sum(each) - 1)]
    busy = res2["busy"]
    for k, (pid, sec) in enumerate(sorted(busy.items())):
        rows.append((f"stage_s_worker{k}", "s", sec))
    if len(busy) == 2:  # the idle tail: the first worker to finish waits for the other
        rows.append(("worker_balance", "", min(busy.values()) / max(busy.values())))
    peaks = res2["peaks"]
    rows.append(("worker_processes", "", float(len(peaks))))
    for k, (pid, mb) in enumerate(sorted(peaks.items())):
        rows.append((f"peak_rss_worker{k}_mb", "MiB", mb))
    print(f"machine: {machine()} (shared: other jobs may run)  Prefect API {api}")
    for m, unit, v in rows:
        print(f"  {m:36s} {v:10.3f} {unit}")
    paired_txt = (f"; paired at once {100 * (sum(f for _, f, _ in paired) / sum(p for p, _, _ in paired) - 1):.1f} %"
                  if paired else "")
    alt_txt = f"alternating {100 * (t1 - t_plain1) / t_plain1:.1f} %" if args.blocks > 0 else "no alternating blocks"
    print(f"targets: overhead < 5 % ({alt_txt}{paired_txt}; 2 workers against two plain loops "
          f"{100 * (2 * t2 / pair_sum - 1):+.1f} % core-seconds), speed-up >= 1.8x "
          f"({t1 / t2:.2f}x over 1 worker, {t_plain1 / t2:.2f}x over the 1-thread loop; two plain "
          f"processes get {t_plain1 / t_pair:.2f}x here), "
          f"re-run < 5 % ({100 * tr / t2:.1f} %)")
    write_timing(url, bench_run_id(f"orchestration-{g}" + ("-fast" if args.fast else "")), rows)


if __name__ == "__main__":
    main()
