"""The SynthRooms sensor: RGB shading and a Kinect v1 depth model.

RGB: per-part albedo with procedural 3D textures, Lambertian shading under
a ceiling light (with cast shadows), ambient light, a little specularity,
auto-exposure, vignetting, blur and sensor noise.

Depth (Kinect v1 structured light, after Khoshelham & Elberink 2012 and
Nguyen et al. 2012): depth is measured as disparity ``δ = f·b / z`` in
1/8-pixel steps, so the error grows with depth²:

- disparity noise: i.i.d. plus a spatially correlated component, then
  quantisation to 1/8 px (σ_z ≈ 0.0017·z² m at the defaults);
- calibration error (synthrooms/8): NYU converted every Kinect's disparity to
  depth with one fixed formula, so each sensor (and each recording) is off by a
  disparity offset plus a smooth low-order distortion across the image
  (Smisek et al. 2011, Herrera et al. 2012): a depth error growing with z²
  that keeps planes planar but not exactly where they are
  (:func:`calibration_field`);
- dropout: projector shadows (ray-cast from the projector, 7.5 cm to the
  right of the camera: bands beside depth edges), ragged depth edges,
  oblique surfaces (incidence > ~70°), dark/specular surfaces (screens,
  black plastic), far surfaces (rising from 4 m), outside 0.5–10 m;
- steep disparity (synthrooms/9): the Kinect matches the projected pattern in
  a window of about 9×9 px, which fails where the disparity changes by more
  than about 2-3 px across it. On a plane ``n·X = c`` the disparity's image
  gradient is ``b·|n_xy| / |c|`` px per px whatever the resolution: surfaces
  that pass close to the camera's centre and are seen edge-on (the side of a
  wardrobe a little beside the camera, a top just below eye level) lose their
  depth, a floor seen at the same incidence far away keeps it. Calibrated on
  the real Kinect v1 frames of the shared data (Kinect v1 office, TUM desk):
  0.2-0.3 % of their smooth measured pixels have a gradient above 0.25 px/px,
  0.05 % above 0.3 and none above 0.35;
- openings: glass gives no return, what lies behind a window is far.

The filled depth imitates NYU's ``depths`` (their colourisation fill of
``rawDepths``): missing pixels are inpainted from their neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from ..camera import Camera
from ..threads import native_threads, raycasting_scene

__all__ = ["KinectModel", "RayHits", "cast", "occluded", "calibration_field", "disparity_gradient", "kinect_depth",
           "fill_depth", "value_noise", "texture", "shade_rgb"]


@dataclass(frozen=True)
class KinectModel:
    """Parameters of the Kinect v1 depth model (disparities in 640-px units)."""

    baseline: float = 0.075          # m, projector to IR camera
    focal: float = 580.0             # px, IR camera at 640×480
    sigma_disp: float = 0.03         # px, i.i.d. disparity noise
    sigma_disp_smooth: float = 0.06  # px, spatially correlated disparity noise
    smooth_px: float = 4.0           # px (at 640), correlation length of that noise
    quant: float = 1.0 / 8.0         # px, disparity quantisation step
    min_depth: float = 0.5           # m
    max_depth: float = 10.0          # m
    edge_jump: float = 0.04          # relative depth jump that marks a depth edge
    edge_drop: float = 0.45          # dropout probability on depth-edge pixels
    oblique_deg: tuple[float, float] = (78.0, 89.0)  # incidence where dropout rises 0 -> 1
    dark_lum: float = 0.07           # albedo luminance below which dropout rises
    far: tuple[float, float] = (4.0, 8.5)           # depth where dropout rises 0 -> far_max
    far_max: float = 0.85
    blob_px: float = 2.0             # px (at 640), spatial scale of dropout blobs
    far_blob_px: float = 0.0         # px (at 640), scale of the far / dark dropout blobs (0: blob_px)
    border_px: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    # px (at 640): the invalid band at the left border drawn in [0, 1], at the right in [2, 3]
    # (the IR camera's and the colour camera's views do not overlap there)
    offset_sd: float = 0.0           # px, sd of the per-frame disparity offset (calibration error)
    distortion_sd: float = 0.0       # px, sd of each low-order disparity distortion term
    steep: tuple[float, float] = (0.0, 0.0)
    # px per px: the disparity gradient where dropout rises 0 -> 1 ((0, 0): none)

    def __post_init__(self):
        g0, g1 = (float(g) for g in self.steep)
        if (g0, g1) != (0.0, 0.0) and not 0.0 <= g0 < g1:
            raise ValueError(f"KinectModel.steep must be (0, 0) (no steep-disparity dropout) or (start, end) "
                             f"px per px with 0 <= start < end, got {self.steep!r}")

    @classmethod
    def for_version(cls, version: str) -> "KinectModel":
        """The sensor of a generator version (synthrooms/3: the defaults).

        synthrooms/4 (compared with real Kinect v1 frames): dropout on far
        and dark surfaces in coherent blobs (not salt and pepper on lit
        walls), dropout on dark surfaces from a higher albedo, far dropout
        from 4.5 m, and the invalid band at the left and right borders.
        synthrooms/6: dark surfaces drop out from a higher albedo luminance (0.25).
        synthrooms/8: the calibration error of :func:`calibration_field` (offset sd 0.15 px,
        distortion terms 0.04 px: about 1 % of the depth at 3 m).
        synthrooms/9: dropout where the disparity is steep (:func:`disparity_gradient`, rising
        from 0.25 to 0.4 px per px).
        """
        if version == "synthrooms/3":
            return cls()
        if version in ("synthrooms/4", "synthrooms/5"):
            return cls(dark_lum=0.12, far=(4.5, 9.0), far_max=0.9, far_blob_px=10.0,
                       border_px=(8.0, 36.0, 0.0, 14.0))
        # synthrooms/6: dark wood, dark paint and black plastic drop out in patches (the real
        # Kinect v1 frames lose most of a dark bookshelf), not only near-black surfaces
        v6 = cls(dark_lum=0.25, far=(4.5, 9.0), far_max=0.9, far_blob_px=10.0,
                 border_px=(8.0, 36.0, 0.0, 14.0))
        if version in ("synthrooms/6", "synthrooms/7"):
            return v6
        v8 = replace(v6, offset_sd=0.15, distortion_sd=0.04)
        if version == "synthrooms/8":
            return v8
        return replace(v8, steep=(0.25, 0.4))


@dataclass
class RayHits:
    """Per-pixel first hits of camera rays (camera frame)."""

    depth: np.ndarray      # (H, W) float32 z-depth, 0 = miss
    mesh: np.ndarray       # (H, W) int64 mesh index, -1 = miss
    prim: np.ndarray       # (H, W) int64 triangle index within the mesh
    normal: np.ndarray     # (H, W, 3) float32 unit normal facing the camera
    points: np.ndarray     # (H, W, 3) float32 hit points


class _Scene:
    def __init__(self, meshes):
        import open3d as o3d

        self.o3d = o3d
        self.scene = raycasting_scene()
        self.lut = {}
        for k, (v, f) in enumerate(meshes):
            if len(f) == 0:
                continue
            g = self.scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(v, np.float32)),
                                         o3d.core.Tensor(np.ascontiguousarray(f, np.uint32)))
            self.lut[int(g)] = k

    def cast(self, origins: np.ndarray, dirs: np.ndarray):
        rays = np.concatenate([origins, dirs], -1).reshape(-1, 6).astype(np.float32)
        ans = self.scene.cast_rays(self.o3d.core.Tensor(rays), nthreads=native_threads())
        return {k: ans[k].numpy() for k in ("t_hit", "geometry_ids", "primitive_ids", "primitive_normals")}


def cast(meshes, camera: Camera) -> tuple[RayHits, "_Scene"]:
    """Cast every pixel's ray against camera-frame meshes ``[(V, F), ...]``."""
    sc = _Scene(meshes)
    dirs = camera.rays()
    H, W = camera.shape
    a = sc.cast(np.zeros_like(dirs), dirs)
    t = a["t_hit"].reshape(H, W)
    g = a["geometry_ids"].reshape(H, W).astype(np.int64)
    hit = np.isfinite(t)
    lut = np.full(max(sc.lut, default=0) + 2, -1, np.int64)
    for gid, k in sc.lut.items():
        lut[gid] = k
    mesh = np.where(hit, lut[np.clip(g, 0, len(lut) - 1)], -1)
    n = a["primitive_normals"].reshape(H, W, 3)
    flip = np.sum(n * dirs, -1) > 0
    n = np.where(flip[..., None], -n, n)
    depth = np.where(hit, t, 0).astype(np.float32)
    pts = dirs * depth[..., None]
    prim = np.where(hit, a["primitive_ids"].reshape(H, W).astype(np.int64), -1)
    return RayHits(depth, mesh, prim, n.astype(np.float32), pts.astype(np.float32)), sc


