"""Per-image pictures of the drill-down pages, cached in the workspace.

Every picture is cached under ``reports/cache/thumbs/<key>/`` where ``key`` names
what it shows: the dataset image (its dataset, id and write time) for the input and
ground-truth panels, plus the composition stage output's key for the model's
panels. A rebuild after a run that recomputed nothing re-reads PNGs instead of
rendering; a recomputed stage has a new key, hence new pictures.

Depth panels of one image share one range (the perceptual ``viridis`` map, near =
dark); signed errors use the diverging ``RdBu_r`` map, symmetric about 0, one
range for both error panels.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from scenelib.config import stable_hash

__all__ = ["StageView", "Panel", "image_panels", "colour_bar", "DEPTH_CMAP", "ERROR_CMAP", "RENDER_VERSION"]

DEPTH_CMAP = "viridis"
ERROR_CMAP = "RdBu_r"
#: bump when the pictures change, so cached ones are not reused
RENDER_VERSION = "dashboard-images/2"
#: width (pixels) of a panel
PANEL_WIDTH = 320
_CACHE = "reports/cache/thumbs"
_MISSING = np.array([40, 40, 40], np.uint8)


@dataclass
class StageView:
    """The completion marker of one stage output, and a way to read it."""

    key: str
    status: str
    message: str
    seconds: float
    _output: Any

    def read(self) -> tuple[dict, dict]:
        return self._output.read()


def _stage_output(ws, run_id: str, image_id: str, stage: str) -> StageView | None:
    """One stage output of one image in one run, or ``None`` if it was never (completely) written.

    The one place the report reads stage outputs from.
    """
    from storage.errors import CorruptEntry, EntryNotFound

    try:
        out = ws.stage(run_id, image_id, stage)
        m = out.marker()
    except (EntryNotFound, CorruptEntry, ValueError, OSError):
        return None
    if not m:
        return None
    return StageView(key=str(m.get("key", "")), status=str(m.get("status", "")), message=str(m.get("message", "")),
                     seconds=float(m.get("seconds") or 0.0), _output=out)


@dataclass
class Panel:
    """One picture of an image page: a unique name, a way to get its PNG bytes (``None``: not
    computed) and its caption."""

    kind: str
    caption: str
    name: str | None
    load: Callable[[], bytes] | None
    note: str = ""


# --------------------------------------------------------------------------- colouring
def _cmap(name: str, t: np.ndarray) -> np.ndarray:
    import matplotlib

    rgba = matplotlib.colormaps[name](np.clip(t, 0, 1))
    return (rgba[..., :3] * 255).astype(np.uint8)


def _depth_image(d: np.ndarray, vmax: float) -> np.ndarray:
    img = _cmap(DEPTH_CMAP, np.asarray(d, np.float32) / vmax)
    img[~(d > 0)] = _MISSING
    return img


def _error_image(err: np.ndarray, emax: float) -> np.ndarray:
    img = _cmap(ERROR_CMAP, 0.5 + 0.5 * np.asarray(err, np.float32) / emax)
    img[~np.isfinite(err)] = _MISSING
    return img


def _layout_image(layout: np.ndarray) -> np.ndarray:
    from scenelib.scene import LAYOUT_COLOURS

    return LAYOUT_COLOURS[np.clip(layout, 0, 5)]


def _instance_image(instances: np.ndarray, none: int) -> np.ndarray:
    """Instances in fixed pseudo-random colours (id-seeded), ``none`` pixels dark."""
    ids = np.asarray(instances)
    rng = np.random.default_rng(7)
    top = int(ids.max()) + 1 if ids.size and ids.max() >= 0 else 1
    pal = rng.integers(60, 256, (max(top, 1), 3)).astype(np.uint8)
    img = np.empty(ids.shape + (3,), np.uint8)
    img[:] = _MISSING
    m = (ids != none) & (ids >= 0)
    img[m] = pal[ids[m]]
    return img


def colour_bar(name: str, width: int = 256, height: int = 12) -> bytes:
    """A horizontal colour bar of ``name`` as PNG bytes."""
    t = np.linspace(0, 1, width)[None].repeat(height, 0)
    return _png(_cmap(name, t), resize=False)


def _png(img: np.ndarray, *, resize: bool = True) -> bytes:
    from PIL import Image

    im = Image.fromarray(np.ascontiguousarray(img))
    if resize and im.width > PANEL_WIDTH:
        im = im.resize((PANEL_WIDTH, round(im.height * PANEL_WIDTH / im.width)), Image.NEAREST)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


# --------------------------------------------------------------------------- cache
class _Cache:
    """One cache entry: PNG files and ``meta.json`` (written last, listing the files)."""

    def __init__(self, ws, key: str) -> None:
        self.fs = ws.fs
        self.key = key
        self.dir = f"{ws.root}/{_CACHE}/{key}"

    def _loader(self, name: str) -> Callable[[], bytes]:
        def load() -> bytes:
            with self.fs.open(f"{self.dir}/{name}", "rb") as fh:
                return fh.read()
        return load

    def get(self) -> tuple[dict, dict[str, Callable[[], bytes]]] | None:
        """``(meta, {file: loader})`` of a complete entry, or ``None``."""
        try:
            with self.fs.open(f"{self.dir}/meta.json", "r") as fh:
                meta = json.load(fh)
        except (FileNotFoundError, json.JSONDecodeError):
            return None
        return meta, {n: self._loader(n) for n in meta.get("files", [])}

    def put(self, files: dict[str, bytes], meta: dict) -> tuple[dict, dict[str, Callable[[], bytes]]]:
        self.fs.makedirs(self.dir, exist_ok=True)
        for n, b in files.items():
            with self.fs.open(f"{self.dir}/{n}", "wb") as fh:
                fh.write(b)
        meta = {**meta, "files": sorted(files)}
        with self.fs.open(f"{self.dir}/meta.json", "w") as fh:   # last: marks the entry complete
            json.dump(meta, fh)
        return meta, {n: (lambda b=b: b) for n, b in files.items()}


_MODEL = ["labels.png", "layout_depth.png", "layout_err.png", "depth.png", "depth_err.png", "instances.png",
          "top.png", "oblique.png"]


def _input_pictures(frame, gt) -> tuple[dict[str, bytes], dict, np.ndarray | None]:
    """The input panels, their metadata and the GT layout depth (None without GT; reused by
    :func:`_model_pictures`, not cached)."""
    from scenelib.render import render

    obs = frame.depth
    files: dict[str, bytes] = {"rgb.png": _png(frame.rgb)}
    ref = [obs[obs > 0]]
    gt_layout = None
    if gt is not None:
        gt_layout = render(gt, frame.camera, what="layout")
        ref.append(gt_layout.depth[gt_layout.depth > 0])
    # one range for every depth panel: up to the far end of the observed depth and of the GT room
    vmax = max([1.0] + [float(np.percentile(r, 99)) for r in ref if r.size])
    files["depth.png"] = _png(_depth_image(obs, vmax))
    meta: dict[str, Any] = {"vmax": vmax, "has_gt": gt is not None, "shape": list(obs.shape),
                            "valid_depth": float(np.mean(obs > 0))}
    if gt_layout is not None:
        files["gt_labels.png"] = _png(_layout_image(gt_layout.layout))
        files["gt_layout_depth.png"] = _png(_depth_image(gt_layout.depth, vmax))
    inst = frame.instances
    if inst is not None:
        files["gt_instances.png"] = _png(_instance_image(np.asarray(inst, np.int64) - 1, -1))
    return files, meta, None if gt_layout is None else gt_layout.depth


def _model_pictures(frame, gt, scene, vmax: float,
                    gt_depth: np.ndarray | None = None) -> tuple[dict[str, bytes], dict]:
    from scenelib.preview import model_views
    from scenelib.render import render

    lay = render(scene, frame.camera, what="layout")
    full = render(scene, frame.camera, what="both")
    files = {"labels.png": _png(_layout_image(lay.layout)),
             "layout_depth.png": _png(_depth_image(lay.depth, vmax)),
             "depth.png": _png(_depth_image(full.depth, vmax)),
             "instances.png": _png(_instance_image(full.instance, -1))}
    obs = frame.depth
    depth_err = np.where((obs > 0) & (full.depth > 0), full.depth - obs, np.nan)
    layout_err = np.full(obs.shape, np.nan, np.float32)
    if gt is not None:
        g = gt_depth if gt_depth is not None else render(gt, frame.camera, what="layout").depth
        layout_err = np.where((g > 0) & (lay.depth > 0), lay.depth - g, np.nan)
    both = np.abs(np.concatenate([depth_err[np.isfinite(depth_err)], layout_err[np.isfinite(layout_err)]]))
    emax = max(0.05, float(np.percentile(both, 98))) if both.size else 0.05
    files["depth_err.png"] = _png(_error_image(depth_err, emax))
    files["layout_err.png"] = _png(_error_image(layout_err, emax))
    h, w = obs.shape
    views = model_views(frame, scene, width=PANEL_WIDTH, height=round(PANEL_WIDTH * h / w))
    files["top.png"] = _png(views["top"])
    files["oblique.png"] = _png(views["oblique"])
    meta = {"emax": emax, "objects": len(scene.objects), "layouts": len(scene.layouts),
            "has_layout_err": gt is not None}
    return files, meta


def image_panels(ws, run_id: str, dataset: str, image_id: str) -> tuple[list[Panel], dict]:
    """The pictures of one image's page and the facts under them (depth range, error range …).

    Rendered once per (dataset image, composition output) and cached; a missing
    or failed composition gives "not computed" model panels.
    """
    from scenelib.scene import SceneModel
    from storage.errors import CorruptEntry, DatasetNotFound, EntryNotFound

    try:
        ds = ws.dataset(dataset)
        version = ds.image_version(image_id)
    except (DatasetNotFound, EntryNotFound, CorruptEntry, ValueError):
        return [Panel("rgb", "input colour", None, None, f"image {image_id} is not in dataset {dataset}")], {}
    in_key = stable_hash([RENDER_VERSION, dataset, image_id, version], 24)
    frame = gt = gt_depth = None
    cache = _Cache(ws, f"in-{in_key}")
    entry = cache.get()
    if entry is None:
        frame, gt = ds.read_frame(image_id), ds.read_gt(image_id)
        files, in_meta, gt_depth = _input_pictures(frame, gt)
        entry = cache.put(files, in_meta)
    meta, inputs = entry
    vmax = float(meta["vmax"])
    facts: dict[str, Any] = {"vmax": vmax, "valid_depth": meta.get("valid_depth")}

    comp = _stage_output(ws, run_id, image_id, "composition")
    model: dict[str, Callable[[], bytes]] | None = None
    mcache: _Cache | None = None
    why = "not computed (no composition output)"
    if comp is not None and comp.status != "ok":
        why = f"not computed (composition {comp.status}: {comp.message})"
    elif comp is not None:
        mcache = _Cache(ws, f"model-{stable_hash([in_key, comp.key], 24)}")
        mentry = mcache.get()
        if mentry is None:
            try:
                _, attrs = comp.read()
                scene = SceneModel.from_dict(attrs["scene"])
            except (EntryNotFound, CorruptEntry, KeyError, ValueError) as e:
                why = f"not computed (composition output unreadable: {e})"
            else:
                if frame is None:
                    frame, gt = ds.read_frame(image_id), ds.read_gt(image_id)
                mentry = mcache.put(*_model_pictures(frame, gt, scene, vmax, gt_depth))
        if mentry is not None:
            mmeta, model = mentry
            facts.update(emax=float(mmeta["emax"]), objects=mmeta["objects"], layouts=mmeta["layouts"],
                         has_layout_err=mmeta.get("has_layout_err"))

    def m(name: str, caption: str, note: str = "") -> Panel:
        if model and name in model and mcache is not None:
            return Panel(name, caption, f"{mcache.key}-{name}", model[name], note)
        return Panel(name, caption, None, None, why)

    def i(name: str, caption: str, note: str = "") -> Panel:
        if name in inputs:
            return Panel(name, caption, f"{cache.key}-{name}", inputs[name], note)
        return Panel(name, caption, None, None, "no ground truth stored")

    panels = [
        i("rgb.png", "input colour"),
        i("depth.png", "input depth", f"{facts['valid_depth']:.0%} of pixels valid"
          if facts.get("valid_depth") is not None else ""),
        m("depth.png", "model depth (same range)"),
        m("depth_err.png", "model − input depth"),
        i("gt_labels.png", "GT layout labels"),
        m("labels.png", "predicted layout labels"),
        i("gt_layout_depth.png", "GT layout depth (same range)"),
        m("layout_depth.png", "predicted layout depth (same range)"),
        m("layout_err.png", "predicted − GT layout depth", "" if facts.get("has_layout_err") else "no GT"),
        i("gt_instances.png", "GT instances"),
        m("instances.png", "model instances"),
        m("top.png", "3D model from above (grey: observed points, red: camera)"),
        m("oblique.png", "3D model from behind and above the camera"),
    ]
    # the model's and the input's pictures share file names: tell them apart
    for p in panels:
        p.kind = ("model-" if p.caption.startswith(("model", "predicted", "3D")) else "input-") + p.kind
    return panels, facts
