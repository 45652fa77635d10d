"""SynthRooms: the built-in benchmark with complete 3D ground truth.

Procedural Manhattan rooms furnished from a CAD-like part library, seen by a
hand-held Kinect (NYU intrinsics) with a Kinect v1 noise model. Pure numpy /
trimesh / Open3D; no storage.
"""

from .generate import (DIFFICULTIES, GENERATOR_VERSION, GRAVITY_MODES, PRESETS, VERSIONS, SynthConfig,
                       SynthScene, generate_scene, image_id_of, split_of)
from .library import CATEGORIES, CATEGORY_ID, FURNITURE, SMALL, build_object
from .room import ROOM_SHAPES
from .placement import SCENE_TYPES

__all__ = ["CATEGORIES", "CATEGORY_ID", "DIFFICULTIES", "FURNITURE", "GENERATOR_VERSION", "GRAVITY_MODES",
           "PRESETS", "VERSIONS",
           "ROOM_SHAPES", "SCENE_TYPES", "SMALL", "SynthConfig", "SynthScene", "build_object",
           "generate_scene", "image_id_of", "split_of"]
