"""Preview images of a frame and a scene model (for eyes, dashboards and the README).

Pure numpy: returns uint8 images; writing PNGs is the caller's business.
"""

from __future__ import annotations

import numpy as np

from .render import render
from .scene import Frame, SceneModel

__all__ = ["colorize_depth", "colorize_labels", "scene_preview"]

_LAYOUT_COLOURS = np.array([[0, 0, 0], [150, 110, 80], [235, 235, 235], [90, 140, 220],
                            [90, 200, 140], [220, 190, 100]], np.uint8)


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


def colorize_labels(layout: np.ndarray, instance: np.ndarray, *, seed: int = 7) -> np.ndarray:
    """Layout labels (1..5) in fixed colours, object instances (≥ 0) in random bright colours."""
    img = _LAYOUT_COLOURS[np.clip(layout, 0, 5)].copy()
    ids = np.unique(instance[instance >= 0])
    rng = np.random.default_rng(seed)
    pal = rng.integers(40, 256, (int(ids.max()) + 1 if len(ids) else 1, 3)).astype(np.uint8)
    obj = instance >= 0
    img[obj] = pal[instance[obj]]
    return img


def scene_preview(frame: Frame, scene: SceneModel, gt: SceneModel | None = None) -> np.ndarray:
    """A 2×2 (or 2×3 with ``gt``) panel.

    Top: RGB, observed depth (, GT labels). Bottom: model depth, model labels
    (, GT layout depth). Depths share one colour scale.

    Returns
    -------
    (2H, kW, 3) uint8
    """
    r = render(scene, frame.camera)
    valid = frame.depth[frame.depth > 0]
    vmax = max(1.0, float(np.percentile(valid, 99))) if valid.size else 1.0
    top = [frame.rgb, colorize_depth(frame.depth, vmax=vmax)]
    bottom = [colorize_depth(r.depth, vmax=vmax), colorize_labels(r.layout, r.instance)]
    if gt is not None:
        g = render(gt, frame.camera)
        top.append(colorize_labels(g.layout, g.instance))
        bottom.append(colorize_depth(render(gt, frame.camera, what="layout").depth, vmax=vmax))
    return np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0)