def occluded(scene: "_Scene", points: np.ndarray, source: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Whether the segment from ``source`` (3,) to each point (H, W, 3) is blocked."""
    H, W = valid.shape
    d = points - source
    o = np.broadcast_to(source.astype(np.float32), d.shape)
    a = scene.cast(o.reshape(-1, 3), d.reshape(-1, 3))
    t = a["t_hit"].reshape(H, W)
    return valid & (t < 1.0 - 1e-3)


def _smooth_noise(rng: np.random.Generator, shape, sigma_px: float) -> np.ndarray:
    """Unit-variance Gaussian random field with correlation length ``sigma_px``."""
    f = ndimage.gaussian_filter(rng.standard_normal(shape), max(sigma_px, 1e-3), mode="wrap")
    s = f.std()
    return f / s if s > 0 else f


def _depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    z = np.where(depth > 0, depth, 0)
    mx = ndimage.maximum_filter(z, 3)
    zz = np.where(depth > 0, depth, np.inf)
    mn = ndimage.minimum_filter(zz, 3)
    return (depth > 0) & ((mx - mn) > jump * np.maximum(depth, 1e-6))


def calibration_field(rng: np.random.Generator, shape: tuple[int, int],
                      model: KinectModel) -> tuple[np.ndarray, dict]:
    """A Kinect's disparity calibration error over the image (px, 640-px units).

    ``o + a·x + b·y + c·(x² + y² − 2/3)`` with ``x, y`` in [−1, 1] across the
    image, ``o ~ N(0, offset_sd)`` and ``a, b, c ~ N(0, distortion_sd)``. Added
    to the disparity before the noise, it moves a surface at depth z by about
    ``−z²·field / (f·b)``: 3.1 cm at 3 m and 8.6 cm at 5 m for 0.15 px. A constant offset maps
    planes to planes; the distortion bends them a little.

    Returns
    -------
    field : (H, W) float64, px
    terms : dict with ``offset``, ``tilt_x``, ``tilt_y``, ``radial`` (px)
    """
    o = float(rng.normal(0.0, model.offset_sd)) if model.offset_sd > 0 else 0.0
    a, b, c = (rng.normal(0.0, model.distortion_sd, 3) if model.distortion_sd > 0 else np.zeros(3))
    H, W = shape
    y = (np.arange(H) + 0.5) / H * 2.0 - 1.0
    x = (np.arange(W) + 0.5) / W * 2.0 - 1.0
    field = o + a * x[None, :] + b * y[:, None] + c * (x[None, :] ** 2 + y[:, None] ** 2 - 2.0 / 3.0)
    return field, {"offset": o, "tilt_x": float(a), "tilt_y": float(b), "radial": float(c)}


def disparity_gradient(depth: np.ndarray, normals: np.ndarray, camera: Camera,
                       baseline: float = 0.075) -> np.ndarray:
    """The image gradient of the Kinect's disparity on each pixel's surface.

    On a plane ``n·X = c`` the disparity ``f·b / z`` is linear in the pixel
    coordinates with gradient ``b·(n_x, n_y) / c``: the magnitude is in pixels of
    disparity per pixel, the same at every image resolution.

    Parameters
    ----------
    depth : (H, W) float, metres, z-depth (0 = no surface)
    normals : (H, W, 3) float, unit, camera frame
    camera : Camera
    baseline : float, m, projector to IR camera

    Returns
    -------
    (H, W) float64, px per px (0 where there is no surface)
    """
    n = np.asarray(normals, np.float64)
    X = camera.rays().astype(np.float64) * np.asarray(depth, np.float64)[..., None]
    c = np.abs(np.sum(n * X, -1))
    g = baseline * np.hypot(n[..., 0], n[..., 1]) / np.maximum(c, 1e-9)
    return np.where(np.asarray(depth) > 0, g, 0.0)


def kinect_depth(depth: np.ndarray, normals: np.ndarray, albedo_lum: np.ndarray,
                 shadow: np.ndarray, camera: Camera, rng: np.random.Generator,
                 model: KinectModel = KinectModel(), calibration: np.ndarray | None = None) -> np.ndarray:
    """Apply the Kinect v1 model to true depth.

    Parameters
    ----------
    depth : (H, W) float32, metres, true z-depth (0 = no surface)
    normals : (H, W, 3) float, unit, camera frame
    albedo_lum : (H, W) float, surface albedo luminance in [0, 1] (IR reflectance proxy);
        values < 0 mark specular/black screens (always weak)
    shadow : (H, W) bool, pixels the projector cannot see
    camera : Camera (its width sets the pixel scale of the model)
    rng : numpy.random.Generator
    calibration : (H, W) float, optional, px: the sensor's disparity calibration error
        (:func:`calibration_field`), added before the noise

    Returns
    -------
    raw : (H, W) float32, metres, 0 = missing
    """
    rng = np.random.default_rng(rng)
    H, W = depth.shape
    scale = camera.width / 640.0
    valid = depth > 0
    z = np.where(valid, depth, 1.0).astype(np.float64)
    fb = model.focal * model.baseline
    disp = fb / z
    if calibration is not None:
        disp = disp + calibration
    disp = disp + model.sigma_disp * rng.standard_normal((H, W)) \
        + model.sigma_disp_smooth * _smooth_noise(rng, (H, W), model.smooth_px * scale)
    disp = np.round(disp / model.quant) * model.quant
    zn = np.where(disp > 0, fb / np.maximum(disp, 1e-9), 0.0)
    # dropout probability
    rays = camera.rays()
    rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    cosi = np.abs(np.sum(normals * rays, -1))
    inc = np.rad2deg(np.arccos(np.clip(cosi, 0, 1)))
    a0, a1 = model.oblique_deg
    p = np.clip((inc - a0) / (a1 - a0), 0, 1) ** 1.5
    g0, g1 = model.steep
    if g1 > g0:
        grad = disparity_gradient(depth, normals, camera, model.baseline)
        p = np.maximum(p, np.clip((grad - g0) / (g1 - g0), 0, 1))
    lum = np.asarray(albedo_lum, float)
    p_dark = np.where(lum < 0, 0.9, np.clip(1 - lum / model.dark_lum, 0, 1) * 0.9)
    f0, f1 = model.far
    p_far = model.far_max * np.clip((z - f0) / (f1 - f0), 0, 1)
    if model.far_blob_px > 0:
        # far and dark surfaces drop out in coherent patches (dark ones with a little speckle);
        # black screens stay speckled
        from scipy.special import ndtr
        p_patch = np.maximum(np.where(lum < 0, 0.0, p_dark), p_far)
        v = ndimage.gaussian_filter(rng.random((H, W)), model.far_blob_px * scale + 0.3)
        v = (v - v.mean()) / max(v.std(), 1e-9)
        coherent = ndtr(v) < p_patch
        p = np.maximum(p, np.where(lum < 0, p_dark, 0.25 * np.where(lum < model.dark_lum, p_dark, 0.0)))
    else:
        coherent = np.zeros((H, W), bool)
        p = np.maximum(p, p_dark)
        p = np.maximum(p, p_far)
    edges = _depth_edges(depth, model.edge_jump)
    edges = edges | (ndimage.binary_dilation(edges) & (rng.random((H, W)) < 0.3))
    p = np.where(edges, np.maximum(p, model.edge_drop), p)
    # spatially coherent dropout: threshold a smooth uniform field
    u = ndimage.gaussian_filter(rng.random((H, W)), model.blob_px * scale + 0.3)
    u = (u - u.mean()) / max(u.std(), 1e-9)
    from scipy.special import ndtr
    drop = (ndtr(u) < p) | coherent
    if any(model.border_px):
        left = int(round(rng.uniform(*model.border_px[:2]) * scale))
        right = int(round(rng.uniform(*model.border_px[2:]) * scale))
        drop[:, :left] = True
        if right:
            drop[:, W - right:] = True
    raw = np.where(valid & ~shadow & ~drop, zn, 0.0)
    raw[(raw < model.min_depth) | (raw > model.max_depth)] = 0.0
    return raw.astype(np.float32)


def _guided_nearest(raw: np.ndarray, miss: np.ndarray, guide: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest measured depth within the same guide segment, and the distance to it (inf: none)."""
    nn = np.zeros(raw.shape, np.float64)
    dist = np.full(raw.shape, np.inf)
    for k in np.unique(guide[miss & (guide >= 0)]):
        seg = guide == k
        rows, cols = np.nonzero(seg)
        sl = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        s, m = seg[sl], miss[sl] & seg[sl]
        meas = s & ~m
        if not meas.any():
            continue
        d, (ii, jj) = ndimage.distance_transform_edt(~meas, return_indices=True)
        sub_nn = raw[sl][ii, jj]
        nn[sl][m] = sub_nn[m]
        dist[sl][m] = d[m]
    return nn, dist


def fill_depth(raw: np.ndarray, guide: np.ndarray | None = None) -> np.ndarray:
    """Fill missing depth (NYU's filled ``depths`` analogue).

    Every missing pixel first takes the depth of its nearest measured pixel;
    the holes are then smoothed by normalised Gaussian convolution whose
    width grows with the hole size, so large holes (windows, shadows) are
    bridged smoothly by the neighbouring surfaces as NYU's colourisation fill
    does, while measured pixels keep their values.

    Parameters
    ----------
    raw : (H, W) float32, metres, 0 = missing
    guide : (H, W) int, optional, segment ids (-1 = none). NYU's fill
        (Levin et al.'s colourisation) propagates depth between pixels of
        similar colour, i.e. not across the colour edges at the outlines of
        objects: with a guide, a missing pixel takes the nearest measured
        depth of its own segment (when that segment has any), and the
        smoothing only mixes depths of one segment.

    Returns
    -------
    filled : (H, W) float32, metres, > 0 everywhere if any depth was measured
    """
    raw = np.asarray(raw, np.float32)
    miss = ~(raw > 0)
    if not miss.any() or miss.all():
        return raw.copy()
    dist, idx = ndimage.distance_transform_edt(miss, return_indices=True)
    nn = raw[idx[0], idx[1]].astype(np.float64)
    if guide is not None:
        guide = np.asarray(guide)
        if guide.shape != raw.shape:
            raise ValueError(f"fill_depth: guide must be {raw.shape} like the depth, got {guide.shape}")
        gnn, gdist = _guided_nearest(raw, miss, guide)
        own = np.isfinite(gdist)
        nn = np.where(own, gnn, nn)
        dist = np.where(own, gdist, dist)
        out = nn.copy()
        for sigma in (1.0, 3.0, 8.0):
            band = miss & (dist > sigma / 2)
            if not band.any():
                break
            sm = _segment_smooth(nn, guide, band, sigma)
            out = np.where(band, sm, out)
        return np.where(miss, out, raw).astype(np.float32)
    out = nn.copy()
    for sigma in (1.0, 3.0, 8.0):
        band = miss & (dist > sigma / 2)
        if not band.any():
            break
        sm = ndimage.gaussian_filter(nn, sigma)
        out = np.where(band, sm, out)
    out = np.where(miss, out, raw)
    return out.astype(np.float32)


def _segment_smooth(values: np.ndarray, guide: np.ndarray, where: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of ``values`` that mixes only pixels of one guide segment, at ``where``."""
    out = values.copy()
    pad = int(np.ceil(3 * sigma))
    H, W = values.shape
    for k in np.unique(guide[where]):
        seg = guide == k
        m = where & seg
        rows, cols = np.nonzero(m)
        sl = (slice(max(rows.min() - pad, 0), min(rows.max() + pad + 1, H)),
              slice(max(cols.min() - pad, 0), min(cols.max() + pad + 1, W)))
        w = seg[sl].astype(np.float64)
        num = ndimage.gaussian_filter(values[sl] * w, sigma)
        den = ndimage.gaussian_filter(w, sigma)
        sub = np.where(den > 1e-6, num / np.maximum(den, 1e-12), values[sl])
        out[sl][m[sl]] = sub[m[sl]]
    return out


# -- RGB ----------------------------------------------------------------------------

def value_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 3D value noise in [0, 1] at (N, 3) points (unit lattice)."""
    p = np.asarray(p, np.float64)
    i = np.floor(p).astype(np.int64)
    f = p - i
    f = f * f * (3 - 2 * f)
    out = np.zeros(len(p))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                h = ((i[:, 0] + dx) * 73856093) ^ ((i[:, 1] + dy) * 19349663) ^ ((i[:, 2] + dz) * 83492791) ^ (seed * 2654435761)
                h = (h ^ (h >> 13)) * 1274126177
                v = ((h ^ (h >> 16)) & 0xFFFF) / 65535.0
                w = (f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1]) * (f[:, 2] if dz else 1 - f[:, 2])
                out += w * v
    return out


def texture(kind: np.ndarray, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Albedo multiplier per point from its texture kind and local coordinates.

    Parameters
    ----------
    kind : (N,) int, texture kind (library.TEX; 10 floor planks, 11 tiles, 12 carpet)
    q : (N, 3) float, metres, object/room frame coordinates of the points
    seed : (N,) int, per-surface seed

    Returns
    -------
    m : (N,) float multiplier around 1, or (N, 3) when colour varies
    """
    n = len(q)
    m = np.ones((n, 3))
    s = int(seed[0]) if n else 0
    coarse = value_noise(q * 4.0, s) - 0.5
    fine = value_noise(q * 45.0, s + 1) - 0.5
    base = 1 + 0.05 * coarse + 0.03 * fine
    m *= base[:, None]
    wood = kind == 1
    if wood.any():
        qq = q[wood]
        g = np.sin(2 * np.pi * (qq[:, 1] * 2 + qq[:, 2] * 3 + 3.0 * value_noise(qq * [1.5, 12, 1.5], s + 2)))
        m[wood] *= (1 + 0.08 * g + 0.05 * (value_noise(qq * [2, 30, 2], s + 3) - 0.5))[:, None]
    fab = kind == 2
    if fab.any():
        m[fab] *= (1 + 0.12 * (value_noise(q[fab] * 90.0, s + 4) - 0.5))[:, None]
    paper = kind == 5
    if paper.any():  # prints and pictures: colourful blotches
        qq = q[paper]
        c = np.stack([value_noise(qq * 9.0, s + 5 + k) for k in range(3)], -1)
        m[paper] = 0.55 + 0.9 * c
    planks = kind == 10
    if planks.any():
        qq = q[planks]
        w = 0.14 + 0.06 * (s % 3)
        idx = np.floor(qq[:, 0] / w)
        tone = 0.85 + 0.3 * (((idx.astype(np.int64) * 2654435761) & 0xFF) / 255.0)
        seam = np.abs((qq[:, 0] / w) - np.round(qq[:, 0] / w)) * w < 0.004
        g = 1 + 0.07 * np.sin(2 * np.pi * (qq[:, 2] * 1.3 + 4 * value_noise(qq * [10, 1, 0.7], s + 6)))
        m[planks] *= (tone * g * np.where(seam, 0.6, 1.0))[:, None]
    tiles = kind == 11
    if tiles.any():
        qq = q[tiles]
        w = 0.3 + 0.15 * (s % 3)
        dx = np.abs(qq[:, 0] / w - np.round(qq[:, 0] / w)) * w
        dz = np.abs(qq[:, 2] / w - np.round(qq[:, 2] / w)) * w
        m[tiles] *= np.where((dx < 0.004) | (dz < 0.004), 0.7, 1.0)[:, None]
    carpet = kind == 12
    if carpet.any():
        m[carpet] *= (1 + 0.18 * (value_noise(q[carpet] * 120.0, s + 7) - 0.5)
                      + 0.08 * (value_noise(q[carpet] * 6.0, s + 8) - 0.5))[:, None]
    return m


def shade_rgb(albedo: np.ndarray, normals: np.ndarray, points: np.ndarray, hit: np.ndarray,
              glossy: np.ndarray, lights: list[tuple[np.ndarray, float]], shadows: list[np.ndarray],
              rng: np.random.Generator, *, ambient: float = 0.35) -> np.ndarray:
    """Lambertian shading plus a weak specular term; returns (H, W, 3) uint8.

    Parameters
    ----------
    albedo : (H, W, 3) float in [0, 1] (sRGB-ish)
    normals, points : (H, W, 3) camera frame
    hit : (H, W) bool, pixels with a surface
    glossy : (H, W) float, specular weight
    lights : [(position (3,) camera frame, intensity)] point lights
    shadows : [(H, W) bool] per light, True where the light is blocked
    """
    lin = albedo ** 2.2
    E = np.full(hit.shape, ambient)
    spec = np.zeros(hit.shape)
    view = -points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-9)
    for (pos, power), sh in zip(lights, shadows):
        L = pos - points
        d2 = np.maximum(np.sum(L * L, -1), 0.25)
        L = L / np.sqrt(d2)[..., None]
        ndl = np.clip(np.sum(normals * L, -1), 0, None)
        vis = np.where(sh, 0.15, 1.0)
        E = E + power * ndl / d2 * vis * 4.0
        hv = L + view
        hv /= np.maximum(np.linalg.norm(hv, axis=-1, keepdims=True), 1e-9)
        spec = spec + power * vis * np.clip(np.sum(normals * hv, -1), 0, None) ** 40 / d2 * 4.0
    img = lin * E[..., None] + 0.25 * (glossy * spec)[..., None]
    # no surface: daylight through glass, brighter than the room (over-exposed like NYU windows)
    lum_hit = np.percentile((lin * E[..., None]).mean(-1)[hit], 60) if hit.any() else 0.2
    sky = np.array([0.92, 0.95, 1.0]) * lum_hit * rng.uniform(4.0, 10.0)
    img = np.where(hit[..., None], img, sky)
    # auto exposure on the median luminance, vignetting, tone curve
    lum = img.mean(-1)
    key = np.percentile(lum[hit], 60) if hit.any() else 1.0
    img = img * (0.22 / max(key, 1e-6))
    H, W = hit.shape
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = ((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (H / 2)) ** 2
    img = img * (1 - 0.18 * r2)[..., None]
    img = img / (1 + img)  # soft shoulder
    img = np.clip(img * 1.6, 0, 1) ** (1 / 2.2)
    tint = 1 + rng.normal(0, 0.03, 3)
    img = img * tint
    sigma = 0.6 * W / 640 + 0.25
    img = ndimage.gaussian_filter(img, (sigma, sigma, 0))
    img = img + rng.normal(0, 0.012, img.shape)
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
