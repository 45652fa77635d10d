"""Reader of Guo & Hoiem's 3D annotations of NYU Depth v2 (``NYUCAD_3D/mat/``).

What is known of the format (from public readers; **untested on the
real files** — no copy is available here): one MATLAB v5 ``.mat`` per image,
named ``<imageId>_<scene>_<NNNN>_<view>.mat``, holding a struct ``model``:

- ``model.camera.R`` (3×3) and ``model.camera.K`` (3×3);
- ``model.objects{i}.model.label`` — an NYU class name (incl. ``wall``,
  ``floor``, ``ceiling``);
- ``model.objects{i}.model.surfaces{j}.polygon.pts{k}.x/.y/.z`` — polygon
  corners in the annotation frame (y up);
- ``model.objects{i}.mesh.comp{c}.vertices`` (N×3) and ``.faces`` (M×3,
  1-based); some objects have no ``mesh``; ``comp`` may be one struct or an array.

Notes
-----
The direction of ``R`` (annotation→camera or its inverse) and the camera axis
convention of the annotation tool are not documented. The reader tries the
four candidates ``cam_from_ann`` ∈ {F·R, F·Rᵀ, R, Rᵀ} (F = diag(1, −1, −1),
OpenGL → OpenCV axes), keeps the proper rotations that send the annotation's
up (+y) to the camera's up (−y side), and picks the one placing the most
annotated points in front of the camera (z > 0). The choice is reported in
``AnnotationInfo.convention``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..scene import LAYOUT_LABELS, LayoutSurface, SceneModel, SceneObject

__all__ = ["AnnotationInfo", "find_annotation_files", "read_annotation"]

_LAYOUT_CLASSES = ("wall", "floor", "ceiling")
_F = np.diag([1.0, -1.0, -1.0])
_NAME = re.compile(r"^(\d+)_.*\.mat$")


@dataclass
class AnnotationInfo:
    """How an annotation file was interpreted."""

    path: str
    convention: str
    n_layout: int
    n_objects: int
    skipped: list[str]


def find_annotation_files(directory: str) -> dict[int, str]:
    """Annotation files in ``directory`` by 1-based NYU image number.

    Raises
    ------
    FileNotFoundError
        ``directory`` is absent.
    ValueError
        It is not a folder, holds no ``<imageId>_*.mat`` file, or holds two
        files for one image.
    """
    if not os.path.exists(directory):
        raise FileNotFoundError(f"annotations folder {directory} does not exist")
    if not os.path.isdir(directory):
        raise ValueError(f"annotations path {directory} is not a folder of <imageId>_<scene>_<NNNN>_<view>.mat files")
    out: dict[int, str] = {}
    for name in sorted(os.listdir(directory)):
        m = _NAME.match(name)
        if not m:
            continue
        n = int(m.group(1))
        if n in out:
            raise ValueError(f"annotations folder {directory} has two files for image {n}: "
                             f"{os.path.basename(out[n])} and {name}")
        out[n] = os.path.join(directory, name)
    if not out:
        raise ValueError(f"annotations folder {directory} holds no <imageId>_<scene>_<NNNN>_<view>.mat file")
    return out


def _as_list(x) -> list:
    if x is None:
        return []
    if isinstance(x, np.ndarray):
        if x.dtype == object:
            return list(x.ravel())
        if x.size == 0:
            return []
    return [x]


def _field(s, name: str, what: str, default=...):
    if hasattr(s, name):
        return getattr(s, name)
    if default is not ...:
        return default
    raise ValueError(f"{what} lacks field {name!r}")


def _points(pts, what: str) -> np.ndarray:
    """(K, 3) corners from ``pts{k}.x/.y/.z`` (cell of structs, struct array or one struct of arrays)."""
    rows = []
    for p in _as_list(pts):
        x, y, z = (np.asarray(_field(p, c, what), dtype=np.float64).ravel() for c in "xyz")
        if not (len(x) == len(y) == len(z)):
            raise ValueError(f"{what}: x, y, z of a polygon differ in length")
        rows.append(np.stack([x, y, z], axis=1))
    if not rows:
        return np.empty((0, 3))
    return np.concatenate(rows)


def _choose_convention(R: np.ndarray, pts_ann: np.ndarray) -> tuple[np.ndarray, str]:
    cands = [("F@R", _F @ R), ("F@R.T", _F @ R.T), ("R", R), ("R.T", R.T)]
    best, best_score = None, -1.0
    up = np.array([0.0, 1.0, 0.0])
    for name, M in cands:
        if np.linalg.det(M) < 0.5:
            continue
        if (M @ up)[1] >= 0:  # annotation up must point to camera -y (up on screen)
            continue
        score = float(np.mean((pts_ann @ M.T)[:, 2] > 0)) if len(pts_ann) else 0.0
        if score > best_score + 1e-9:
            best, best_score = (M, name), score
    if best is None:
        raise ValueError("model.camera.R is not a rotation matching a y-up annotation frame")
    return best


def _plane(points: np.ndarray) -> np.ndarray:
    """(4,) plane n·p + d = 0 through ``points`` (K, 3), n towards the camera origin."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c)
    n = vt[2] / np.linalg.norm(vt[2])
    d = -float(n @ c)
    if d < 0:
        n, d = -n, -d
    return np.concatenate([n, [d]])


def _wall_label(n: np.ndarray) -> int:
    """Left / right / front wall from the camera-frame normal (pointing into the room)."""
    if abs(n[2]) >= abs(n[0]):
        return LAYOUT_LABELS["front_wall"]
    return LAYOUT_LABELS["left_wall"] if n[0] > 0 else LAYOUT_LABELS["right_wall"]


