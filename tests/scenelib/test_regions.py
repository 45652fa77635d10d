"""Region proposals: randomized Prim's recovers a planted object; annotated mode."""

import numpy as np
import pytest

from scenelib.regions import (RegionConfig, RegionProposals, annotated_regions, merging_costs,
                              propose_regions)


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
    boundary = np.where(inside[edges[:, 0]] != inside[edges[:, 1]], 0.9, 0.1)
    truth = inside[sp]
    return sp, edges, boundary, objectness, sizes, truth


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


def test_merging_cost_formula():
    edges = np.array([[0, 1]])
    c = merging_costs(edges, np.array([0.2]), np.array([1.0, 0.5]))
    # adding 1 (objectness 0.5) to a region holding 0: 1 - 0.8*0.5 = 0.6; reverse: 1 - 0.8*1 = 0.2
    np.testing.assert_allclose(c, [[0.6, 0.2]])


def test_no_object_superpixels_gives_empty_typed_result():
    sp, edges, boundary, objectness, sizes, _ = planted_scene()
    props = propose_regions(sp, edges, boundary, np.zeros_like(objectness), sizes, rng=0)
    assert len(props) == 0 and props.membership.shape == (0, len(sizes))
    assert props.masks().shape == (0,) + sp.shape


def test_invalid_inputs_raise():
    sp, edges, boundary, objectness, sizes, _ = planted_scene()
    with pytest.raises(ValueError, match="boundary"):
        propose_regions(sp, edges, boundary[:-1], objectness, sizes)
    with pytest.raises(ValueError, match="superpixels"):
        propose_regions(sp.astype(float), edges, boundary, objectness, sizes)
    with pytest.raises(ValueError, match="objectness"):
        propose_regions(sp, edges, boundary, objectness * 2, sizes)


def test_store_round_trip_and_annotated_mode():
    inst = np.zeros((6, 8), np.int32)
    inst[1:3, 1:4] = 5
    inst[4:6, 5:8] = 2
    props = annotated_regions(inst)
    assert list(props.instance_ids) == [2, 5] and props.mode == "annotated"
    m = props.masks()
    np.testing.assert_array_equal(m[0], inst == 2)
    np.testing.assert_array_equal(m[1], inst == 5)
    arrays, attrs = props.to_store()
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    back = RegionProposals.from_store(arrays, attrs)
    np.testing.assert_array_equal(back.masks(), m)
    assert back.mode == "annotated" and list(back.instance_ids) == [2, 5]
