"""Region proposals: randomized Prim's with merge probabilities recovers a planted object, ranking,
3D proposals; annotated mode."""

import numpy as np
import pytest

from scenelib.regions import (CANDIDATE_FEATURE_NAMES, RegionConfig, RegionProposals, annotated_regions,
                              candidate_pool, components_3d, propose_regions, select_regions)


def grid_graph(H=60, W=80, cell=10):
    """Square superpixels of ``cell`` px and their 4-adjacency."""
    rows, cols = H // cell, W // cell
    r, c = np.mgrid[0:H, 0:W]
    sp = ((r // cell) * cols + c // cell).astype(np.int32)
    edges = []
    for i in range(rows):
        for j in range(cols):
            s = i * cols + j
            if j + 1 < cols:
                edges.append((s, s + 1))
            if i + 1 < rows:
                edges.append((s, s + cols))
    sizes = np.bincount(sp.ravel())
    return sp, np.array(edges), sizes, rows, cols


def planted_scene():
    sp, edges, sizes, rows, cols = grid_graph()
    # planted object: superpixel rows 1..3, cols 2..4 (a 30x30 px square)
    obj_sp = np.array([i * cols + j for i in range(1, 4) for j in range(2, 5)])
    inside = np.zeros(rows * cols, bool)
    inside[obj_sp] = True
    objectness = np.where(inside, 0.9, 0.0)
    objectness[rows * cols - 1] = 0.5          # one weakly object-like superpixel elsewhere
    # merge probability: low across the object's outline, high elsewhere
    merge = np.where(inside[edges[:, 0]] != inside[edges[:, 1]], 0.1, 0.9)
    truth = inside[sp]
    return sp, edges, merge, objectness, sizes, truth


def test_prim_recovers_planted_object_and_seeds_avoid_layout():
    sp, edges, boundary, objectness, sizes, truth = planted_scene()
    props = propose_regions(sp, edges, boundary, objectness, sizes, RegionConfig(num_proposals=30), rng=0)
    assert 1 <= len(props) <= 30
    masks = props.masks()
    assert masks.shape == (len(props),) + sp.shape
    inter = (masks & truth).sum((1, 2))
    union = (masks | truth).sum((1, 2))
    assert (inter / union).max() > 0.8
    assert (objectness[props.seeds] > 0).all()      # never a layout (objectness 0) seed
    # the masks agree with membership and pixel counts
    np.testing.assert_array_equal(masks.sum((1, 2)), props.pixel_counts())
    for m, (r0, r1, c0, c1) in zip(masks, props.boxes()):      # each region's tight bounding box
        rr, cc = np.nonzero(m)
        assert (r0, r1, c0, c1) == (rr.min(), rr.max() + 1, cc.min(), cc.max() + 1)
    # no two kept regions are near-duplicates
    for a in range(len(props)):
        for b in range(a):
            iou = (masks[a] & masks[b]).sum() / (masks[a] | masks[b]).sum()
            assert iou <= 0.9 + 1e-9


def test_deterministic_under_seeded_rng_and_differs_across_seeds():
    args = planted_scene()[:5]
    cfg = RegionConfig(num_proposals=20)
    a = propose_regions(*args, cfg, rng=np.random.default_rng(7))
    b = propose_regions(*args, cfg, rng=np.random.default_rng(7))
    c = propose_regions(*args, cfg, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.membership, b.membership)
    np.testing.assert_array_equal(a.seeds, b.seeds)
    assert not (a.membership.shape == c.membership.shape and (a.membership == c.membership).all()
                and (a.seeds == c.seeds).all())


def test_planted_object_is_ranked_first_and_ranker_orders_the_list():
    sp, edges, merge, objectness, sizes, truth = planted_scene()
    props = propose_regions(sp, edges, merge, objectness, sizes, RegionConfig(num_proposals=10), rng=0)
    m0 = props.mask(0)
    assert (m0 & truth).sum() / (m0 | truth).sum() == 1.0      # the exact object, best ranked
    assert np.all(np.diff(props.scores) <= 1e-12)              # best first
    # a ranker that prefers small regions puts the smallest first
    small = propose_regions(sp, edges, merge, objectness, sizes, RegionConfig(num_proposals=10), rng=0,
                            ranker=lambda f: -f[:, CANDIDATE_FEATURE_NAMES.index("log_area")])
    counts = small.pixel_counts()
    assert counts[0] == counts.min()


def test_candidate_pool_features_and_components():
    sp, edges, merge, objectness, sizes, truth = planted_scene()
    cands, seeds, feats = candidate_pool(sp, edges, merge, objectness, sizes, RegionConfig(prim_draws=5), rng=0)
    assert feats.shape == (len(cands), len(CANDIDATE_FEATURE_NAMES))
    assert len(np.unique(np.packbits(cands, axis=1), axis=0)) == len(cands)   # distinct
    obj_sp = np.unique(sp[truth])
    exact = [(c.nonzero()[0].tolist() == obj_sp.tolist()) for c in cands]
    assert any(exact)
    f = feats[int(np.argmax(exact))]
    assert f[CANDIDATE_FEATURE_NAMES.index("outer_merge_mean")] == pytest.approx(0.1)
    assert f[CANDIDATE_FEATURE_NAMES.index("inner_merge_mean")] == pytest.approx(0.9)
    assert f[CANDIDATE_FEATURE_NAMES.index("bbox_fill")] == pytest.approx(1.0)


def test_select_regions_suppresses_near_duplicates():
    cands = np.array([[1, 1, 1, 0], [1, 1, 1, 1], [0, 0, 0, 1]], bool)
    sizes = np.array([10, 10, 10, 1])
    keep = select_regions(cands, np.array([0.5, 0.9, 0.1]), sizes, 3, 0.9)
    assert keep.tolist() == [1, 2]      # 0 duplicates 1 (IoU 30/31)
    keep = select_regions(cands, np.array([0.5, 0.9, 0.1]), sizes, 1, 0.99)
    assert keep.tolist() == [1]


def test_no_object_superpixels_gives_empty_typed_result():
    sp, edges, merge, objectness, sizes, _ = planted_scene()
    props = propose_regions(sp, edges, merge, np.zeros_like(objectness), sizes, rng=0)
    assert len(props) == 0 and props.membership.shape == (0, len(sizes))
    assert props.masks().shape == (0,) + sp.shape


def test_invalid_inputs_raise():
    sp, edges, merge, objectness, sizes, _ = planted_scene()
    with pytest.raises(ValueError, match="merge_prob"):
        propose_regions(sp, edges, merge[:-1], objectness, sizes)
    with pytest.raises(ValueError, match="merge probabilities"):
        propose_regions(sp, edges, merge * 2, objectness, sizes)
    with pytest.raises(ValueError, match="superpixels"):
        propose_regions(sp.astype(float), edges, merge, objectness, sizes)
    with pytest.raises(ValueError, match="objectness"):
        propose_regions(sp, edges, merge, objectness * 2, sizes)
    with pytest.raises(ValueError, match="extra"):
        propose_regions(sp, edges, merge, objectness, sizes, extra=np.zeros((2, 3), bool))


def test_store_round_trip_and_annotated_mode():
    inst = np.zeros((6, 8), np.int32)
    inst[1:3, 1:4] = 5
    inst[4:6, 5:8] = 2
    props = annotated_regions(inst)
    assert list(props.instance_ids) == [2, 5] and props.mode == "annotated"
    m = props.masks()
    np.testing.assert_array_equal(m[0], inst == 2)
    np.testing.assert_array_equal(m[1], inst == 5)
    np.testing.assert_array_equal(props.boxes(), [[4, 6, 5, 8], [1, 3, 1, 4]])   # tight (r0, r1, c0, c1)
    arrays, attrs = props.to_store()
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    back = RegionProposals.from_store(arrays, attrs)
    np.testing.assert_array_equal(back.masks(), m)
    assert back.mode == "annotated" and list(back.instance_ids) == [2, 5]


class _Graph:
    """A minimal stand-in of scenelib.region_learning.RegionGraph for the 3D proposals."""

    def __init__(self, pts, nrm, sp, floor_y=0.0):
        self.points_room, self.normals_room, self.superpixels = pts, nrm, sp
        self.valid = np.ones(sp.shape, bool)
        self.floor_y = floor_y

    @property
    def n_superpixels(self):
        return int(self.superpixels.max()) + 1


def test_components_3d_separates_objects_and_splits_at_a_support_height():
    # 1 px = one point; three superpixels: a table top (0.7 m, facing up), a box standing on it
    # and, far away, a chair seat
    h, w = 20, 60
    pts = np.zeros((h, w, 3))
    nrm = np.zeros((h, w, 3))
    nrm[..., 1] = 1.0
    sp = np.zeros((h, w), np.int32)
    r, c = np.mgrid[0:h, 0:w]
    # table top: x 0..1 m, z 0..0.5 m at y 0.7 (columns 0..29)
    top = c < 30
    pts[top] = np.stack([c[top] / 30.0, np.full(top.sum(), 0.7), r[top] / 40.0], -1)
    # box on the table: columns 30..39, a vertical face from 0.71 to 0.9 m right above the table
    box = (c >= 30) & (c < 40)
    pts[box] = np.stack([0.4 + (c[box] - 30) / 100.0, 0.71 + r[box] / 100.0, np.full(box.sum(), 0.25)], -1)
    nrm[box] = [0.0, 0.0, 1.0]
    sp[box] = 1
    # chair seat: far from both
    seat = c >= 40
    pts[seat] = np.stack([3.0 + (c[seat] - 40) / 40.0, np.full(seat.sum(), 0.45), r[seat] / 40.0], -1)
    sp[seat] = 2
    g = _Graph(pts, nrm, sp)
    cfg = RegionConfig(voxel_sizes=(0.05,), support_min_pixels=50)
    regs = components_3d(g, np.array([0.9, 0.9, 0.9]), cfg)
    sets = {tuple(np.flatnonzero(m)) for m in regs}
    assert (0, 1) in sets            # table + box touch: one component
    assert (2,) in sets              # the seat alone
    assert (1,) in sets and (0,) in sets   # split at the table's height: the box, the table
    # layout (low P_object) superpixels are never part of a 3D proposal
    regs = components_3d(g, np.array([0.9, 0.1, 0.9]), cfg)
    assert not regs[:, 1].any()
