"""The scene representation: RGB-D frames and complete 3D scene models.

A :class:`SceneModel` holds layout surfaces (planar polygons with rectangular
holes) and placed objects (meshes with a 4×4 transform), all in the camera
frame (x right, y down, z forward, metres). Its JSON form ``scene3d.scene/1``
is a public contract and keeps that camera frame; its ``room_from_camera``
(3×3) rotates camera-frame vectors into the room frame (x right, y up, z
towards the viewer, walls perpendicular to x or z): ``p_room = R p_cam``.
:meth:`SceneModel.room_transform` adds the translation that puts the floor at
y = 0, and the glTF / PLY exports are written in that room frame (glTF's
y-up convention), the camera as a glTF camera node at its pose.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from .camera import Camera

__all__ = [
    "LAYOUT_COLOURS",
    "LAYOUT_LABELS",
    "LAYOUT_NAMES",
    "SCENE_FORMAT",
    "Frame",
    "LayoutSurface",
    "SceneObject",
    "SceneModel",
    "category_colour",
    "triangulate_surface",
]

SCENE_FORMAT = "scene3d.scene/1"
#: Layout label ints; 0 is none / opening.
LAYOUT_LABELS = {"floor": 1, "ceiling": 2, "left_wall": 3, "right_wall": 4, "front_wall": 5}
LAYOUT_NAMES = {v: k for k, v in LAYOUT_LABELS.items()}
#: Display colour (RGB uint8) of each layout label, index = label (0: none); glTF materials and previews.
LAYOUT_COLOURS = np.array([[0, 0, 0], [150, 110, 80], [235, 235, 235], [90, 140, 220],
                           [90, 200, 140], [220, 190, 100]], np.uint8)


def category_colour(category: str) -> tuple[int, int, int]:
    """A fixed, bright display colour of an object category (the same in every file and preview)."""
    import colorsys
    import hashlib

    h = int(hashlib.sha1(category.encode("utf-8")).hexdigest()[:8], 16)
    r, g, b = colorsys.hsv_to_rgb((h % 360) / 360.0, 0.55 + 0.3 * ((h >> 9) % 100) / 100, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def _glb_split(data: bytes) -> tuple[dict, bytes]:
    """The JSON and BIN chunks of a glTF binary."""
    import struct

    magic, _, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError("not a glTF binary")
    off, tree, binary = 12, None, b""
    while off < length:
        n, kind = struct.unpack_from("<I4s", data, off)
        chunk = data[off + 8: off + 8 + n]
        if kind == b"JSON":
            tree = json.loads(chunk)
        elif kind == b"BIN\x00":
            binary = bytes(chunk)
        off += 8 + n
    return tree, binary


def _glb_join(tree: dict, binary: bytes) -> bytes:
    """A glTF binary of a JSON tree and a BIN chunk (chunks padded to 4 bytes)."""
    import struct

    js = json.dumps(tree, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    binary = binary + b"\x00" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(js), b"JSON") + js
    if binary:
        chunks += struct.pack("<I4s", len(binary), b"BIN\x00") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


@dataclass
class Frame:
    """One RGB-D image with its optional annotations.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres, 0 = missing (filled depth where available)
    camera : Camera
    depth_raw : (H, W) float32, optional, the sensor's unfilled depth
    labels : (H, W) int32, optional, category id per pixel (0 = unlabelled)
    instances : (H, W) int32, optional, instance id per pixel (0 = none)
    image_id : str
    gravity : (3,) float, optional, an accelerometer "up" direction in the
        camera frame, used as a prior by pre-processing.
    """

    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    depth_raw: np.ndarray | None = None
    labels: np.ndarray | None = None
    instances: np.ndarray | None = None
    image_id: str = ""
    gravity: np.ndarray | None = None

    def __post_init__(self) -> None:
        name = f"frame {self.image_id!r}" if self.image_id else "frame"
        rgb = np.asanyarray(self.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"{name}: rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        depth = np.asanyarray(self.depth)
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"{name}: depth must be (H, W) float metres, got {depth.shape} {depth.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"{name}: depth {depth.shape} and rgb {rgb.shape[:2]} differ in size")
        if depth.shape != self.camera.shape:
            raise ValueError(f"{name}: image {depth.shape} does not match camera {self.camera.shape}")
        self.depth = depth.astype(np.float32, copy=False)
        for attr in ("depth_raw", "labels", "instances"):
            a = getattr(self, attr)
            if a is not None:
                a = np.asanyarray(a)
                if a.shape != depth.shape:
                    raise ValueError(f"{name}: {attr} must be {depth.shape}, got {a.shape}")
                setattr(self, attr, a)
        if self.depth_raw is not None:
            self.depth_raw = self.depth_raw.astype(np.float32, copy=False)

    def validate_depth(self) -> None:
        """Raise ``ValueError`` if the depth holds no usable measurement."""
        d = self.depth
        if not np.isfinite(d).all():
            raise ValueError(f"frame {self.image_id!r}: depth has NaN or inf values")
        if not (d > 0).any():
            raise ValueError(f"frame {self.image_id!r}: depth is all zero (no measurement)")


@dataclass
class LayoutSurface:
    """A planar layout surface with a polygonal extent and rectangular holes.

    Parameters
    ----------
    label : int
        1 floor, 2 ceiling, 3 left wall, 4 right wall, 5 front wall.
    plane : (4,) float64
        ``(nx, ny, nz, d)`` with n·p + d = 0, unit n pointing into the room,
        camera frame.
    polygon : (K, 3) float64, metres, camera frame, planar, on ``plane``.
    holes : list of (M, 3) float64 polygons on the plane (openings).
    """

    label: int
    plane: np.ndarray
    polygon: np.ndarray
    holes: list[np.ndarray] = field(default_factory=list)
    id: int = 0
    score: float = 0.0

    def __post_init__(self) -> None:
        self.label = int(self.label)
        if self.label not in LAYOUT_NAMES:
            raise ValueError(f"layout label must be one of {sorted(LAYOUT_NAMES)}, got {self.label}")
        self.plane = np.asarray(self.plane, dtype=np.float64).reshape(4)
        self.polygon = np.asarray(self.polygon, dtype=np.float64).reshape(-1, 3)
        self.holes = [np.asarray(h, dtype=np.float64).reshape(-1, 3) for h in self.holes]

    @property
    def name(self) -> str:
        return LAYOUT_NAMES[self.label]

    def to_dict(self) -> dict:
        return {"id": int(self.id), "label": self.name, "plane": self.plane.tolist(),
                "polygon": self.polygon.tolist(), "holes": [h.tolist() for h in self.holes],
                "score": float(self.score)}

    @classmethod
    def from_dict(cls, d: dict) -> "LayoutSurface":
        label = d["label"]
        label = LAYOUT_LABELS[label] if isinstance(label, str) else int(label)
        return cls(label=label, plane=d["plane"], polygon=d["polygon"],
                   holes=d.get("holes", []), id=int(d.get("id", 0)),
                   score=float(d.get("score", 0.0)))


@dataclass
class SceneObject:
    """A placed object: a mesh in its own frame and its pose in the camera frame.

    Parameters
    ----------
    vertices : (N, 3) float64, metres, object frame
    faces : (M, 3) int64
    object_to_camera : (4, 4) float64
    category : str
    exemplar : str
        Id of the exemplar the mesh came from (``dataset/split/image/object``).
    """

    vertices: np.ndarray
    faces: np.ndarray
    object_to_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    category: str = "object"
    exemplar: str = ""
    id: int = 0
    score: float = 0.0
    source_region: int = -1

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(self.faces, dtype=np.int64).reshape(-1, 3)
        self.object_to_camera = np.asarray(self.object_to_camera, dtype=np.float64).reshape(4, 4)
        if len(self.faces) and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices)):
            raise ValueError(f"object {self.id}: face indices out of range of {len(self.vertices)} vertices")

    def camera_vertices(self) -> np.ndarray:
        """(N, 3) float64 vertices in the camera frame."""
        T = self.object_to_camera
        return self.vertices @ T[:3, :3].T + T[:3, 3]

    def to_dict(self) -> dict:
        return {"id": int(self.id), "category": self.category, "exemplar": self.exemplar,
                "object_to_camera": self.object_to_camera.tolist(),
                "vertices": np.round(self.vertices, 6).tolist(), "faces": self.faces.tolist(),
                "score": float(self.score), "source_region": int(self.source_region)}

    @classmethod
    def from_dict(cls, d: dict) -> "SceneObject":
        return cls(vertices=d["vertices"], faces=d["faces"],
                   object_to_camera=d.get("object_to_camera", np.eye(4)),
                   category=d.get("category", "object"), exemplar=d.get("exemplar", ""),
                   id=int(d.get("id", 0)), score=float(d.get("score", 0.0)),
                   source_region=int(d.get("source_region", -1)))


def _plane_basis(surface: LayoutSurface) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origin and in-plane axes (u, v) of a surface; u along its first long edge."""
    n = surface.plane[:3] / np.linalg.norm(surface.plane[:3])
    poly = surface.polygon
    origin = poly[0]
    edges = np.diff(np.vstack([poly, poly[:1]]), axis=0)
    edges -= np.outer(edges @ n, n)
    k = int(np.argmax(np.linalg.norm(edges, axis=1)))
    u = edges[k] / max(np.linalg.norm(edges[k]), 1e-12)
    v = np.cross(n, u)
    return origin, u, v


