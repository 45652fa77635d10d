"""Choosing and ranking region proposals: soft suppression, the metric / boundary-order candidate
features, generation counts, rankings trained on an earlier feature subset."""

import numpy as np
import pytest

from scenelib.region_learning import MergeModel, superpixel_geometry
from scenelib.regions import CANDIDATE_FEATURE_NAMES, candidate_features, candidate_pool, select_regions


def test_soft_selection_prefers_a_new_object_over_a_variant():
    # 10 superpixels of 10 px; A = 0..4, A' = 0..5 (IoU 5/6 with A), B = 7..8
    sizes = np.full(10, 10)
    cands = np.zeros((3, 10), bool)
    cands[0, 0:5] = True                 # A
    cands[1, 0:6] = True                 # A' (IoU 5/6 = 0.83 with A)
    cands[2, 7:9] = True                 # B, disjoint
    score = np.array([1.0, 0.9, 0.5])
    # plain order with a loose duplicate bound keeps the variant second
    np.testing.assert_array_equal(select_regions(cands, score, sizes, 2, 0.9, diversity=0.0), [0, 1])
    # soft suppression: A' is discounted to 0.9 * (1 - 5/6) = 0.15 < 0.5, so B comes second
    np.testing.assert_array_equal(select_regions(cands, score, sizes, 2, 0.9, diversity=1.0), [0, 2])
    idx, eff = select_regions(cands, score, sizes, 3, 0.9, diversity=1.0, return_scores=True)
    np.testing.assert_array_equal(idx, [0, 2, 1])
    np.testing.assert_allclose(eff, [1.0, 0.5, 0.9 / 6])     # as discounted when chosen: non-increasing
    # the hard bound still holds under soft suppression: IoU 0.83 > 0.8 is never kept
    np.testing.assert_array_equal(select_regions(cands, score, sizes, 3, 0.8, diversity=1.0), [0, 2])
    with pytest.raises(ValueError, match="diversity"):
        select_regions(cands, score, sizes, 2, 0.9, diversity=-1.0)
    with pytest.raises(ValueError, match=">= 0"):
        select_regions(cands, -score, sizes, 2, 0.9, diversity=1.0)
    with pytest.raises(ValueError, match="score must be"):
        select_regions(cands, score[:2], sizes, 2, 0.9)


def test_superpixel_geometry_by_hand():
    sp = np.array([[0, 0, 1], [0, 0, 1]])
    depth = np.array([[2.0, 2.0, 1.0], [2.0, 0.0, 1.0]])
    valid = depth > 0
    pts = np.zeros((2, 3, 3))
    pts[..., 0] = [[0.0, 1.0, 5.0], [2.0, 9.0, 5.0]]
    pts[..., 1] = 0.5
    g = superpixel_geometry(sp, depth, pts, valid, pixel_area=0.01)
    assert g.shape == (2, 6)
    np.testing.assert_allclose(g[0], [2.0, 3 * 4 * 0.01 * 4 / 3, 1.0, 0.5, 0.0, 0.75])
    np.testing.assert_allclose(g[1], [1.0, 2 * 0.01, 5.0, 0.5, 0.0, 1.0])
    g2 = superpixel_geometry(sp, np.zeros((2, 3)), pts, np.zeros((2, 3), bool), 0.01)
    assert np.isnan(g2[:, :5]).all() and (g2[:, 5] == 0).all()


def _row_graph():
    """Three 10-px superpixels in a row, 0 - 1 - 2; the middle one 1 m nearer than the others."""
    sp = np.array([[0] * 10 + [1] * 10 + [2] * 10])
    e = np.array([[0, 1], [1, 2]])
    w = np.array([0.2, 0.6])
    blen = np.array([1.0, 3.0])
    obj = np.array([0.9, 0.8, 0.1])
    sz = np.array([10, 10, 10])
    geom = np.array([[3.0, 0.5, 0.0, 1.0, 0.0, 1.0],
                     [2.0, 0.25, 0.3, 1.2, 0.4, 1.0],
                     [3.0, 0.5, 1.0, 0.0, 0.0, 1.0]])
    return sp, e, w, blen, obj, sz, geom


