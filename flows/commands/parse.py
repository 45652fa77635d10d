"""``scene3d parse``: one RGB-D frame of your own → a complete 3D scene model (.glb / .json / .ply).

Runs the per-image pipeline stages in memory, in order (pre-processing, layout,
regions, retrieval, fitting, composition), with models trained by
``scene3d train`` and stored in the workspace.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import typer

from ..app import UserError, WorkspaceOpt, app, workspace_url

#: Stages of the per-image pipeline that produce the model (scoring needs ground truth).
MODEL_STAGES = ("preprocess", "layout", "regions", "retrieval", "fitting", "composition")


def _intrinsics(text: str | None, width: int, height: int):
    from scenelib.camera import NYU_CAMERA, Camera

    if text is None:
        if (width, height) == (NYU_CAMERA.width, NYU_CAMERA.height):
            return NYU_CAMERA
        s = width / NYU_CAMERA.width
        if abs(height / NYU_CAMERA.height - s) > 1e-6:
            raise UserError(f"--intrinsics fx,fy,cx,cy is required for a {width}x{height} image "
                            f"(the default is NYU's 640x480 camera)")
        return NYU_CAMERA.scaled(s)
    try:
        fx, fy, cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--intrinsics must be four numbers fx,fy,cx,cy, got {text!r}") from None
    return Camera(width, height, fx, fy, cx, cy)


def load_frame(rgb_path: str, depth_path: str, intrinsics: str | None = None, depth_scale: float = 1000.0):
    """Read an RGB PNG/JPEG and a depth 16-bit PNG (mm) or .npy (m) into a Frame."""
    from PIL import Image

    from scenelib.scene import Frame

    for p, what in ((rgb_path, "--rgb"), (depth_path, "--depth")):
        if not Path(p).is_file():
            raise UserError(f"{what} {p}: file not found")
    try:
        rgb = np.asarray(Image.open(rgb_path).convert("RGB"))
    except Exception as e:  # PIL raises many types for unreadable files
        raise UserError(f"--rgb {rgb_path}: not a readable image ({e})") from None
    if depth_path.lower().endswith(".npy"):
        try:
            depth = np.load(depth_path, allow_pickle=False)
        except Exception as e:
            raise UserError(f"--depth {depth_path}: not a readable .npy array ({e})") from None
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise UserError(f"--depth {depth_path}: expected an (H, W) float array in metres, "
                            f"got {depth.shape} {depth.dtype}")
        depth = depth.astype(np.float32)
    else:
        try:
            raw = np.asarray(Image.open(depth_path))
        except Exception as e:
            raise UserError(f"--depth {depth_path}: not a readable image ({e})") from None
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.int32, np.uint32):
            raise UserError(f"--depth {depth_path}: expected a 16-bit single-channel PNG in millimetres, "
                            f"got {raw.shape} {raw.dtype}")
        depth = raw.astype(np.float32) / depth_scale
    if depth.shape != rgb.shape[:2]:
        raise UserError(f"--depth {depth_path}: size {depth.shape[::-1]} differs from --rgb {rgb.shape[1::-1]}")
    depth[~np.isfinite(depth)] = 0
    if not (depth > 0).any():
        raise UserError(f"--depth {depth_path}: depth is all zero (no measurement)")
    cam = _intrinsics(intrinsics, rgb.shape[1], rgb.shape[0])
    return Frame(rgb=rgb, depth=depth, depth_raw=depth.copy(), camera=cam, image_id=Path(rgb_path).stem)


def parse_frame(frame, workspace: str, model_id: str = "default", *, seed: int = 0,
                progress=None):
    """Run the model-producing stages on ``frame`` in memory; returns (SceneModel, seconds per stage)."""
    from storage import Workspace
    from scenelib.config import stage_rng
    from tasks.registry import get_stage, load_builtin_stages, registered

    load_builtin_stages()
    reg = registered()
    missing = [s for s in MODEL_STAGES if s not in reg]
    if missing:
        raise UserError(f"pipeline stages not available: {missing}")
    ws = Workspace(workspace)
    results: dict = {}
    seconds: dict[str, float] = {}
    for name in MODEL_STAGES:
        stage = get_stage(name)
        models = stage.load_models(ws, model_id) if stage.load_models is not None else None
        cfg = stage.make_config({})
        t = time.perf_counter()
        upstream = {n: results[n] for n in stage.inputs}
        if stage.needs_gt:
            upstream["gt"] = None
        results[name] = stage.compute(frame, upstream, models, cfg, stage_rng(seed, frame.image_id, name))
        seconds[name] = time.perf_counter() - t
        if progress:
            progress(name, seconds[name])
    comp = results["composition"]
    return comp.scene, seconds


@app.command()
def parse(
    rgb: str = typer.Option(..., "--rgb", help="RGB image (PNG/JPEG)."),
    depth: str = typer.Option(..., "--depth", help="Depth: 16-bit PNG in millimetres, or .npy in metres."),
    out: str = typer.Option(..., "--out", help="Output model: .glb, .json or .ply."),
    intrinsics: str = typer.Option(None, "--intrinsics", help="fx,fy,cx,cy in pixels (default: NYU's)."),
    model_id: str = typer.Option("default", "--model-id", "-m", help="Trained models to use."),
    preview: str = typer.Option(None, "--preview", help="Also write a PNG: input, depth, model depth, model labels."),
    workspace: str = WorkspaceOpt,
) -> None:
    """Parse one RGB-D frame into a complete 3D scene model (layout + objects)."""
    if not out.lower().endswith((".glb", ".json", ".ply")):
        raise UserError(f"--out {out}: must end in .glb, .json or .ply")
    from storage import Workspace

    frame = load_frame(rgb, depth, intrinsics)  # the user's files first: name what is wrong with them
    ws_url = workspace_url(workspace)
    ws = Workspace(ws_url)
    if not ws.has_model(model_id, "structure"):
        raise UserError(f"no trained models {model_id!r} in workspace {ws_url}: run `scene3d train` "
                        f"(or `scene3d demo`) first")
    scene, secs = parse_frame(frame, ws_url, model_id,
                              progress=lambda n, s: typer.echo(f"  {n:12s} {s:6.2f} s"))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    scene.save(out)
    if preview:
        from PIL import Image

        from scenelib.preview import scene_preview

        Image.fromarray(scene_preview(frame, scene)).save(preview)
        typer.echo(f"wrote {preview}")
    typer.echo(f"wrote {out}: {len(scene.layouts)} layout surfaces, {len(scene.objects)} objects "
               f"({sum(secs.values()):.1f} s)")