def read_annotation(path: str, camera: Camera, *, image_id: str = "") -> tuple[SceneModel, AnnotationInfo]:
    """A ground-truth :class:`SceneModel` from one annotation ``.mat``.

    Parameters
    ----------
    path : str
    camera : Camera
        The image's intrinsics (the file's ``K`` is not used for geometry).
    image_id : str
        Used in exemplar ids ``nyu/<image_id>/<object index>``.

    Returns
    -------
    scene : SceneModel
        Layout surfaces from the wall / floor / ceiling polygons (planes fitted
        to the corners, corners projected onto them, no holes); objects from
        the meshes (vertices in the camera frame, ``object_to_camera`` = I).
        ``room_from_camera`` is the annotation frame (y up).
    info : AnnotationInfo

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, unreadable, or without the fields above.
    """
    import scipy.io

    if not os.path.isfile(path):
        raise FileNotFoundError(f"annotation file {path} does not exist")
    try:
        m = scipy.io.loadmat(path, struct_as_record=False, squeeze_me=True)
    except NotImplementedError:
        raise ValueError(f"annotation file {path} is MATLAB v7.3; expected MATLAB v5") from None
    except Exception as e:
        raise ValueError(f"annotation file {path} is not a readable MATLAB file ({e})") from None
    what = f"annotation file {path}"
    if "model" not in m:
        raise ValueError(f"{what} lacks the struct 'model' (expected model.camera, model.objects)")
    model = m["model"]
    cam = _field(model, "camera", f"{what}: model")
    R = np.asarray(_field(cam, "R", f"{what}: model.camera"), dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{what}: model.camera.R must be a finite 3x3 matrix, got shape {R.shape}")
    objects = _as_list(_field(model, "objects", f"{what}: model"))

    parsed = []  # (index, label, [polygons], [(verts, faces)])
    skipped: list[str] = []
    all_pts = []
    for i, obj in enumerate(objects):
        ow = f"{what}: model.objects{{{i + 1}}}"
        if obj is None or (isinstance(obj, np.ndarray) and obj.size == 0):
            continue
        om = _field(obj, "model", ow, None)
        label = str(_field(om, "label", f"{ow}.model", "")).strip().lower() if om is not None else ""
        polys = []
        if om is not None and label in _LAYOUT_CLASSES:
            for j, s in enumerate(_as_list(_field(om, "surfaces", f"{ow}.model", None))):
                poly = _field(s, "polygon", f"{ow}.model.surfaces{{{j + 1}}}", None)
                if poly is None:
                    continue
                for pl in _as_list(poly):
                    p = _points(_field(pl, "pts", f"{ow}.model.surfaces{{{j + 1}}}.polygon"),
                                f"{ow}.model.surfaces{{{j + 1}}}.polygon.pts")
                    if len(p) >= 3:
                        polys.append(p)
                        all_pts.append(p)
        meshes = []
        mesh = _field(obj, "mesh", ow, None)
        if label not in _LAYOUT_CLASSES and mesh is not None and not (isinstance(mesh, np.ndarray) and mesh.size == 0):
            for c, comp in enumerate(_as_list(_field(mesh, "comp", f"{ow}.mesh", None))):
                cw = f"{ow}.mesh.comp{{{c + 1}}}"
                v = np.asarray(_field(comp, "vertices", cw), dtype=np.float64)
                f = np.asarray(_field(comp, "faces", cw))
                if v.size == 0 or f.size == 0:
                    continue
                v, f = v.reshape(-1, 3), f.reshape(-1, 3).astype(np.int64) - 1
                if f.min() < 0 or f.max() >= len(v):
                    raise ValueError(f"{cw}: faces must be 1-based indices into {len(v)} vertices")
                meshes.append((v, f))
                all_pts.append(v)
        if label in _LAYOUT_CLASSES and not polys:
            skipped.append(f"objects{{{i + 1}}} ({label}): no polygon")
        elif label not in _LAYOUT_CLASSES and not meshes:
            skipped.append(f"objects{{{i + 1}}} ({label or 'unlabelled'}): no mesh")
        parsed.append((i, label, polys, meshes))

    pts_ann = np.concatenate(all_pts) if all_pts else np.empty((0, 3))
    M, conv = _choose_convention(R, pts_ann)

    layouts: list[LayoutSurface] = []
    scene_objects: list[SceneObject] = []
    for i, label, polys, meshes in parsed:
        for p in polys:
            pc = p @ M.T
            plane = _plane(pc)
            n = plane[:3]
            pc = pc - np.outer(pc @ n + plane[3], n)  # exactly planar
            lab = LAYOUT_LABELS[label] if label in ("floor", "ceiling") else _wall_label(n)
            layouts.append(LayoutSurface(label=lab, plane=plane, polygon=pc, id=len(layouts)))
        if meshes:
            verts, faces, off = [], [], 0
            for v, f in meshes:
                verts.append(v @ M.T)
                faces.append(f + off)
                off += len(v)
            scene_objects.append(SceneObject(vertices=np.concatenate(verts), faces=np.concatenate(faces),
                                             category=label or "object",
                                             exemplar=f"nyu/{image_id}/{i + 1}" if image_id else "",
                                             id=len(scene_objects) + 1))
    scene = SceneModel(camera=camera, room_from_camera=M.T, layouts=layouts, objects=scene_objects)
    return scene, AnnotationInfo(path=path, convention=conv, n_layout=len(layouts),
                                 n_objects=len(scene_objects), skipped=skipped)
