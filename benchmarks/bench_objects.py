"""Object stages at 640×480: region proposals, region features, fitting, composition.

    python benchmarks/bench_objects.py [--workspace WS] [--fit-regions 4] [--no-write]

A synthetic NYU-sized box room with 8 chair/cabinet-like objects (rendered with
scenelib.render) stands in for a pre-processed image: square 16-px superpixels,
boundary strength 0.9 across instance borders (0.1 inside), objectness 0.9 on
objects and 0.05 on layout. Figures:

- ``regions_s``: 100 randomized-Prim's proposals per image;
- ``features_s``: features of the 100 regions (dense descriptors once + per region);
- ``fit_s_per_region``: 10 exemplars screened, 3 aligned (6 scales × 5 rotations, ICP);
- ``compose_s``: composition with 100 regions × 3 fitted models (300 candidates) and
  5 layout surfaces, cost maps at 160×120.

``--synth``: the real object stages (``scenelib.objects_pipeline``) on a 640×480
SynthRooms test image, with pre-processing / layout / object models trained on
``--train`` SynthRooms train images: ``stage_<name>_s`` wall-clock seconds and
``stage_<name>_cpu_s`` process CPU seconds per stage (100 proposals, 10 exemplars,
3 aligned, paper settings), and ``objects_total_s`` (regions → composition).

``--from-run RUN``: the object stages of a workspace's test images (``--workspace``,
``--dataset``, ``--images``) re-run from that run's stored pre-processing / layout
(and, for fitting and composition, the stored regions / retrieval / fits, so every
stage sees the inputs it had in the run): ``stage_<name>_cpu_s`` process CPU
seconds per image, per stage, as rows per image plus their mean (``image_id`` ``mean``).
Timings on a machine shared with other work are upper bounds.

Written as ``timing`` metric rows (run id ``bench-objects-<date>``) and printed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, peak_rss_mb, run_id, write_timing  # noqa: E402

from scenelib.camera import NYU_CAMERA, backproject
from scenelib.composition import CompositionConfig, compose
from scenelib.fitting import FitConfig, fit_models, pose_to_camera
from scenelib.regions import RegionConfig, propose_regions
from scenelib.render import render
from scenelib.retrieval import Exemplar, learn_codebook, prepare_image, region_features_batch
from scenelib.scene import LayoutSurface, SceneModel, SceneObject

R_ROOM = np.diag([1.0, -1.0, -1.0])  # camera looking along room -z, y up


def _rect(p0, du, dv):
    p0, du, dv = (np.asarray(a, float) for a in (p0, du, dv))
    return np.array([p0, p0 + du, p0 + du + dv, p0 + dv])


def _meshes():
    chair = [trimesh.creation.box([0.45, 0.45, 0.45]), trimesh.creation.box([0.45, 0.5, 0.08])]
    chair[0].apply_translation([0, -0.25, 0])
    chair[1].apply_translation([0, 0.22, -0.19])
    out = [trimesh.util.concatenate(chair), trimesh.creation.box([0.8, 1.2, 0.45]),
           trimesh.creation.box([1.2, 0.75, 0.7]), trimesh.creation.cylinder(0.25, 0.9, sections=24)]
    res = []
    for m in out:
        lo, hi = m.bounds
        m.apply_translation(-(lo + hi) / 2)
        res.append((np.asarray(m.vertices), np.asarray(m.faces), hi - lo))
    return res


def bench_scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    # room in camera coordinates: floor y = 1.4 (down), ceiling -1.3, walls x = ±3, z = 6
    L = [LayoutSurface(1, [0, -1, 0, 1.4], _rect([-3, 1.4, 0], [6, 0, 0], [0, 0, 6]), id=0),
         LayoutSurface(2, [0, 1, 0, 1.3], _rect([-3, -1.3, 0], [6, 0, 0], [0, 0, 6]), id=1),
         LayoutSurface(3, [1, 0, 0, 3], _rect([-3, -1.3, 0], [0, 2.7, 0], [0, 0, 6]), id=2),
         LayoutSurface(4, [-1, 0, 0, 3], _rect([3, -1.3, 0], [0, 2.7, 0], [0, 0, 6]), id=3),
         LayoutSurface(5, [0, 0, -1, 6], _rect([-3, -1.3, 6], [6, 0, 0], [0, 2.7, 0]), id=4)]
    meshes = _meshes()
    objs = []
    for i in range(8):
        v, f, ext = meshes[i % len(meshes)]
        centre_room = np.array([-2.2 + 0.62 * i, -1.4 + ext[1] / 2, -(2.2 + 0.35 * (i % 3) + rng.uniform(0, 0.4))])
        T = pose_to_camera(R_ROOM, 1.0, float(rng.choice([-90, 0, 45, 90])), centre_room)
        objs.append(SceneObject(v, f, T, "obj", exemplar=f"lib/{i % len(meshes)}", id=i + 1))
    scene = SceneModel(NYU_CAMERA, R_ROOM, L, objs)
    return scene, meshes


def superpixel_graph(instance: np.ndarray, cell: int = 16):
    H, W = instance.shape
    rows, cols = H // cell, W // cell
    r, c = np.mgrid[0:H, 0:W]
    sp = ((r // cell) * cols + c // cell).astype(np.int32)
    S = rows * cols
    # each superpixel's majority instance
    maj = np.array([np.bincount(instance[sp == s] + 1).argmax() - 1 for s in range(S)])
    e = [(s, s + 1) for s in range(S) if (s % cols) + 1 < cols] + [(s, s + cols) for s in range(S - cols)]
    e = np.array(e)
    boundary = np.where(maj[e[:, 0]] != maj[e[:, 1]], 0.9, 0.1)
    objectness = np.where(maj >= 0, 0.9, 0.05)
    return sp, e, boundary, objectness, np.bincount(sp.ravel(), minlength=S)


def bench_synth(n_train: int = 6, seed: int = 0, size: int = 640, proposals: int = 100):
    """Per-stage seconds of the real object stages on one SynthRooms test image."""
    from scenelib.layout import propose_layout
    from scenelib.objects_pipeline import (RegionsStageConfig, RetrievalStageConfig, composition_stage,
                                           fitting_stage, regions_stage, retrieval_stage)
    from scenelib.preprocess import preprocess
    from scenelib.synth import SynthConfig, generate_scene
    from scenelib.training import train_models
    from scenelib.training_objects import train_object_models

    cfg = SynthConfig(width=size, height=size * 3 // 4)
    train, test, i = [], None, 0
    while len(train) < n_train or test is None:
        s = generate_scene(seed, i, cfg)
        if s.split == "train" and len(train) < n_train:
            train.append((s.frame, s.gt))
        elif s.split == "test" and test is None:
            test = s
        i += 1
    t = time.perf_counter()
    tm = train_models(train)
    om = train_object_models(train)
    train_s = time.perf_counter() - t
    rows: list[tuple[str, str, float]] = [("train_s", "s", train_s)]
    frame = test.frame
    clock = {}

    def timed(name, fn):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        clock[name] = (time.perf_counter() - t0, time.process_time() - c0)
        return out

    pre = timed("preprocess", lambda: preprocess(frame, tm.preprocess_models))
    lay = timed("layout", lambda: propose_layout(frame, pre, tm.planes))
    reg = timed("regions", lambda: regions_stage(frame, pre, RegionsStageConfig(num_proposals=proposals),
                                                 np.random.default_rng(0)))
    ret = timed("retrieval", lambda: retrieval_stage(frame, pre, reg, om, RetrievalStageConfig()))
    fits = timed("fitting", lambda: fitting_stage(frame, pre, reg, ret, om, FitConfig()))
    comp = timed("composition", lambda: composition_stage(frame, pre, lay.surfaces, reg, fits, om,
                                                          CompositionConfig()))
    for name, (wall, cpu) in clock.items():
        rows.append((f"stage_{name}_s", "s", wall))
        rows.append((f"stage_{name}_cpu_s", "s", cpu))
    obj = ("regions", "retrieval", "fitting", "composition")
    rows.append(("objects_total_s", "s", sum(clock[n][0] for n in obj)))
    rows.append(("objects_total_cpu_s", "s", sum(clock[n][1] for n in obj)))
    rows.append(("fit_s_per_region", "s", clock["fitting"][0] / max(len(reg), 1)))
    info = (f"{len(train)} train images ({len(om.library)} exemplars), test image {frame.image_id}: "
            f"{len(reg)} proposals, {len(fits)} fits, {len(comp.selected_objects)} objects + "
            f"{len(comp.selected_layouts)} layouts selected")
    return rows, info


def bench_from_run(workspace: str, run: str, dataset: str = "synthrooms", images: int = 4, skip: int = 0,
                   stages=("regions", "retrieval", "fitting", "composition"), model_id: str = "default"):
    """Per-image process CPU seconds of the object stages on a workspace run's stored upstream outputs.

    Returns
    -------
    rows : list of (image_id, metric, seconds)
    info : str
    """
    from scenelib.composition import CompositionConfig
    from scenelib.config import stage_rng
    from scenelib.fitting import FitResults
    from scenelib.layout import LayoutProposals
    from scenelib.objects_pipeline import (RegionsStageConfig, Retrievals, RetrievalStageConfig, composition_stage,
                                           fitting_stage, regions_stage, retrieval_stage)
    from scenelib.preprocess import Preprocessed
    from scenelib.regions import RegionProposals
    from scenelib.training_objects import ObjectModels
    from storage import Workspace

    import open3d  # noqa: F401  (imported once per worker process: not charged to the first image)

    ws = Workspace(workspace)
    ds = ws.dataset(dataset)
    load = lambda name: ws.load_model(model_id, name)  # noqa: E731
    objects = ObjectModels.from_parts(load)
    merge = None
    ids = ds.image_ids(split="test")[skip:skip + images]
    rows: list[tuple[str, str, float]] = []
    n_reg = []
    for image_id in ids:
        frame = ds.read_frame(image_id)
        read = lambda name: ws.stage(run, image_id, name).read()  # noqa: E731
        pre = Preprocessed.from_store(*read("preprocess"))
        reg = RegionProposals.from_store(*read("regions"))
        cpu = {}
        if "regions" in stages:
            if reg.mode == "auto" and merge is None:
                from scenelib.region_learning import MergeModel
                merge = MergeModel.from_store(*load(MergeModel.PART))
            c0 = time.process_time()
            regions_stage(frame, pre, RegionsStageConfig(proposals=reg.mode),
                          stage_rng(0, image_id, "regions"), merge_model=merge)
            cpu["regions"] = time.process_time() - c0
        ret = Retrievals.from_store(*read("retrieval"))
        if "retrieval" in stages:
            c0 = time.process_time()
            retrieval_stage(frame, pre, reg, objects, RetrievalStageConfig(method=ret.method))
            cpu["retrieval"] = time.process_time() - c0
        if "fitting" in stages:
            c0 = time.process_time()
            fitting_stage(frame, pre, reg, ret, objects, FitConfig())
            cpu["fitting"] = time.process_time() - c0
        if "composition" in stages:
            lay = LayoutProposals.from_store(*read("layout"))
            fits = FitResults.from_store(*read("fitting"))
            c0 = time.process_time()
            composition_stage(frame, pre, lay.surfaces, reg, fits, objects, CompositionConfig())
            cpu["composition"] = time.process_time() - c0
        n_reg.append(len(reg))
        rows += [(image_id, f"stage_{k}_cpu_s", v) for k, v in cpu.items()]
        rows.append((image_id, "objects_total_cpu_s", sum(cpu.values())))
        print(f"  {image_id}: {len(reg)} regions ({reg.mode}); " + ", ".join(f"{k} {v:.2f} s" for k, v in cpu.items()),
              flush=True)
    for metric in dict.fromkeys(m for _, m, _ in rows):
        rows.append(("mean", metric, float(np.mean([v for _, m, v in rows if m == metric and _ != "mean"]))))
    info = (f"run {run} of {workspace}: {len(ids)} {dataset} test images, {np.mean(n_reg):.0f} regions each; "
            f"process CPU seconds")
    return rows, info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--fit-regions", type=int, default=4)
    ap.add_argument("--no-write", action="store_true", help="print only; do not write timing rows")
    ap.add_argument("--synth", action="store_true", help="the real object stages on a 640x480 SynthRooms image")
    ap.add_argument("--train", type=int, default=6, help="--synth: SynthRooms train images")
    ap.add_argument("--proposals", type=int, default=100)
    ap.add_argument("--from-run", default=None, help="time the object stages on this run's stored upstream outputs")
    ap.add_argument("--dataset", default="synthrooms")
    ap.add_argument("--images", type=int, default=4, help="--from-run: test images")
    ap.add_argument("--skip", type=int, default=0, help="--from-run: skip the first N test images")
    ap.add_argument("--stages", default="regions,retrieval,fitting,composition", help="--from-run: stages timed")
    args = ap.parse_args()
    if args.from_run:
        if not args.workspace:
            raise SystemExit("--from-run needs --workspace (the workspace holding the run)")
        rows, info = bench_from_run(args.workspace, args.from_run, args.dataset, args.images, args.skip,
                                    tuple(args.stages.split(",")))
        rows.append(("mean", "peak_rss_mb", peak_rss_mb()))
        print(f"machine: {machine()}\n{info}")
        for image_id, name, v in rows:
            if image_id == "mean":
                print(f"  {name:24s} {v:8.3f}")
        if not args.no_write:
            rid = run_id("objects-run")
            try:
                for image_id in dict.fromkeys(i for i, _, _ in rows):
                    write_timing(args.workspace, rid, [(m, "s", v) for i, m, v in rows if i == image_id],
                                 dataset=args.dataset, image_id=image_id, method=args.from_run)
            except Exception as exc:  # storage missing or unwritable: figures were printed
                print(f"(timing rows not written: {exc})")
        return
    if args.synth:
        rows, info = bench_synth(args.train, proposals=args.proposals)
        rows.append(("peak_rss_mb", "MiB", peak_rss_mb()))
        print(f"machine: {machine()}\n{info}")
        for name, unit, v in rows:
            print(f"  {name:24s} {v:8.3f} {unit}")
        if not args.no_write:
            try:
                write_timing(args.workspace, run_id("objects-synth"), rows)
            except Exception as exc:  # storage missing or unwritable: figures were printed
                print(f"(timing rows not written: {exc})")
        return
    scene, meshes = bench_scene()
    r = render(scene)
    depth, cam = r.depth, NYU_CAMERA
    inst = np.where(r.instance > 0, r.instance, -1)
    rows: list[tuple[str, str, float]] = []

    sp, e, b, o, sz = superpixel_graph(inst)
    t = time.perf_counter()
    props = propose_regions(sp, e, b, o, sz, RegionConfig(), rng=0)
    rows.append(("regions_s", "s", time.perf_counter() - t))
    masks = props.masks()

    pts_room = backproject(depth, cam) @ R_ROOM.T
    nrm = np.zeros_like(pts_room)
    rgb = np.full(depth.shape + (3,), 120, np.uint8)
    rgb[r.instance > 0] = [180, 60, 40]
    book = learn_codebook([(rgb, depth)], k=32, rng=0)
    t = time.perf_counter()
    ctx = prepare_image(rgb, depth, pts_room, nrm, book)
    region_features_batch(ctx, masks)
    rows.append(("features_s", "s", time.perf_counter() - t))

    exemplars = [Exemplar(f"lib/{k}", "obj", v, f, ext, np.zeros(1)) for k, (v, f, ext) in enumerate(meshes)]
    exemplars = (exemplars * 3)[:10]
    fit_times = []
    fits_by_obj = {}
    for j in range(min(args.fit_regions, len(scene.objects))):
        m = r.instance == scene.objects[j].id
        t = time.perf_counter()
        fits_by_obj[j] = fit_models(depth, cam, m, exemplars, FitConfig(), room_from_camera=R_ROOM, region=j)
        fit_times.append(time.perf_counter() - t)
    rows.append(("fit_s_per_region", "s", float(np.mean(fit_times))))

    # 100 regions x 3 models: each proposal gets the GT object it overlaps most,
    # jittered (1 exact copy per GT object region keeps the problem solvable)
    rng = np.random.default_rng(1)
    cands = []
    for k in range(len(masks)):
        ids, counts = np.unique(r.instance[masks[k]], return_counts=True)
        if not len(ids) or ids[np.argmax(counts)] <= 0:
            j = int(rng.integers(len(scene.objects)))
        else:
            j = int(ids[np.argmax(counts)]) - 1
        src = scene.objects[j]
        for q in range(3):
            T = src.object_to_camera.copy()
            T[:3, 3] += rng.normal(0, 0.05 if q else 0.01, 3)
            cands.append((SceneObject(src.vertices, src.faces, T, "obj", exemplar=src.exemplar,
                                      source_region=k), masks[k]))
    p_obj = np.where(r.instance > 0, 0.85, 0.1)
    t = time.perf_counter()
    comp = compose(depth, cam, p_obj, scene.layouts, cands, CompositionConfig(), room_from_camera=R_ROOM)
    rows.append(("compose_s", "s", time.perf_counter() - t))
    rows.append(("peak_rss_mb", "MiB", peak_rss_mb()))

    print(f"machine: {machine()}")
    print(f"{len(props)} proposals, {len(cands)} composition candidates, "
          f"{len(comp.selected_objects)} objects + {len(comp.selected_layouts)} layouts selected; "
          f"terms {', '.join(f'{k}={v:.1f}' for k, v in comp.terms.items())}")
    for name, unit, v in rows:
        print(f"  {name:18s} {v:8.3f} {unit}")
    if not args.no_write:
        try:
            write_timing(args.workspace, run_id("objects"), rows)
        except Exception as exc:  # storage missing or unwritable: figures were printed
            print(f"(timing rows not written: {exc})")


if __name__ == "__main__":
    main()