def _points_in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of (N, 2) points against a (K, 2) polygon."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cond = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.sum(cond & (x < xc), axis=1) % 2) == 1


def triangulate_surface(surface: LayoutSurface) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a layout surface's polygon minus its holes.

    The polygon and holes are rectilinear in the plane (the paper's layout
    extents), so the surface is exactly the union of the cells of the grid
    spanned by their vertex coordinates whose centres lie inside the polygon
    and outside every hole. Non-rectilinear outlines are approximated.

    Returns
    -------
    vertices : (N, 3) float64, camera frame
    faces : (M, 3) int64
    """
    if len(surface.polygon) < 3:
        return np.empty((0, 3)), np.empty((0, 3), np.int64)
    origin, u, v = _plane_basis(surface)

    def to2d(p: np.ndarray) -> np.ndarray:
        d = p - origin
        return np.stack([d @ u, d @ v], axis=1)

    poly2 = to2d(surface.polygon)
    holes2 = [to2d(h) for h in surface.holes if len(h) >= 3]
    xs = np.unique(np.round(np.concatenate([poly2[:, 0]] + [h[:, 0] for h in holes2]), 6))
    ys = np.unique(np.round(np.concatenate([poly2[:, 1]] + [h[:, 1] for h in holes2]), 6))
    xs = xs[(xs >= poly2[:, 0].min() - 1e-6) & (xs <= poly2[:, 0].max() + 1e-6)]
    ys = ys[(ys >= poly2[:, 1].min() - 1e-6) & (ys <= poly2[:, 1].max() + 1e-6)]
    if len(xs) < 2 or len(ys) < 2:
        return np.empty((0, 3)), np.empty((0, 3), np.int64)
    cx = 0.5 * (xs[:-1] + xs[1:])
    cy = 0.5 * (ys[:-1] + ys[1:])
    gx, gy = np.meshgrid(cx, cy, indexing="ij")
    centres = np.stack([gx.ravel(), gy.ravel()], axis=1)
    keep = _points_in_polygon(centres, poly2)
    for h in holes2:
        keep &= ~_points_in_polygon(centres, h)
    ii, jj = np.unravel_index(np.flatnonzero(keep), gx.shape)
    nx = len(xs)
    # grid vertex (i, j) -> index j * nx + i
    a = jj * nx + ii
    b = jj * nx + ii + 1
    c = (jj + 1) * nx + ii + 1
    d = (jj + 1) * nx + ii
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int64)
    VX, VY = np.meshgrid(xs, ys, indexing="xy")
    verts = origin + VX.reshape(-1, 1) * u + VY.reshape(-1, 1) * v
    return verts, faces


def _confine_pass(o: SceneObject, V: np.ndarray, bounds: list, tol: float, min_factor: float,
                  notes: list[str], E: np.ndarray | None = None, wall_min_factor: float = 0.0,
                  left: set | None = None, soft: set | None = None, touch: float = 1.0,
                  touch_tol: float = 0.06) -> bool:
    """One pass of :meth:`SceneModel.confine_objects` over the surfaces; edits room-frame ``V`` in place.

    ``E``: room-frame points observed on the object (or None); a surface is pushed back behind them,
    and a wall or ceiling that more than ``touch`` of them lie on (within ``touch_tol``) or behind
    is left.
    ``left``: indices into ``bounds`` of the walls this object was already left through (noted once);
    ``soft``: ids of the surfaces ``wall_min_factor`` applies to (None = every wall and the ceiling)."""
    changed = False
    for k, (srf, axis, sgn, c, lo, hi, others, holes) in enumerate(bounds):
        inside = np.all((V[:, others] >= lo - 1e-9) & (V[:, others] <= hi + 1e-9), axis=1)
        if not inside.any():
            continue
        on, n_seen = 0, 0 if E is None else len(E)
        if E is not None and len(E) and srf.name != "floor":
            # (the floor is measured from the same depth: points below it are sensor noise)
            e_in = np.all((E[:, others] >= lo - 1e-9) & (E[:, others] <= hi + 1e-9), axis=1)
            if e_in.any():
                # observed points of the object on or beyond the surface
                on = int(np.count_nonzero(sgn * (E[e_in, axis] - c) <= touch_tol))
                # beyond it, the surface is misplaced there
                c = c + sgn * min(0.0, float((sgn * (E[e_in, axis] - c)).min()))
        u = sgn * (V[:, axis] - c)                                # distance on the room side of the surface
        u_min, u_max, lo_all = float(u[inside].min()), float(u.max()), float(u.min())
        if u_min >= -tol:
            continue
        if float(np.mean(u)) <= 0 or u_max <= 0:
            ctr = V.mean(0)[others]
            if srf.name != "floor":
                continue                                          # behind a wall: seen through an opening, or hidden
            if not any(np.all((ctr >= a) & (ctr <= b)) for a, b in holes):
                factor = 0.0                                      # under the floor: lifted onto it
            elif E is None or not len(E):
                continue                                          # under an opening of the floor, nothing seen of it
            else:
                # under an opening of the floor: the floor is open there, and what was observed of the
                # object above its footprint bounds its hidden bottom (down to the lowest such point)
                f_lo, f_hi = np.maximum(V[:, others].min(0), lo), np.minimum(V[:, others].max(0), hi)
                e_in = np.all((E[:, others] >= f_lo - 1e-9) & (E[:, others] <= f_hi + 1e-9), axis=1)
                if not e_in.any():
                    continue
                c = c + sgn * min(0.0, float((sgn * (E[e_in, axis] - c)).min()))
                u = sgn * (V[:, axis] - c)
                u_min, u_max, lo_all = float(u[inside].min()), float(u.max()), float(u.min())
                if u_min >= -tol or u_max <= 0:
                    continue
                factor = u_max / (u_max - lo_all)
        else:
            factor = u_max / (u_max - lo_all)
        if on > touch * n_seen:
            # the object's observed surface lies on the surface: the wall was placed at the
            # object's front (a run of furniture hides the real one), it bounds nothing behind
            if left is not None and k not in left:
                left.add(k)
                notes.append(f"object {o.id} ({o.category}) reaches {-u_min:.2f} m through the {srf.name}: left "
                             f"({on / n_seen:.0%} of its observed points lie on or behind it: the {srf.name} is at its front)")
            continue
        if srf.name != "floor" and factor < wall_min_factor and (soft is None or id(srf) in soft):
            # a wall / ceiling that would crush the object is more likely misplaced than the fit
            if left is not None and k not in left:
                left.add(k)
                notes.append(f"object {o.id} ({o.category}) reaches {-u_min:.2f} m through the {srf.name}: "
                             f"left (it would keep {factor:.0%} of its depth; the {srf.name} is likely misplaced)")
            continue
        if factor >= min_factor:
            u2 = u_max - (u_max - u) * factor
            how = f"compressed to {factor:.0%}"
        else:
            u2 = u - lo_all
            how = f"moved {-lo_all:.2f} m"
        V[:, axis] = c + sgn * u2
        changed = True
        notes.append(f"object {o.id} ({o.category}) reached {-u_min:.2f} m through the {srf.name}: {how}")
    return changed


def _set_room_vertices(o: SceneObject, V: np.ndarray, R: np.ndarray, t: np.ndarray) -> None:
    """Store room-frame vertices ``V`` as ``o``'s object-frame vertices (its pose unchanged)."""
    Ti = np.linalg.inv(o.object_to_camera)
    o.vertices = ((V - t) @ R) @ Ti[:3, :3].T + Ti[:3, 3]