def test_metric_and_boundary_order_features_by_hand():
    sp, e, w, blen, obj, sz, geom = _row_graph()
    cands = np.array([[0, 1, 0], [1, 0, 0], [1, 1, 0]], bool)
    F = candidate_features(cands, np.zeros(3, np.int64), sp, e, w, blen, obj, sz, sp_geometry=geom,
                           counts=np.array([1, 3, 1]))
    col = {n: F[:, k] for k, n in enumerate(CANDIDATE_FEATURE_NAMES)}
    # the middle superpixel is in front of both neighbours; the left one lies behind the middle;
    # left + middle: its one outer edge (middle - right) has it in front
    np.testing.assert_allclose(col["outer_front_frac"], [1.0, 0.0, 1.0])
    np.testing.assert_allclose(col["outer_behind_frac"], [0.0, 1.0, 0.0])
    # strongest merge probability across the boundary; share of boundary to layout (P_object < .5)
    np.testing.assert_allclose(col["outer_merge_max"], [0.6, 0.2, 0.6])
    np.testing.assert_allclose(col["outer_layout_frac"], [0.75, 0.0, 1.0])
    np.testing.assert_allclose(col["log_metric_area"], np.log([0.25, 0.5, 0.75]))
    np.testing.assert_allclose(col["depth_mean"], [2.0, 3.0, (0.5 * 3 + 0.25 * 2) / 0.75])
    np.testing.assert_allclose(col["extent_horizontal"], [0.0, 0.0, 0.5])   # hypot(0.3, 0.4)
    np.testing.assert_allclose(col["extent_vertical"], [0.0, 0.0, 0.2])
    np.testing.assert_allclose(col["log_count"], np.log1p([1, 3, 1]))
    # without the geometry the metric columns are missing, not invented
    from scenelib.preprocess import MISSING

    F0 = candidate_features(cands, np.zeros(3, np.int64), sp, e, w, blen, obj, sz)
    k = CANDIDATE_FEATURE_NAMES.index("log_metric_area")
    assert (F0[:, k] == MISSING).all()
    with pytest.raises(ValueError, match="sp_geometry"):
        candidate_features(cands, np.zeros(3, np.int64), sp, e, w, blen, obj, sz, sp_geometry=geom[:2])


def test_candidate_pool_counts_identical_candidates():
    sp, e, w, blen, obj, sz, geom = _row_graph()
    extra = np.array([[1, 1, 0], [1, 1, 0], [1, 1, 0], [0, 1, 0]], bool)
    from scenelib.regions import RegionConfig

    cfg = RegionConfig(prim_draws=0, component_thresholds=(), min_pixels=1, max_fraction=1.0)
    cands, seeds, F = candidate_pool(sp, e, w, obj, sz, cfg, 0, boundary_len=blen, extra=extra, sp_geometry=geom)
    k = CANDIDATE_FEATURE_NAMES.index("log_count")
    got = {tuple(c): f for c, f in zip(cands.tolist(), F[:, k])}
    assert got[(True, True, False)] == pytest.approx(np.log1p(3))
    assert got[(False, True, False)] == pytest.approx(np.log1p(1))


class _Forest:
    """Stand-in ranking forest: class-2 probability = its first feature column."""

    classes = [0, 1, 2]

    def __init__(self, names):
        self.feature_names = list(names)

    def predict_proba(self, X):
        assert X.shape[1] == len(self.feature_names)
        p = np.clip(X[:, 0], 0, 1)
        return np.column_stack([1 - p, np.zeros_like(p), p])


def test_ranking_of_an_earlier_feature_subset_reads_its_columns_by_name():
    names = ["log_area", "mean_obj"]
    m = MergeModel(forest=None, ranker=_Forest(names))
    X = np.zeros((2, len(CANDIDATE_FEATURE_NAMES)))
    X[:, CANDIDATE_FEATURE_NAMES.index("log_area")] = [0.25, 1.0]
    np.testing.assert_allclose(m.rank(X), [0.5, 2.0])


def test_region_config_rejects_bad_selection_settings():
    from scenelib.regions import RegionConfig

    for kw, word in (({"diversity": -1.0}, "diversity"), ({"dup_iou": 0.0}, "dup_iou"),
                     ({"dup_iou": 1.5}, "dup_iou"), ({"object_threshold": 2.0}, "object_threshold")):
        with pytest.raises(ValueError, match=word):
            RegionConfig(**kw)
    RegionConfig(diversity=0.0, dup_iou=1.0)
