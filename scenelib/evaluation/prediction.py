"""The one prediction type every method (ours and the baselines) reduces to."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..scene import SceneModel

__all__ = ["Prediction", "FAMILIES", "IMAGE_FAMILIES"]

#: every metric family, in report order
FAMILIES = ("layout_label", "layout_depth", "frame", "freespace", "occupancy",
            "segmentation", "retrieval", "proposals", "timing", "status")
#: the families :func:`score_prediction` computes from one image's prediction
IMAGE_FAMILIES = ("layout_label", "layout_depth", "frame", "freespace", "occupancy", "segmentation")


@dataclass
class Prediction:
    """What a method predicts for one image, in the forms the metrics consume.

    Anything left ``None`` is derived from ``scene`` when the family asks for
    it: layout labels / depth by rendering ``scene``'s layout surfaces alone,
    occupancy by voxelising ``scene``'s objects, freespace as scope minus
    occupancy, instances by rendering the whole scene, the frame from
    ``scene.room_from_camera``.

    Parameters
    ----------
    method : str, e.g. ``"ours_auto"``, ``"sensor"``
    scene : SceneModel, optional, layout-only or full, camera frame
    layout_labels : (H, W) int, optional, 0..5 (0 = none / opening)
    layout_depth : (H, W) float, optional, metres, the predicted depth of the
        room without objects (``sensor``: the observed depth)
    free_depth : (H, W) float, optional, metres: predicted free space is what
        lies in front of this depth map (``sensor``). Overrides the
        scope-minus-occupancy rule.
    instances : (H, W) int, optional, predicted instance map, -1 = none
    room_from_camera : (3, 3) float, optional, the estimated ``R_room``
    families : frozenset of str
        The families this prediction is scored on (the method's claim, e.g.
        ``sensor`` → layout_depth and freespace only). Use
        :meth:`from_scene` to derive it for a scene model.
    """

    method: str
    scene: SceneModel | None = None
    layout_labels: np.ndarray | None = None
    layout_depth: np.ndarray | None = None
    free_depth: np.ndarray | None = None
    instances: np.ndarray | None = None
    room_from_camera: np.ndarray | None = None
    families: frozenset = field(default_factory=frozenset)
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or not self.method:
            raise ValueError(f"prediction method must be a non-empty string, got {self.method!r}")
        self.families = frozenset(self.families)
        unknown = self.families - set(IMAGE_FAMILIES)
        if unknown:
            raise ValueError(f"prediction families must be among {IMAGE_FAMILIES}, got {sorted(unknown)}")
        needs_scene = {"layout_label": self.layout_labels is None, "layout_depth": self.layout_depth is None,
                       "occupancy": True, "freespace": self.free_depth is None,
                       "segmentation": self.instances is None,
                       "frame": self.room_from_camera is None}
        missing = [f for f in self.families if needs_scene[f] and self.scene is None]
        if missing:
            raise ValueError(f"prediction {self.method!r}: families {sorted(missing)} need a scene or their map")

    @classmethod
    def from_scene(cls, scene: SceneModel, method: str, *, layout: bool | None = None,
                   objects: bool | None = None, frame: bool = True, **kw) -> "Prediction":
        """A scene-model prediction; ``layout`` / ``objects`` say which parts it claims.

        By default a scene claims its layout families when it has layout
        surfaces and its object families (occupancy, freespace, segmentation)
        when it has objects; pass ``objects=True`` for a full model that
        legitimately found no object (it is then scored as predicting empty).
        """
        layout = bool(scene.layouts) if layout is None else layout
        objects = bool(scene.objects) if objects is None else objects
        fams = set()
        if layout:
            fams |= {"layout_label", "layout_depth"}
        if objects:
            fams |= {"occupancy", "freespace", "segmentation"}
        if frame:
            fams.add("frame")
        return cls(method=method, scene=scene, families=frozenset(fams), **kw)