def _snap_pass(o: SceneObject, V: np.ndarray, bounds: list, cam: np.ndarray, max_gap: float, max_factor: float,
               notes: list[str], E: np.ndarray | None = None) -> bool:
    """:meth:`SceneModel.snap_to_walls` for one object; edits room-frame ``V`` in place."""
    changed = False
    for srf, axis, sgn, c, lo, hi, others, holes in bounds:
        if srf.name in ("floor", "ceiling"):
            continue
        ctr = 0.5 * (V.min(0) + V.max(0))[others]
        if not np.all((ctr >= lo) & (ctr <= hi)) or any(np.all((ctr >= a) & (ctr <= b)) for a, b in holes):
            continue
        u = sgn * (V[:, axis] - c)                                # distance from the wall, room side positive
        u_min, u_max = float(u.min()), float(u.max())
        if not (0.0 < u_min <= max_gap) or sgn * (cam[axis] - c) <= u_max:
            continue                 # touching, through, far from the wall, or its wall side faces the camera
        if E is not None and len(E) and float((sgn * (E[:, axis] - c)).min()) < u_min:
            continue                 # something of the object was seen nearer the wall than the model reaches
        factor = u_max / (u_max - u_min)
        if factor > max_factor:
            continue
        V[:, axis] = c + sgn * (u_max - (u_max - u) * factor)
        changed = True
        notes.append(f"object {o.id} ({o.category}) {u_min:.2f} m from the {srf.name}: extended to it")
    return changed


