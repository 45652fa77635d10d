"""Preview images of a frame and a scene model (for eyes, dashboards and the README).

Returns uint8 images (numpy); writing PNGs is the caller's business. Captions
and the legend are drawn with Pillow.

:func:`scene_preview` shows what the camera sees (input, observed depth,
model depth and labels) and, to show what it cannot see, the complete model
from above and from an oblique viewpoint behind and above the camera, with
the input's observed points drawn over it in grey.
"""

from __future__ import annotations

import numpy as np

from .camera import Camera, estimate_normals
from .render import render, render_meshes
from .scene import LAYOUT_COLOURS, LAYOUT_NAMES, Frame, SceneModel, category_colour, triangulate_surface

__all__ = ["colorize_depth", "colorize_labels", "scene_preview", "model_views"]

_LAYOUT_COLOURS = LAYOUT_COLOURS
#: Width (pixels) of one preview panel.
PANEL_WIDTH = 320
_POINT_GREY = np.array([90, 90, 90], np.float32)


def colorize_depth(depth: np.ndarray, *, vmax: float | None = None) -> np.ndarray:
    """(H, W) metres → (H, W, 3) uint8, near = bright; missing depth black.

    ``vmax`` defaults to the 99th percentile of the valid depths (at least 1 m).
    """
    d = np.asarray(depth, np.float32)
    if vmax is None:
        valid = d[d > 0]
        vmax = max(1.0, float(np.percentile(valid, 99))) if valid.size else 1.0
    t = np.clip(d / vmax, 0, 1)
    # a simple perceptual ramp: yellow (near) → magenta → dark blue (far)
    r = np.clip(1.6 - 1.6 * t, 0, 1)
    g = np.clip(1.0 - 2.0 * t, 0, 1)
    b = np.clip(0.3 + 0.9 * t - 0.8 * t * t, 0, 1)
    img = (np.stack([r, g, b], -1) * 255).astype(np.uint8)
    img[~(d > 0)] = 0
    return img


def colorize_labels(layout: np.ndarray, instance: np.ndarray, *, seed: int = 7,
                    categories: dict[int, str] | None = None) -> np.ndarray:
    """Layout labels (1..5) in their fixed colours; object instances (≥ 0) in their
    category's colour when ``categories`` (instance id → category) is given, else in
    random bright colours."""
    img = _LAYOUT_COLOURS[np.clip(layout, 0, 5)].copy()
    obj = instance >= 0
    if categories is not None:
        ids = np.unique(instance[obj])
        for i in ids:
            img[instance == i] = category_colour(categories.get(int(i), "object"))
        return img
    ids = np.unique(instance[obj])
    rng = np.random.default_rng(seed)
    pal = rng.integers(40, 256, (int(ids.max()) + 1 if len(ids) else 1, 3)).astype(np.uint8)
    img[obj] = pal[instance[obj]]
    return img


# --------------------------------------------------------------------------- virtual views
def _look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(4, 4) room → view transform of an OpenCV camera at ``eye`` looking at ``target``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.asarray(up, float)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:               # looking straight down: image up is room −z
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = -T[:3, :3] @ eye
    return T


def _fit_camera(pts_view: np.ndarray, width: int, height: int, margin: float = 1.08) -> Camera:
    """A pinhole camera of ``width``×``height`` whose image holds all view-frame points in front of it."""
    p = pts_view[pts_view[:, 2] > 1e-3]
    if not len(p):
        return Camera(width, height, width, width, (width - 1) / 2, (height - 1) / 2)
    tx = np.abs(p[:, 0] / p[:, 2]).max() * margin
    ty = np.abs(p[:, 1] / p[:, 2]).max() * margin
    f = min((width / 2) / max(tx, 1e-3), (height / 2) / max(ty, 1e-3))
    return Camera(width, height, f, f, (width - 1) / 2, (height - 1) / 2)


def _shade(depth: np.ndarray, cam: Camera, colours: np.ndarray) -> np.ndarray:
    """Lambert-like shading of flat colours by the rendered surface normals (a light at the eye)."""
    n = estimate_normals(depth, cam, radius=1)
    rays = cam.rays()
    rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    lam = np.abs((n * rays).sum(-1))
    shade = np.where(np.linalg.norm(n, axis=-1) > 0.5, 0.45 + 0.55 * lam, 1.0)
    out = colours.astype(np.float32) * shade[..., None]
    out[depth <= 0] = 245                        # background: near white
    return np.clip(out, 0, 255).astype(np.uint8)


