"""The ``cc_segments`` baseline: connected components of the structure-class map (paper §4.4)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from scenelib.baselines import cc_segments_prediction, class_map_segments, structure_class_map
from scenelib.evaluation import evaluate_image, list_methods, predict
from scenelib.evaluation.tables import summarize

from ._evaluation_scenes import box_object, box_room, frame_of

WALL, OBJECT = 1, 3


def _pre_from_classes(classes: np.ndarray, R=np.eye(3)):
    """A stand-in pre-processing result: one superpixel per pixel, one-hot class probabilities."""
    probs = np.zeros(classes.shape + (4,), np.float32)
    np.put_along_axis(probs, classes[..., None], 1.0, axis=-1)
    sp = np.arange(classes.size).reshape(classes.shape)
    sp_probs = probs.reshape(-1, 4)
    return SimpleNamespace(sp_probs=sp_probs, R_room=R, class_probs=lambda full=False: sp_probs[sp])


def test_components_split_by_class_and_by_connectivity():
    c = np.array([[0, 0, 3, 3],
                  [0, 0, 3, -1],
                  [1, 1, -1, 3],
                  [1, 1, 3, 3]])
    seg = class_map_segments(c)
    assert seg[1, 3] == -1 and seg[2, 2] == -1                    # unlabelled stays none
    assert len(np.unique(seg[seg >= 0])) == 4                     # floor, wall, two separate object blobs
    assert seg[0, 2] == seg[1, 2] != seg[2, 3]                    # object pixels split by the gap (4-conn.)
    assert seg[0, 0] != seg[2, 0]                                 # equal-looking blocks, different classes
    seg8 = class_map_segments(c, connectivity=2)
    assert len(np.unique(seg8[seg8 >= 0])) == 3                   # diagonal neighbours (1,2)-(2,3) join
    assert seg8[0, 2] == seg8[3, 3]
    with pytest.raises(ValueError, match="integer class map"):
        class_map_segments(c.astype(float))


def _room(objects):
    s = box_room()
    s.objects = objects
    return s


def _score(scene):
    f = frame_of(scene)
    classes = np.where(f.instances > 0, OBJECT, WALL)             # a perfect structure classifier
    pred = cc_segments_prediction(_pre_from_classes(classes))
    assert (structure_class_map(_pre_from_classes(classes)) == classes).all()
    rows, errors = evaluate_image(f, scene, [], predictions={"cc_segments": pred})
    assert errors == []
    return {r["metric"]: r["value"] for r in rows if r["family"] == "segmentation"}, rows


def test_separate_objects_are_covered_touching_ones_merge():
    apart = [box_object([-1.0, 0.4, 2.0], [-0.4, 1.2, 2.5], id=0),
             box_object([0.4, 0.4, 2.0], [1.0, 1.2, 2.5], id=1)]
    v, rows = _score(_room(apart))
    assert v["mean_cov_weighted"] > 0.99 and v["mean_cov_unweighted"] > 0.99
    assert {r["family"] for r in rows if r["method"] == "cc_segments"} == {"segmentation", "timing", "status"}
    touching = [box_object([-0.6, 0.4, 2.0], [0.0, 1.2, 2.5], id=0),
                box_object([0.0, 0.4, 2.0], [0.6, 1.2, 2.5], id=1)]
    v2, rows2 = _score(_room(touching))
    assert 0.3 < v2["mean_cov_unweighted"] < 0.7                  # one blob for two equal boxes: IoU ≈ 1/2
    table = {t.spec.family: t for t in summarize([dict(r, run_id="r") for r in rows + rows2])}["segmentation"]
    assert table.columns == ["cc_segments"]
    assert table.rows[0][2][0] == pytest.approx((v["mean_cov_weighted"] + v2["mean_cov_weighted"]) / 2)


def test_registered_needs_trained_models():
    assert "cc_segments" in list_methods()
    f = frame_of(_room([]))
    with pytest.raises(ValueError, match="needs trained models"):
        predict("cc_segments", f)
    untrained = _pre_from_classes(np.zeros((60, 80), np.int64))
    untrained.sp_probs[:] = np.nan
    with pytest.raises(ValueError, match="structure-class probabilities"):
        cc_segments_prediction(untrained)