@dataclass
class SceneModel:
    """A complete 3D scene: layout surfaces and objects in the camera frame.

    Parameters
    ----------
    camera : Camera
    room_from_camera : (3, 3) float64
        ``R_room``: maps camera-frame vectors to the room frame
        (``p_room = R_room @ p_cam``; x right, y up, z towards the viewer,
        walls perpendicular to x or z). Stored as is in the JSON; the glTF and
        PLY exports apply it with the floor translation of
        :meth:`room_transform`.
    layouts : list of LayoutSurface
    objects : list of SceneObject
    """

    camera: Camera
    room_from_camera: np.ndarray = field(default_factory=lambda: np.eye(3))
    layouts: list[LayoutSurface] = field(default_factory=list)
    objects: list[SceneObject] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.room_from_camera = np.asarray(self.room_from_camera, dtype=np.float64).reshape(3, 3)

    # -- JSON -----------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"format": SCENE_FORMAT, "camera": self.camera.to_dict(),
                "room_from_camera": self.room_from_camera.tolist(),
                "layouts": [s.to_dict() for s in self.layouts],
                "objects": [o.to_dict() for o in self.objects]}

    @classmethod
    def from_dict(cls, d: dict) -> "SceneModel":
        fmt = d.get("format")
        if fmt != SCENE_FORMAT:
            raise ValueError(f"scene JSON must have format {SCENE_FORMAT!r}, got {fmt!r}")
        return cls(camera=Camera.from_dict(d["camera"]),
                   room_from_camera=d.get("room_from_camera", np.eye(3)),
                   layouts=[LayoutSurface.from_dict(s) for s in d.get("layouts", [])],
                   objects=[SceneObject.from_dict(o) for o in d.get("objects", [])])

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str | bytes) -> "SceneModel":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"scene JSON is not valid JSON: {e}") from None
        return cls.from_dict(d)

    def equals(self, other: "SceneModel", atol: float = 1e-6) -> bool:
        """Structural equality up to ``atol`` (floats) — used by round-trip tests."""
        if self.camera != other.camera or len(self.layouts) != len(other.layouts) \
                or len(self.objects) != len(other.objects):
            return False
        if not np.allclose(self.room_from_camera, other.room_from_camera, atol=atol):
            return False
        for a, b in zip(self.layouts, other.layouts):
            if a.label != b.label or a.id != b.id or len(a.holes) != len(b.holes):
                return False
            if not (np.allclose(a.plane, b.plane, atol=atol) and a.polygon.shape == b.polygon.shape
                    and np.allclose(a.polygon, b.polygon, atol=atol)):
                return False
            if not all(h.shape == g.shape and np.allclose(h, g, atol=atol) for h, g in zip(a.holes, b.holes)):
                return False
        for a, b in zip(self.objects, other.objects):
            if (a.category, a.exemplar, a.id) != (b.category, b.exemplar, b.id):
                return False
            if a.vertices.shape != b.vertices.shape or not np.allclose(a.vertices, b.vertices, atol=atol):
                return False
            if not np.array_equal(a.faces, b.faces) or not np.allclose(a.object_to_camera, b.object_to_camera, atol=atol):
                return False
        return True

    # -- room frame -----------------------------------------------------------
    def floor_surface(self) -> LayoutSurface | None:
        """The floor surface (label 1) with the highest score, or None."""
        floors = [s for s in self.layouts if s.label == LAYOUT_LABELS["floor"]]
        return max(floors, key=lambda s: s.score) if floors else None

    def room_transform(self) -> np.ndarray:
        """(4, 4) float64 rigid transform camera frame → room frame (metres).

        Rotation ``room_from_camera`` (room x right, y up, z towards the
        viewer; walls are perpendicular to x or z); translation along y so
        that the floor lies at y = 0: the camera sits at ``(0, h, 0)`` with
        ``h`` its height above the floor surface. Without a floor surface the
        lowest point of the model's geometry is put at y = 0 (the camera's
        height is then not known).
        """
        R = self.room_from_camera
        T = np.eye(4)
        T[:3, :3] = R
        fl = self.floor_surface()
        if fl is not None:
            # n·p + d = 0 with n up into the room: the camera's height above the floor is d / |n|
            T[1, 3] = float(fl.plane[3] / np.linalg.norm(fl.plane[:3]))
        else:
            pts = [v for _, v, f in self.layout_meshes() if len(f)] + \
                  [o.camera_vertices() for o in self.objects if len(o.faces)]
            if pts:
                T[1, 3] = -float(np.min(np.concatenate(pts) @ R[1]))
        return T

    def _objects_in_room(self, evidence: Sequence[np.ndarray | None] | None):
        """(R, t, surface bounds, iterator of (object, room-frame vertices, room-frame evidence or None))."""
        if evidence is not None and len(evidence) != len(self.objects):
            raise ValueError(f"evidence must have one entry per object ({len(self.objects)}), got {len(evidence)}")
        T = self.room_transform()
        R, t = T[:3, :3], T[:3, 3]

        def items():
            for k, o in enumerate(self.objects):
                if len(o.vertices) == 0:
                    continue
                E = None
                if evidence is not None and evidence[k] is not None:
                    E = np.asarray(evidence[k], np.float64).reshape(-1, 3) @ R.T + t
                yield o, o.camera_vertices() @ R.T + t, E

        return R, t, self._surface_bounds(R, t), items()

    def _surface_bounds(self, R: np.ndarray, t: np.ndarray) -> list:
        """Per axis-aligned layout surface: (surface, axis, inward sign, offset, rectangle lo / hi, others, holes)."""
        bounds = []
        for srf in self.layouts:
            P = srf.polygon @ R.T + t
            n = R @ (srf.plane[:3] / np.linalg.norm(srf.plane[:3]))     # inward normal, room frame
            axis = int(np.argmax(np.abs(n)))
            if abs(n[axis]) < 0.99:
                continue
            others = [a for a in range(3) if a != axis]
            holes = [((h @ R.T + t)[:, others].min(0), (h @ R.T + t)[:, others].max(0)) for h in srf.holes]
            bounds.append((srf, axis, float(np.sign(n[axis])), float(P[:, axis].mean()),
                           P[:, others].min(0), P[:, others].max(0), others, holes))
        return bounds

    def confine_objects(self, tol: float = 0.02, min_factor: float = 0.3,
                        evidence: Sequence[np.ndarray | None] | None = None,
                        wall_min_factor: float = 0.6, placed: Sequence[bool] | None = None,
                        touch: float = 1.0, touch_tol: float = 0.06) -> list[str]:
        """Keep every object inside the room its layout bounds (floor, walls, ceiling).

        A fitted exemplar's hidden parts are not constrained by the depth: its
        back or bottom may reach through the wall or floor behind it. For each
        surface (floor, ceiling, wall) and each object reaching more than
        ``tol`` through its plane within its rectangle while the object's
        centre is on the room side, the object's mesh is compressed along the
        surface normal about its extreme on the room side (the side the camera
        sees, which the fit placed) so that it ends on the surface; an object
        that would shrink below ``min_factor`` of its extent along that axis is
        moved instead (it rests on the floor / against the wall). An object
        whose centre is under the floor (outside the floor's openings) is
        lifted onto it; one whose centre is under an opening of the floor ends
        at the lowest of its observed points above its footprint (``evidence``;
        without any it is left alone); one whose centre is behind a wall is left alone (it is
        seen through an opening, or hidden). Compressing against one surface
        can bring an object's centre in front of another, so the passes repeat
        (at most three). Poses stay rigid: the object-frame vertices change.

        ``wall_min_factor``: against a wall or the ceiling, an object that
        would keep less than this share of its extent is left as it is (and
        noted). The floor is measured from the same depth as the object and
        is trusted; a wall hidden behind a run of furniture is placed from
        what shows around it (often the furniture's fronts), and crushing the
        objects in front of it to a sliver, or pushing them off the points
        they were fitted to, is worse than letting their hidden backs reach
        through it. 0 = every surface confines (compress, else move).
        ``placed`` (optional, one flag per layout surface): True for a surface
        whose position the sensor confirms (e.g. seen where nothing stands in
        front of it); ``wall_min_factor`` then does not apply to it, and it
        confines as the floor does. Default: no surface is confirmed.

        ``evidence`` (optional, one entry per object, in ``objects`` order):
        (N, 3) camera-frame points observed on the object (e.g. the depth of
        the region it was fitted to), or None. The depth is right where it is
        observed: a surface that these points lie behind is misplaced there,
        so for that object the surface is moved back to the farthest of them
        before confining (only the parts beyond what was observed are cut).
        ``touch``: a wall or the ceiling that more than this share of an
        object's observed points lie on (within ``touch_tol`` metres) or behind
        does not confine the object, with a note: the surface runs through the
        object's visible front, so it was placed from the object (a run of
        furniture in front of the real wall) and bounds nothing behind it. An
        object seen in front of a wall (a side face's edge or a few wall pixels
        of its region reaching it) keeps being confined. 1 = off (the default).

        Returns
        -------
        list of str, one note per change (object and surface) and per object left
        reaching through a wall.
        """
        if not self.layouts or not self.objects:
            return []
        R, t, bounds, objects = self._objects_in_room(evidence)
        notes: list[str] = []
        if not 0.0 <= wall_min_factor <= 1.0:
            raise ValueError(f"wall_min_factor must be a share in [0, 1], got {wall_min_factor!r}")
        soft = None
        if placed is not None:
            if len(placed) != len(self.layouts):
                raise ValueError(f"placed must have one flag per layout surface ({len(self.layouts)}), "
                                 f"got {len(placed)}")
            soft = {id(srf) for srf, ok in zip(self.layouts, placed) if not ok}
        for o, V, E in objects:
            changed = False
            left: set = set()
            for _ in range(3):
                moved = _confine_pass(o, V, bounds, tol, min_factor, notes, E, wall_min_factor, left, soft,
                                      touch, touch_tol)
                changed |= moved
                if not moved:
                    break
            if changed:
                _set_room_vertices(o, V, R, t)
        return notes

    def snap_to_walls(self, max_gap: float = 0.25, max_factor: float = 2.0,
                      evidence: Sequence[np.ndarray | None] | None = None) -> list[str]:
        """Extend objects whose hidden back stops just short of a wall to the wall.

        Furniture stands against the walls; the depth shows only the side a
        piece turns to the camera, and an exemplar of a shallower piece leaves
        a gap behind it. For each wall (within its rectangle, outside its
        openings) an object whose extreme towards the wall lies between 0 and
        ``max_gap`` in front of it, whose wall side is hidden from the camera
        (the camera is farther from that wall than the whole object) and on
        which nothing was observed nearer the wall (``evidence``, as in
        :meth:`confine_objects`) is stretched along the wall normal about its
        other extreme until it touches the wall, unless that would stretch it
        by more than ``max_factor``. Poses stay rigid: the object-frame
        vertices change.

        Returns
        -------
        list of str, one note per change.
        """
        if not self.layouts or not self.objects:
            return []
        R, t, bounds, objects = self._objects_in_room(evidence)
        notes: list[str] = []
        for o, V, E in objects:
            if _snap_pass(o, V, bounds, t, max_gap, max_factor, notes, E):
                _set_room_vertices(o, V, R, t)
        return notes

    # -- meshes and export ----------------------------------------------------
    def layout_meshes(self) -> Iterable[tuple[LayoutSurface, np.ndarray, np.ndarray]]:
        for s in self.layouts:
            v, f = triangulate_surface(s)
            yield s, v, f

    def _trimesh_scene(self, frame: str = "room"):
        """A trimesh scene of the model in the room frame (``frame="room"``) or the camera frame."""
        import trimesh
        from trimesh.visual.material import PBRMaterial
        from trimesh.visual.texture import TextureVisuals

        T = self.room_transform() if frame == "room" else np.eye(4)
        R, t = T[:3, :3], T[:3, 3]
        scene = trimesh.Scene()
        materials: dict = {}

        def material(name: str, rgb) -> "PBRMaterial":
            if name not in materials:
                materials[name] = PBRMaterial(name=name, baseColorFactor=[*(c / 255.0 for c in rgb), 1.0],
                                              metallicFactor=0.0, roughnessFactor=0.9, doubleSided=True)
            return materials[name]

        for s, v, f in self.layout_meshes():
            if len(f) == 0:
                continue
            v = v @ R.T + t
            # triangles face into the room (their normal along the surface's inward normal)
            fn = np.cross(v[f[0, 1]] - v[f[0, 0]], v[f[0, 2]] - v[f[0, 0]])
            if fn @ (R @ s.plane[:3]) < 0:
                f = f[:, ::-1]
            m = trimesh.Trimesh(v, f, process=False)
            m.visual = TextureVisuals(material=material(s.name, LAYOUT_COLOURS[s.label]))
            name = f"layout_{s.id}_{s.name}"
            scene.add_geometry(m, node_name=name, geom_name=name)
        for o in self.objects:
            if len(o.faces) == 0:
                continue
            m = trimesh.Trimesh(o.camera_vertices() @ R.T + t, o.faces, process=False)
            m.visual = TextureVisuals(material=material(f"object:{o.category}", category_colour(o.category)))
            name = f"object_{o.id}_{o.category}"
            scene.add_geometry(m, node_name=name, geom_name=name)
        return scene

    def to_glb(self) -> bytes:
        """glTF 2.0 binary in glTF's conventions: y up, metres, the room frame.

        The room frame is :meth:`room_transform`'s: floor at y = 0, walls
        along x / z, the camera at its height above the floor. Nodes:

        - ``layout_{id}_{label}`` per layout surface and
          ``object_{id}_{category}`` per object, each with its own mesh and
          ``extras`` (``kind``, ``id``, ``label`` or ``category``, ``score``,
          and for objects ``exemplar`` and ``source_region``);
        - ``camera``: a perspective glTF camera at the input camera's pose
          (a glTF camera looks along its local −z with +y up), the exact
          pinhole intrinsics in its ``extras``.

        One material per layout label (``floor``, ``left_wall`` …) and per
        object category (``object:chair`` …), each with a fixed colour
        (:data:`LAYOUT_COLOURS`, :func:`category_colour`). ``scenes[0].extras``
        holds the format, the camera-to-room transform and the intrinsics.
        """
        T = self.room_transform()
        tree, binary = _glb_split(self._trimesh_scene("room").export(file_type="glb"))
        nodes = tree.setdefault("nodes", [])
        info = {f"layout_{s.id}_{s.name}": {"kind": "layout", "id": int(s.id), "label": s.name,
                                             "score": float(s.score)} for s in self.layouts}
        info.update({f"object_{o.id}_{o.category}": {"kind": "object", "id": int(o.id), "category": o.category,
                                                      "score": float(o.score), "exemplar": o.exemplar,
                                                      "source_region": int(o.source_region)}
                     for o in self.objects})
        for node in nodes:
            if node.get("name") in info:
                node["extras"] = info[node["name"]]
        cam = self.camera
        tree["cameras"] = [{"name": "camera", "type": "perspective",
                            "perspective": {"yfov": float(2 * np.arctan(cam.height / (2 * cam.fy))),
                                            "aspectRatio": float(cam.width / cam.height), "znear": 0.05}}]
        # glTF camera axes (x right, y up, looking along −z) are the OpenCV axes with y and z flipped
        pose = T @ np.diag([1.0, -1.0, -1.0, 1.0])
        nodes.append({"name": "camera", "camera": 0, "matrix": [float(x) for x in pose.T.ravel()],
                      "extras": {"kind": "camera", "intrinsics": cam.to_dict()}})
        scn = tree["scenes"][tree.get("scene", 0)]
        scn.setdefault("nodes", []).append(len(nodes) - 1)
        scn["extras"] = {"format": SCENE_FORMAT, "frame": "room: metres, y up, floor at y = 0",
                         "room_from_camera": T.tolist(), "floor_found": self.floor_surface() is not None,
                         "camera": cam.to_dict()}
        tree.setdefault("asset", {})["generator"] = "scene3d"
        return _glb_join(tree, binary)

    def to_ply(self) -> bytes:
        """All surfaces and objects merged into one PLY mesh, room frame (y up, floor at y = 0)."""
        import trimesh

        scene = self._trimesh_scene("room")
        meshes = list(scene.dump()) if len(scene.geometry) else []
        if not meshes:
            return trimesh.Trimesh().export(file_type="ply")
        return trimesh.util.concatenate(meshes).export(file_type="ply")

    def save(self, path: str) -> None:
        """Write ``.glb``, ``.ply`` or ``.json`` by the extension of ``path``."""
        ext = str(path).rsplit(".", 1)[-1].lower()
        if ext == "glb":
            data = self.to_glb()
        elif ext == "ply":
            data = self.to_ply()
        elif ext == "json":
            data = self.to_json().encode()
        else:
            raise ValueError(f"scene export path must end in .glb, .ply or .json, got {path!r}")
        with open(path, "wb") as fh:
            fh.write(data)

    @classmethod
    def load(cls, path: str) -> "SceneModel":
        with open(path, "rb") as fh:
            return cls.from_json(fh.read())