def model_views(frame: Frame, scene: SceneModel, *, width: int = PANEL_WIDTH, height: int | None = None,
                point_step: int | None = None) -> dict[str, np.ndarray]:
    """The complete model seen from above and from behind and above the camera.

    Both views drop the ceiling (it would hide everything) and show the
    model in the room frame (:meth:`SceneModel.room_transform`), coloured by
    label / category and shaded, with the input's observed points (every
    ``point_step``-th pixel; default: about 320 columns) drawn over it in grey and the camera as a red
    marker with its viewing direction.

    Returns
    -------
    dict with ``"top"`` and ``"oblique"`` (h, w, 3) uint8 images
    """
    height = height or int(round(width * 3 / 4))
    T = scene.room_transform()
    R, t = T[:3, :3], T[:3, 3]
    meshes, colours, kinds = [], [], []
    for s in scene.layouts:
        if s.name == "ceiling":
            continue
        v, f = triangulate_surface(s)
        if len(f):
            meshes.append((v @ R.T + t, f))
            colours.append(LAYOUT_COLOURS[s.label])
            kinds.append("layout")
    for o in scene.objects:
        if len(o.faces):
            meshes.append((o.camera_vertices() @ R.T + t, o.faces))
            colours.append(np.array(category_colour(o.category), np.uint8))
            kinds.append("object")
    d = frame.depth
    point_step = point_step or max(1, d.shape[1] // 320)
    rr, cc = np.mgrid[0:d.shape[0]:point_step, 0:d.shape[1]:point_step]
    z = d[rr, cc]
    ok = z > 0
    rays = frame.camera.rays()[rr[ok], cc[ok]]
    obs = (rays * z[ok][:, None]) @ R.T + t                   # room frame
    # the views frame what was observed, the objects and the camera (a layout may reach beyond)
    objs = [v for (v, _), k in zip(meshes, kinds) if k == "object"]
    geo = np.concatenate(objs + [obs, t[None]])
    lo, hi = np.percentile(geo, 2, axis=0), np.percentile(geo, 98, axis=0)
    lo, hi = np.minimum(lo, t), np.maximum(hi, t)
    centre = 0.5 * (lo + hi)
    span = float(np.linalg.norm(hi - lo))
    fwd = R @ np.array([0.0, 0.0, 1.0])                      # the camera's viewing direction, room frame
    fwd_h = np.array([fwd[0], 0.0, fwd[2]])
    fwd_h = fwd_h / max(np.linalg.norm(fwd_h), 1e-6)
    views = {}
    eyes = {"top": centre + np.array([0.0, 1.5 * span + 1.0, 0.0]),
            "oblique": t - fwd_h * (0.35 * span + 0.5) + np.array([0.0, 0.35 * span + 0.8, 0.0])}
    for name, eye in eyes.items():
        if name == "top":
            V = _look_at(eye, centre, up=tuple(fwd_h))          # image up: where the camera looks
        else:
            V = _look_at(eye, centre + np.array([0.0, -0.1 * span, 0.0]))
        Rv, tv = V[:3, :3], V[:3, 3]
        fit = np.stack([lo + (hi - lo) * np.array(c) for c in np.ndindex(2, 2, 2)]) @ Rv.T + tv
        cam = _fit_camera(fit.reshape(-1, 3), width, height, margin=1.0)
        vm = [(v @ Rv.T + tv, f) for v, f in meshes]
        depth, idx = render_meshes(vm, cam)
        pal = np.array(colours + [np.array([245, 245, 245], np.uint8)], np.uint8).reshape(-1, 3)
        img = _shade(depth, cam, pal[np.where(idx >= 0, idx, len(pal) - 1)])
        # observed points over the model, in grey
        q = obs @ Rv.T + tv
        q = q[q[:, 2] > 1e-3]
        uv = cam.project(q)
        u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        m = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        img = img.astype(np.float32)
        img[v[m], u[m]] = 0.35 * img[v[m], u[m]] + 0.65 * _POINT_GREY
        img = img.astype(np.uint8)
        # the camera: a red dot and its viewing direction
        pc = np.array([t, t + 0.5 * fwd]) @ Rv.T + tv
        if (pc[:, 2] > 1e-3).all():
            a, b = cam.project(pc)
            for k in np.linspace(0, 1, 40):
                x, y = np.round(a + k * (b - a)).astype(int)
                if 0 <= x < width and 0 <= y < height:
                    img[max(y - 1, 0):y + 2, max(x - 1, 0):x + 2] = (220, 30, 30)
            x, y = np.round(a).astype(int)
            if 0 <= x < width and 0 <= y < height:
                img[max(y - 3, 0):y + 4, max(x - 3, 0):x + 4] = (220, 30, 30)
        views[name] = img
    return views


# --------------------------------------------------------------------------- layout of the sheet
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:                           # Pillow < 10.1
        return ImageFont.load_default()


def _resize(img: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(img).resize((width, height), Image.NEAREST))


def _captioned(img: np.ndarray, caption: str, bar: int = 20) -> np.ndarray:
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    out = Image.new("RGB", (w, h + bar), (30, 30, 30))
    out.paste(Image.fromarray(img), (0, bar))
    ImageDraw.Draw(out).text((4, 3), caption, fill=(255, 255, 255), font=_font(13))
    return np.asarray(out)


def _legend(width: int, entries: list[tuple[str, tuple[int, int, int]]], vmax: float) -> np.ndarray:
    """Colour swatches with names, wrapped over as many rows as needed, and the depth scale."""
    from PIL import Image, ImageDraw

    font = _font(12)
    rows: list[list[tuple[str, tuple]]] = [[]]
    x = 8
    for name, col in entries:
        w = 18 + int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(name, font=font)) + 14
        if x + w > width - 8 and rows[-1]:
            rows.append([])
            x = 8
        rows[-1].append((name, col))
        x += w
    h = 22 * len(rows) + 30
    im = Image.new("RGB", (width, h), (250, 250, 250))
    dr = ImageDraw.Draw(im)
    for r, row in enumerate(rows):
        x = 8
        for name, col in row:
            y = 5 + 22 * r
            dr.rectangle([x, y, x + 14, y + 14], fill=tuple(int(c) for c in col), outline=(0, 0, 0))
            dr.text((x + 18, y), name, fill=(0, 0, 0), font=font)
            x += 18 + int(dr.textlength(name, font=font)) + 14
    # depth colour bar
    y = 22 * len(rows) + 8
    bar = colorize_depth(np.linspace(1e-3, vmax, 200, dtype=np.float32)[None].repeat(12, 0), vmax=vmax)
    im.paste(Image.fromarray(bar), (110, y))
    dr.text((8, y - 1), "depth (near-far)", fill=(0, 0, 0), font=font)
    dr.text((316, y - 1), f"0 - {vmax:.1f} m; black: no depth", fill=(0, 0, 0), font=font)
    return np.asarray(im)


