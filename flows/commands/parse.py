"""``scene3d parse``: one RGB-D frame of your own → a complete 3D scene model (.glb / .json / .ply).

Runs the per-image pipeline stages in memory, in order (pre-processing, layout,
regions, retrieval, fitting, composition; :func:`service.frames.parse_frame`),
with models trained by ``scene3d train`` and stored in the workspace.

Inputs as sensors give them: a frame folder (``rgb.png``, ``depth.png``,
``camera.json`` — the format ``scene3d import-frames`` reads) or ``--rgb`` /
``--depth`` files; intrinsics from ``--camera camera.json`` (with SUN RGB-D's
optional ``gravity_rotation_rows``), ``--intrinsics fx,fy,cx,cy`` or, for a
640×480 image only, NYU's Kinect; ``--depth-scale`` for depth PNGs not in
millimetres. The ``.glb`` is in glTF's conventions (y up, metres, floor at
y = 0, the camera as a camera node); the ``.json`` keeps the camera frame.
"""

from __future__ import annotations

from pathlib import Path

import typer

from service.errors import UserError
from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


def _writable(path: str, flag: str) -> None:
    """``path``'s folder must exist (nothing is created for it) and ``path`` must not be a folder."""
    parent = Path(path).expanduser().resolve().parent
    if not parent.is_dir():
        raise UserError(f"{flag} {path}: folder {parent} does not exist (create it first)")
    if Path(path).is_dir():
        raise UserError(f"{flag} {path}: is a folder, expected a file name")


@app.command()
def parse(
    folder: str = typer.Argument(None, metavar="[DIR]",
                                 help="A frame folder: rgb.png, depth.png, camera.json (as import-frames reads)."),
    rgb: str = typer.Option(None, "--rgb", help="RGB image (PNG/JPEG), instead of DIR."),
    depth: str = typer.Option(None, "--depth", help="Depth: 16-bit PNG (see --depth-scale), or .npy in metres."),
    out: str = typer.Option(..., "--out", help="Output model: .glb (y up, floor at 0), .json or .ply."),
    camera: str = typer.Option(None, "--camera",
                               help="camera.json: width, height, fx, fy, cx, cy [, gravity_rotation_rows]."),
    intrinsics: str = typer.Option(None, "--intrinsics",
                                   help="fx,fy,cx,cy in pixels (default: DIR/camera.json, else NYU's for 640x480)."),
    depth_scale: float = typer.Option(1000.0, "--depth-scale",
                                      help="Depth PNG units per metre (1000 = mm; TUM RGB-D's own PNGs: 5000)."),
    model_id: str = typer.Option("default", "--model-id", "-m", help="Trained models to use."),
    preview: str = typer.Option(None, "--preview",
                                help="Also write a PNG: input, depths, labels, and views from above and behind."),
    workspace: str = WorkspaceOpt,
) -> None:
    """Parse one RGB-D frame into a complete 3D scene model (layout + objects)."""
    if not out.lower().endswith((".glb", ".json", ".ply")):
        raise UserError(f"--out {out}: must end in .glb, .json or .ply")
    if preview is not None and not preview.lower().endswith(".png"):
        raise UserError(f"--preview {preview}: must end in .png")
    _writable(out, "--out")
    if preview is not None:
        _writable(preview, "--preview")
    from service.frames import load_frame, load_frame_folder, parse_frame
    from storage import Workspace

    # the user's files first: name what is wrong with them
    if folder is not None:
        if rgb is not None or depth is not None:
            raise UserError("give either a frame folder DIR or --rgb and --depth, not both")
        frame = load_frame_folder(folder, intrinsics, depth_scale, camera)
    else:
        if rgb is None or depth is None:
            raise UserError("give a frame folder DIR (rgb.png, depth.png, camera.json) or both --rgb and --depth")
        frame = load_frame(rgb, depth, intrinsics, depth_scale, camera)
    ws_url = workspace_url(workspace)
    try:
        ws = Workspace(ws_url, create=False)
    except FileNotFoundError:
        raise UserError(f"workspace {ws_url} does not exist: give --workspace the folder where "
                        f"`scene3d train` stored its models") from None
    if not ws.has_model(model_id, "structure"):
        raise UserError(f"no trained models {model_id!r} in workspace {ws_url}: run `scene3d train` "
                        f"(or `scene3d demo`) first")
    run = parse_frame(frame, ws_url, model_id, progress=lambda n, s: typer.echo(f"  {n:12s} {s:6.2f} s"))
    scene, secs = run.scene, run.seconds
    scene.save(out)
    if preview:
        from PIL import Image

        from scenelib.preview import scene_preview

        Image.fromarray(scene_preview(frame, scene)).save(preview)
        typer.echo(f"wrote {preview}")
    n_floor = sum(s.name == "floor" for s in scene.layouts)
    height = scene.room_transform()[1, 3]
    where = (f"camera {height:.2f} m above the floor" if n_floor else "no floor found; lowest point at y = 0")
    typer.echo(f"wrote {out}: {len(scene.layouts)} layout surfaces, {len(scene.objects)} objects; {where} "
               f"({sum(secs.values()):.1f} s)")
