"""The proposals' superpixel graph, same-object labels and the learned merge model / ranking."""

import numpy as np
import pytest

from scenelib.camera import Camera
from scenelib.objects_pipeline import RegionsStageConfig, regions_stage
from scenelib.preprocess import MISSING, PAIR_FEATURE_NAMES, preprocess_features
from scenelib.region_learning import (MERGE_FEATURE_NAMES, MergeModel, MergeTrainConfig, RegionSegConfig,
                                      candidate_best_iou, pair_labels, region_graph, train_merge_model)
from scenelib.regions import CANDIDATE_FEATURE_NAMES
from scenelib.scene import Frame

SEG = RegionSegConfig(scale=1, n_segments=150 * 16)  # 150 superpixels at 160x120


def box_frame(r0=40, c0=50, seed=0, image_id="box"):
    """A grey wall at 3 m with a red box (instance 1) 1 m in front of it."""
    rng = np.random.default_rng(seed)
    cam = Camera(160, 120, 140.0, 140.0, 79.5, 59.5)
    depth = np.full((120, 160), 3.0, np.float32)
    inst = np.zeros((120, 160), np.int32)
    inst[r0:r0 + 40, c0:c0 + 50] = 1
    depth[inst == 1] = 2.0
    rgb = np.clip(rng.normal(128, 4, (120, 160, 3)), 0, 255).astype(np.uint8)
    rgb[inst == 1] = np.clip(rng.normal([200, 40, 30], 4, ((inst == 1).sum(), 3)), 0, 255).astype(np.uint8)
    frame = Frame(rgb, depth, cam, instances=inst, image_id=image_id)
    pre = preprocess_features(frame)
    # stand-ins for the trained classifiers: P_object = box fraction of each coarse superpixel
    sp_full = pre.superpixels_full()
    n = pre.n_superpixels
    frac = np.bincount(sp_full.ravel(), weights=(inst == 1).ravel(), minlength=n) / np.bincount(sp_full.ravel(),
                                                                                                minlength=n)
    probs = np.zeros((n, 4), np.float32)
    probs[:, 3] = frac
    probs[:, 1] = 1 - frac
    pre.sp_probs = probs
    pre.boundary = np.full(len(pre.pairs), 0.5, np.float32)
    return frame, pre


def test_region_graph_features_and_pair_labels():
    frame, pre = box_frame()
    g = region_graph(frame, pre, SEG)
    S = g.n_superpixels
    assert g.superpixels.shape == (120, 160) and 100 <= S <= 250
    assert g.features.shape == (len(g.pairs), len(MERGE_FEATURE_NAMES))
    assert np.isfinite(g.features).all()
    assert g.objectness.shape == (S,) and g.boundary_len.shape == (len(g.pairs),)
    y = pair_labels(g, frame.instances)
    assert set(np.unique(y)) == {-1, 0, 1}
    jump = g.features[:, PAIR_FEATURE_NAMES.index("ddepth_rel")]
    # pairs across the box outline have the depth jump (1 m at 2 m), pairs inside the box do not
    assert np.all(jump[y == 0] > 0.1)
    assert np.all(jump[y == 1] < 0.05)
    # background–background pairs are not labelled
    major = np.array([np.bincount(frame.instances[g.superpixels == s]).argmax() for s in range(S)])
    bg = (major[g.pairs[:, 0]] == 0) & (major[g.pairs[:, 1]] == 0)
    assert np.all(y[bg] == -1)
    # the full-resolution labels are the graph's, upsampled
    assert g.superpixels_full().shape == frame.camera.shape


def test_region_graph_rejects_untrained_preprocessing():
    frame, pre = box_frame()
    pre.sp_probs = np.full_like(pre.sp_probs, np.nan)
    with pytest.raises(ValueError, match="trained P_object"):
        region_graph(frame, pre, SEG)
    with pytest.raises(ValueError, match="instances must be"):
        pair_labels(region_graph(*box_frame(), SEG), np.zeros((5, 5), int))


@pytest.fixture(scope="module")
def model():
    samples = [box_frame(r0, c0, seed=k, image_id=f"b{k}") for k, (r0, c0) in
               enumerate([(40, 50), (20, 20), (60, 90), (30, 70)])]
    return train_merge_model(samples, MergeTrainConfig(n_trees=8, max_depth=8, min_leaf=2), SEG)


def test_merge_model_learns_same_object_pairs_and_stores_as_arrays(model):
    frame, pre = box_frame(50, 30, seed=9)
    g = region_graph(frame, pre, SEG)
    y = pair_labels(g, frame.instances)
    p = model.predict(g.features)
    assert p.shape == (len(g.pairs),) and ((p >= 0) & (p <= 1)).all()
    assert p[y == 1].min() > p[y == 0].max()
    rep = model.report
    assert rep["images"] == 4 and rep["held_out"]["folds"] == 2 and rep["held_out"]["accuracy"] > 0.9
    arrays, attrs = model.to_store()
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    import json

    json.dumps(attrs)  # JSON only
    back = MergeModel.from_store(arrays, attrs)
    np.testing.assert_array_equal(back.predict(g.features), p)
    assert back.seg_cfg == SEG
    with pytest.raises(ValueError, match="format"):
        MergeModel.from_store(arrays, {**attrs, "format": "other"})
    with pytest.raises(ValueError, match="pair features"):
        MergeModel.from_store(arrays, {**attrs, "feature_names": ["a"]})


def test_learned_proposals_recover_the_box_and_ranking_is_used(model):
    frame, pre = box_frame(50, 30, seed=9)
    assert model.ranker is not None and model.report["ranking"]["iou_ge70"] > 0
    regs = regions_stage(frame, pre, RegionsStageConfig(num_proposals=20), np.random.default_rng(0),
                         merge_model=model)
    assert 1 <= len(regs) <= 20 and regs.shape == frame.camera.shape
    truth = frame.instances == 1
    ious = [(m & truth).sum() / (m | truth).sum() for m in regs.masks()]
    assert max(ious) > 0.85
    assert ious[0] > 0.85                      # ranked first
    f = np.zeros((3, len(CANDIDATE_FEATURE_NAMES)))
    assert model.rank(f).shape == (3,)
    with pytest.raises(ValueError, match="candidate features"):
        model.rank(np.zeros((3, 2)))


def test_candidate_best_iou_by_hand():
    sp = np.array([[0, 0, 1, 1], [2, 2, 3, 3]])
    inst = np.array([[1, 1, 0, 0], [1, 1, 2, 0]])
    cands = np.array([[1, 0, 1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], bool)
    np.testing.assert_allclose(candidate_best_iou(cands, sp, inst), [1.0, 0.5, 0.5])


def test_auto_regions_need_the_merge_model():
    frame, pre = box_frame()
    with pytest.raises(ValueError, match="merge model"):
        regions_stage(frame, pre, RegionsStageConfig(), np.random.default_rng(0))


def test_missing_values_stay_missing():
    frame, pre = box_frame()
    frame.depth[:, :40] = 0            # no depth on the left: geometric pair features undefined there
    g = region_graph(frame, pre, SEG)
    assert (g.features == MISSING).any() and np.isfinite(g.features).all()
