"""Layout proposals: axis-aligned layout planes, their extents and cut-outs (paper §3.2).

Planes are scanned along the three room axes of the Manhattan frame. Each
family of planes (axis, side of the camera) is one layout class:

======  =====  ======  =========================================
label   axis   offset  inward normal (room frame)
======  =====  ======  =========================================
floor   y      < 0     +y (up)
ceiling y      > 0     −y
left    x      < 0     +x (the wall is on the left, faces right)
right   x      > 0     −x
front   z      < 0     +z (faces the camera; room z points back)
======  =====  ======  =========================================

which is the naming rule of the ground truth: a wall's label comes from
its inward normal in the camera's yaw-aligned room frame (+x → left,
−x → right, towards the camera → front).

For a plane P each valid point i gets ``p(p_i; P) = N(dist(p_i, P)/r_i; σp)
N(angle(n_i, n_P); σn)`` and the twelve features f1…f12 of the paper are
aggregated from it; one linear SVM per class scores the candidate planes
(local maxima of f1 along the scan), non-maximum suppression removes weaker
planes within 0.15 m of a stronger one, and the planes above the score
threshold are kept. Their extents come from their intersections with the
other kept planes; cut-outs are bounding rectangles of connected components
of pixels observed ≥ 5 % behind the plane.

Modules, in the order the stage uses them:

- :mod:`~scenelib.layout.config` — the layout classes (:data:`FAMILIES`) and :class:`LayoutConfig`;
- :mod:`~scenelib.layout.geometry` — room ↔ camera planes and rectangles;
- :mod:`~scenelib.layout.features` — f1…f12 and the plane SVMs (:class:`PlaneModels`);
- :mod:`~scenelib.layout.scan` — the plane scan and non-maximum suppression;
- :mod:`~scenelib.layout.extents` — extents from the intersections with the other planes;
- :mod:`~scenelib.layout.cutouts` — cut-outs, and the surfaces of chosen planes;
- :mod:`~scenelib.layout.consistency` — dropping planes that do not explain the depth;
- :mod:`~scenelib.layout.gaps` — backing surfaces for observed pixels no surface covers;
- :mod:`~scenelib.layout.proposals` — :func:`propose_layout`, the whole stage;
- :mod:`~scenelib.layout.visible` — the visible-only baseline's per-pixel labels;
- :mod:`~scenelib.layout.methods` — the evaluation methods ``ours_layout`` and
  ``visible_labeler`` (imported by the evaluation registry, not here: it
  needs :mod:`scenelib.training`, which needs this package).

References
----------
Guo, Zou, Hoiem, "Predicting Complete 3D Models of Indoor Scenes", §3.2.
"""

from __future__ import annotations

from .config import FAMILIES, LayoutConfig
from .consistency import layout_consistency_cost
from .cutouts import cut_outs, surfaces_from_planes
from .extents import plane_extents
from .features import FEATURE_NAMES, STANDARD_CLIP, PlaneModels, plane_features, svm_input
from .gaps import MIN_CEILING_HEIGHT, fill_gaps
from .geometry import camera_plane_to_room, room_plane_to_camera
from .proposals import LayoutProposals, propose_layout
from .scan import PlaneCandidates, nms_planes, scan_planes
from .visible import visible_layout_labels

__all__ = [
    "FAMILIES",
    "FEATURE_NAMES",
    "LayoutConfig",
    "PlaneCandidates",
    "LayoutProposals",
    "PlaneModels",
    "scan_planes",
    "plane_features",
    "nms_planes",
    "plane_extents",
    "cut_outs",
    "fill_gaps",
    "propose_layout",
    "room_plane_to_camera",
    "camera_plane_to_room",
    "svm_input",
    "STANDARD_CLIP",
    "MIN_CEILING_HEIGHT",
    "surfaces_from_planes",
    "layout_consistency_cost",
    "visible_layout_labels",
]
