"""Shared helpers of the flow tests: tiny datasets, store inspection, process control."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from scenelib.camera import NYU_CAMERA
from scenelib.scene import Frame

CAM = NYU_CAMERA.scaled(0.125)  # 80x60

#: fewer proposals / exemplars / poses than the paper, so that a flow test takes seconds per image
FAST = {"regions": {"num_proposals": 6}, "retrieval": {"k": 3},
        "fitting": {"keep": 1, "scales": [0.9, 1.1], "rotations_deg": [0.0, 90.0]}}


def toy_frame(i: int, *, zero_depth: bool = False) -> Frame:
    rng = np.random.default_rng(100 + i)
    h, w = CAM.shape
    depth = (1.0 + i + rng.uniform(0, 0.5, (h, w))).astype(np.float32)
    if zero_depth:
        depth[:] = 0
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    return Frame(rgb=rgb, depth=depth, camera=CAM, image_id=f"img{i:03d}")


def toy_dataset(ws, name: str, n: int, *, zero_depth=(), split="test"):
    ds = ws.dataset(name, create=True)
    for i in range(n):
        ds.write_image(f"img{i:03d}", toy_frame(i, zero_depth=i in zero_depth), split=split)
    return ds


def markers(ws, run_id: str, image_ids, stages) -> dict:
    """``{(image, stage): marker or None}`` read from the store."""
    return {(i, s): ws.stage(run_id, i, s).marker() for i in image_ids for s in stages}


def stored_pairs(ws) -> dict:
    """``{(image, stage): marker}`` of every output in the shared store (whichever run wrote it)."""
    out = {}
    for stage, key in ws.list_outputs():
        m = ws.output(stage, key).marker()
        if m is not None:
            out[(m.get("image_id"), stage)] = m
    return out


def kill_tree(pid: int) -> None:
    """SIGKILL a process and its descendants, each by its own PID."""
    import psutil

    try:
        p = psutil.Process(pid)
        procs = p.children(recursive=True) + [p]
    except psutil.NoSuchProcess:
        return
    for q in procs:
        try:
            os.kill(q.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    psutil.wait_procs(procs, timeout=10)


def wait_for(cond, timeout: float, what: str, poll: float = 0.05):
    t0 = time.time()
    while time.time() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


def synth_workspace(ws, n: int, *, size: int = 160, seed: int = 0, model_id: str = "default"):
    """A SynthRooms dataset of ``n`` scenes at ``size`` px width and models trained on its train split."""
    from scenelib.synth import SynthConfig, generate_scene, image_id_of
    from scenelib.training import train_models

    ds = ws.dataset("synthrooms", create=True)
    cfg = SynthConfig(width=size, height=size * 3 // 4)
    for i in range(n):
        s = generate_scene(seed, i, cfg)
        ds.write_image(image_id_of(i), s.frame, split=s.split, gt=s.gt, extra=s.extra(), attrs=s.attrs)
    train = [(ds.read_frame(i), ds.read_gt(i)) for i in ds.image_ids("train")]
    tm = train_models(train)
    for name, (arrays, meta) in tm.to_parts().items():
        ws.save_model(model_id, name, arrays, meta)
    # the object stages' models (codebook, CCA metrics, exemplar library), small codebook for speed
    from scenelib.training_objects import ObjectTrainConfig, train_object_models

    objects = train_object_models(train, ObjectTrainConfig(codebook_k=16), preprocess_models=tm.preprocess_models,
                                  preprocess_cfg=tm.preprocess_cfg)
    for name, (arrays, meta) in objects.to_parts().items():
        ws.save_model(model_id, name, arrays, meta)
    return ds
