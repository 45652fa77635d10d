"""scenelib — the algorithm library of scene3d (no orchestration, no storage)."""

from .camera import NYU_CAMERA, Camera, backproject, depth_to_points, estimate_normals
from .scene import LAYOUT_LABELS, LAYOUT_NAMES, Frame, LayoutSurface, SceneModel, SceneObject

__version__ = "0.1.0"

__all__ = ["NYU_CAMERA", "Camera", "backproject", "depth_to_points", "estimate_normals",
           "LAYOUT_LABELS", "LAYOUT_NAMES", "Frame", "LayoutSurface", "SceneModel", "SceneObject"]