def scene_preview(frame: Frame, scene: SceneModel, gt: SceneModel | None = None, *,
                  panel_width: int = PANEL_WIDTH) -> np.ndarray:
    """A captioned contact sheet of a parse, with a colour legend.

    Row 1: input RGB, observed depth, model depth (one colour scale).
    Row 2: model labels from the camera, the complete model from above, and
    from behind and above the camera (ceiling hidden, observed points grey,
    camera red). With ``gt``: a third row of the ground truth's labels and
    layout depth. Below: the legend of the label / category colours present.

    Returns
    -------
    (H, W, 3) uint8
    """
    pw = int(panel_width)
    ph = int(round(pw * frame.camera.height / frame.camera.width))
    r = render(scene, frame.camera)
    valid = frame.depth[frame.depth > 0]
    vmax = max(1.0, float(np.percentile(valid, 99))) if valid.size else 1.0
    cats = {int(o.id): o.category for o in scene.objects}
    views = model_views(frame, scene, width=pw, height=ph)
    n_floor = sum(s.name == "floor" for s in scene.layouts)
    hgt = scene.room_transform()[1, 3]
    top = [(frame.rgb, f"input RGB ({frame.camera.width}x{frame.camera.height})"),
           (colorize_depth(frame.depth, vmax=vmax), f"observed depth ({np.mean(frame.depth > 0):.0%} valid)"),
           (colorize_depth(r.depth, vmax=vmax), "model depth (same scale)")]
    bottom = [(colorize_labels(r.layout, r.instance, categories=cats),
               f"model labels: {len(scene.layouts)} surfaces, {len(scene.objects)} objects"),
              (views["top"], "complete model from above (grey: observed)"),
              (views["oblique"], "from behind the camera" + (f" (camera {hgt:.2f} m up)" if n_floor else
                                                             " (no floor found)"))]
    rows = [top, bottom]
    if gt is not None:
        g = render(gt, frame.camera)
        gcats = {int(o.id): o.category for o in gt.objects}
        rows.append([(colorize_labels(g.layout, g.instance, categories=gcats), "ground-truth labels"),
                     (colorize_depth(render(gt, frame.camera, what="layout").depth, vmax=vmax),
                      "ground-truth layout depth"),
                     (np.full((ph, pw, 3), 250, np.uint8), "")])
    sheet = np.concatenate([np.concatenate([_captioned(_resize(im, pw, ph), cap) for im, cap in row], 1)
                            for row in rows], 0)
    present = sorted({s.label for s in scene.layouts} | ({s.label for s in gt.layouts} if gt else set()))
    entries = [(LAYOUT_NAMES[k].replace("_", " "), tuple(LAYOUT_COLOURS[k])) for k in present]
    cat_names = sorted({o.category for o in scene.objects} | ({o.category for o in gt.objects} if gt else set()))
    entries += [(c, category_colour(c)) for c in cat_names]
    entries += [("observed points", tuple(int(x) for x in _POINT_GREY)), ("camera", (220, 30, 30))]
    return np.concatenate([sheet, _legend(sheet.shape[1], entries, vmax)], 0)
