"""Layout proposals (paper §3.2): plane scan, features, NMS, extents, cut-outs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from scenelib.camera import NYU_CAMERA
from scenelib.layout import (FAMILIES, LayoutConfig, LayoutProposals, PlaneModels, camera_plane_to_room, fill_gaps,
                             nms_planes, plane_features, propose_layout, room_plane_to_camera)
from scenelib.layout.features import _point_set
from scenelib.preprocess import preprocess
from scenelib.render import render
from scenelib.scene import LAYOUT_LABELS, SceneModel

from .layout_rooms import box_room, rotation, trained  # noqa: F401 (fixture)

CAM = NYU_CAMERA.scaled(0.25)


def run(frame, trained):
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    return pre, propose_layout(frame, pre, trained.planes, trained.layout_cfg)


def by_label(lp: LayoutProposals, label: int):
    return [s for s in lp.surfaces if s.label == label]


def room_offset(lp, s):
    return camera_plane_to_room(lp.R_room, s.plane)[1]


def test_floor_with_planted_noisy_plane_found_within_3cm(trained):
    R = rotation(12, 20, 3)
    frame, _, _ = box_room(R, camera=CAM, floor=-1.37, noise=0.01, rng=5,
                           boxes=[([-1.0, -1.37, -3.2], [-0.2, -0.7, -2.5])])
    pre, lp = run(frame, trained)
    floors = by_label(lp, LAYOUT_LABELS["floor"])
    assert len(floors) == 1
    assert abs(room_offset(lp, floors[0]) - (-1.37)) < 0.03
    # the camera-frame plane is the floor: n·p + d = 0 for the true floor point below the camera
    p_floor = R.T @ np.array([0.0, -1.37, -2.0])
    assert abs(floors[0].plane[:3] @ p_floor + floors[0].plane[3]) < 0.03
    assert floors[0].plane[:3] @ (R.T @ np.array([0, 1.0, 0])) > 0.99   # normal into the room (up)


def test_window_hole_is_cut_out(trained):
    R = rotation(-6, 10, 0)
    window = (-0.8, 0.4, -0.3, 0.5)          # x0, x1, y0, y1 on the front wall (room frame)
    frame, _, _ = box_room(R, camera=CAM, front=-3.5, window=window, noise=0.002)
    pre, lp = run(frame, trained)
    # the backdrop seen through the window may be proposed too (as a farther front wall)
    fronts = [s for s in by_label(lp, LAYOUT_LABELS["front_wall"]) if abs(room_offset(lp, s) + 3.5) < 0.05]
    assert len(fronts) == 1 and len(fronts[0].holes) == 1
    hole_room = fronts[0].holes[0] @ lp.R_room.T
    assert np.allclose(hole_room[:, 0].min(), -0.8, atol=0.08) and np.allclose(hole_room[:, 0].max(), 0.4, atol=0.08)
    assert np.allclose(hole_room[:, 1].min(), -0.3, atol=0.08) and np.allclose(hole_room[:, 1].max(), 0.5, atol=0.08)
    # rendering the proposal leaves the wall open at the window (nothing, or what lies beyond)
    # and the wall around it front wall
    rl = render(lp.to_scene(), what="layout")
    p_win = R.T @ np.array([-0.2, 0.1, -3.5])
    u, v = CAM.project(p_win[None])[0]
    d = rl.depth[int(round(v)), int(round(u))]
    assert d == 0 or d > 1.05 * p_win[2]
    u, v = CAM.project((R.T @ np.array([1.0, 0.1, -3.5]))[None])[0]
    assert rl.layout[int(round(v)), int(round(u))] == LAYOUT_LABELS["front_wall"]


def test_nms_keeps_one_of_two_planes_10cm_apart():
    keep = nms_planes(np.array([5, 5]), np.array([-3.0, -3.1]), np.array([0.4, 0.9]), radius=0.15)
    assert keep.tolist() == [1]
    keep = nms_planes(np.array([5, 5, 1]), np.array([-3.0, -3.2, -3.05]), np.array([0.4, 0.9, 0.1]), radius=0.15)
    assert sorted(keep.tolist()) == [0, 1, 2]   # 20 cm apart, or another class: both stay


def test_wall_labels_follow_the_naming_rule(trained):
    R = rotation(-10, 15, 0)                 # turned right by 10°
    frame, gt, _ = box_room(R, camera=CAM, x=(-1.2, 1.4), front=-4.0, noise=0.002)
    pre, lp = run(frame, trained)
    g = render(gt, what="layout").layout
    assert all((g == k).mean() > 0.03 for k in (1, 3, 4, 5))
    names = sorted({s.name for s in lp.surfaces})
    assert {"floor", "left_wall", "right_wall", "front_wall"} <= set(names)
    left = by_label(lp, 3)[0]
    right = by_label(lp, 4)[0]
    assert abs(room_offset(lp, left) + 1.2) < 0.05 and abs(room_offset(lp, right) - 1.4) < 0.05
    # inward normals: the left wall faces the camera's right (+x), the right wall its left
    assert left.plane[0] > 0.5 and right.plane[0] < -0.5
    # and they agree with the GT labels pixel by pixel
    p = render(lp.to_scene(), what="layout").layout
    m = g > 0
    assert (p[m] == g[m]).mean() > 0.93


def test_layout_of_furnished_room_beats_visible_only(trained):
    R = rotation(-10, 18, 2)
    boxes = [([-1.5, -1.3, -3.0], [-0.3, -0.2, -2.4]), ([0.3, -1.3, -3.5], [1.6, 0.3, -3.0])]
    frame, gt, _ = box_room(R, camera=CAM, x=(-2.0, 2.0), front=-3.6, boxes=boxes, noise=0.004)
    pre, lp = run(frame, trained)
    full = render(gt)
    g = render(gt, what="layout")
    p = render(lp.to_scene(), what="layout")
    occ = (g.layout > 0) & (full.instance >= 0)
    assert occ.mean() > 0.1
    assert (p.layout[occ] == g.layout[occ]).mean() > 0.9
    # occluded layout depth is recovered, the sensor's is off by the object's depth gap
    d_ours = np.abs(p.depth[occ] - g.depth[occ]).mean()
    d_sensor = np.abs(frame.depth[occ] - g.depth[occ]).mean()
    assert d_ours < 0.5 * d_sensor


def test_plane_features_hand_computed():
    class P:  # a 4-point set: two on the plane y = -1 (normal up), one 1 m behind, one off-normal
        pass
    ps = P()
    ps.P = np.array([[0, -1.0, -2], [1, -1.0, -2], [0, -2.5, -2], [0, -1.0, -1]])
    ps.Nrm = np.array([[0, 1.0, 0], [0, 1.0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    ps.r = np.linalg.norm(ps.P, axis=1)
    ps.probs = np.array([[1, 0, 0, 0], [0.5, 0, 0, 0.5], [1, 0, 0, 0], [0, 1, 0, 0.0]], float)
    cfg = LayoutConfig()
    F = plane_features(ps, 1, np.array([-1.0]), cfg)[0]
    # f1: points 0 and 1 (distance 0, angle 0) count 1 each; point 2 is 1.5 m off; point 3 is 90° off
    assert np.isclose(F[0], 2 / 4, atol=1e-6)
    assert np.isclose(F[1], 1.5 / 4, atol=1e-6) and np.isclose(F[4], 0.5 / 4, atol=1e-6)
    assert np.isclose(F[5], 1 / 4)                     # f6: only point 2 is ≥ 3 % behind
    assert np.isclose(F[6], (2 / 4) / (1 / 4 + 1 / 4))  # f7 = f1 / (f6 + 1/N)
    assert F[11] == 0.0                                # no prior without models


def test_plane_conversions_round_trip():
    R = rotation(25, 14, -3)
    for label, (axis, sign) in FAMILIES.items():
        o = sign * 1.7
        plane = room_plane_to_camera(R, axis, sign, o)
        ax, off, ang = camera_plane_to_room(R, plane)
        assert ax == axis and np.isclose(off, o) and ang < 1e-6
        assert plane[3] > 0                             # camera inside: n·0 + d > 0


def test_proposals_round_trip_and_empty_results(trained):
    frame, _, _ = box_room(rotation(4, 16, 1), camera=CAM, window=(-0.5, 0.5, 0.0, 0.6))
    pre, lp = run(frame, trained)
    arrays, attrs = lp.to_store()
    json.dumps(attrs)
    back = LayoutProposals.from_store(arrays, attrs)
    assert back.to_scene().equals(lp.to_scene())
    assert np.array_equal(back.kept, lp.kept)
    # without a Manhattan frame: planes in the assumed frame, said so; or, if asked, an empty typed result
    pre.frame.found = False
    pre.frame.message = "no Manhattan frame found: test"
    assumed = propose_layout(frame, pre, trained.planes, trained.layout_cfg)
    assert assumed.surfaces and "assumed room frame" in assumed.message
    empty = propose_layout(frame, pre, trained.planes, replace(trained.layout_cfg, without_frame="empty"))
    assert empty.surfaces == [] and "no Manhattan frame" in empty.message
    assert empty.candidates.features.shape == (0, 12)
    with pytest.raises(ValueError, match="PlaneModels"):
        propose_layout(frame, pre, None)


def test_plane_models_round_trip(trained):
    arrays, attrs = trained.planes.to_store()
    json.dumps(attrs)
    back = PlaneModels.from_store(arrays, attrs)
    X = np.random.default_rng(0).normal(size=(5, 12))
    assert np.allclose(back.score(3, X), trained.planes.score(3, X))
    with pytest.raises(ValueError, match="format"):
        PlaneModels.from_store(arrays, {"format": "pickle"})


def test_fill_gaps_backs_a_window_with_the_backdrop_seen_through_it(trained):
    R = rotation(-6, 10, 0)
    frame, gt, _ = box_room(R, camera=CAM, front=-3.5, window=(-0.8, 0.4, -0.3, 0.5), noise=0.002)
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    # the true room (window cut out): only the backdrop 1 m behind the window is observed and uncovered
    extra = fill_gaps(pre, list(gt.layouts), LayoutConfig())
    # (the part away from the window edges first, then the ring along them; the normals along the
    # jamb-less left window edge may add a thin wall there)
    assert 1 <= len(extra) <= 3
    assert [e.id for e in extra] == list(range(max(s.id for s in gt.layouts) + 1, len(gt.layouts) + len(extra)))
    fronts = [e for e in extra if e.label == LAYOUT_LABELS["front_wall"]]
    assert fronts and all(abs(camera_plane_to_room(R, e.plane)[1] - (-4.5)) < 0.03 for e in fronts)
    for e in extra:                          # nothing beyond the window's neighbourhood
        xy = (e.polygon @ R.T)[:, :2]
        assert xy[:, 0].min() > -1.2 and xy[:, 0].max() < 0.8 and xy[:, 1].min() > -0.7 and xy[:, 1].max() < 0.9
    # it covers the window: a ray through the window centre now meets it at the backdrop depth
    p = R.T @ np.array([-0.2, 0.1, -4.5])
    u, v = CAM.project(p[None])[0]
    rl = render(SceneModel(CAM, R, list(gt.layouts) + extra, []), what="layout")
    assert abs(rl.depth[int(round(v)), int(round(u))] - p[2]) < 0.05
    # a closed room has no gap
    frame2, gt2, _ = box_room(R, camera=CAM, front=-3.5, noise=0.002)
    pre2 = preprocess(frame2, trained.preprocess_models, trained.preprocess_cfg)
    assert fill_gaps(pre2, list(gt2.layouts), LayoutConfig()) == []


def _candidates(planes):
    from scenelib.layout import PlaneCandidates

    labels = np.array([LAYOUT_LABELS[n] for n, _ in planes])
    offsets = np.array([o for _, o in planes], float)
    return PlaneCandidates(labels, offsets, np.zeros((len(planes), 12)), np.ones(len(planes)))


def test_consistency_drops_an_object_face_taken_for_a_wall_and_keeps_the_room(trained):
    """The side of a wardrobe standing by the left wall, proposed as a second left wall 1 m
    inside the room, cuts the floor and the front wall off at its plane: the consistency
    rule drops it, and only it."""
    from scenelib.layout import layout_consistency_cost, surfaces_from_planes
    from scenelib.layout.consistency import _select_consistent

    R = rotation(-5, 12, 0)
    frame, _, _ = box_room(R, camera=CAM, front=-4.0, noise=0.002,
                           boxes=[([-2.0, -1.3, -3.0], [-1.0, 0.8, -2.2], "wardrobe")])
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    true = [("floor", -1.3), ("left_wall", -2.0), ("right_wall", 2.2), ("front_wall", -4.0)]
    cand = _candidates(true + [("left_wall", -1.0)])  # room-frame offsets: x of the walls, y of the floor
    cfg = LayoutConfig()
    keep, surfaces, dropped = _select_consistent(pre, cand, np.arange(5), cfg)
    assert sorted(keep.tolist()) == [0, 1, 2, 3], dropped
    assert len(dropped) == 1 and "left_wall at -1.00" in dropped[0]
    # a correct layout is left as it is
    keep2, _, dropped2 = _select_consistent(pre, _candidates(true), np.arange(4), cfg)
    assert sorted(keep2.tolist()) == [0, 1, 2, 3] and dropped2 == []
    # the true layout explains the observed depth better than with the wardrobe's side
    with_face = surfaces_from_planes(pre, cand.labels, cand.offsets, cand.scores, cfg)
    assert layout_consistency_cost(pre, surfaces, cfg) < layout_consistency_cost(pre, with_face, cfg) - 5e-4
    assert layout_consistency_cost(pre, [], cfg) == pytest.approx(cfg.consistency_tau)  # nothing covered


def test_one_floor_and_ceiling_with_desks_and_shelves(trained):
    """Desk and shelf tops face up below the camera like the floor: they are no second floor."""
    R = rotation(-8, 22, 2)
    boxes = [([-1.6, -1.35, -3.4], [-0.2, -0.6, -2.6], "desk"), ([0.2, -1.35, -3.0], [1.6, -0.9, -2.2], "table"),
             ([1.0, -1.35, -3.9], [1.9, 0.2, -3.4], "shelf")]
    frame, _, _ = box_room(R, camera=CAM, floor=-1.35, ceiling=1.2, noise=0.006, rng=3, boxes=boxes)
    pre, lp = run(frame, trained)
    floors, ceilings = by_label(lp, 1), by_label(lp, 2)
    assert len(floors) == 1 and len(ceilings) <= 1, lp.message
    assert room_offset(lp, floors[0]) == pytest.approx(-1.35, abs=0.03)
    if ceilings:
        assert room_offset(lp, ceilings[0]) == pytest.approx(1.2, abs=0.05)


def test_one_floor_rule_picks_the_measured_floor():
    from types import SimpleNamespace

    from scenelib.layout import PlaneCandidates
    from scenelib.layout.proposals import _one_floor_ceiling

    cand = PlaneCandidates(np.array([1, 1, 1, 2, 2, 5]), np.array([-0.7, -1.3, -1.9, 0.4, 1.3, -3.0]),
                           np.zeros((6, 12)), np.array([2.0, 1.0, 0.5, 1.0, 0.2, 1.0]))
    keep = np.arange(6)
    k, dropped = _one_floor_ceiling(SimpleNamespace(floor_y=-1.31), cand, keep, LayoutConfig())
    assert sorted(k.tolist()) == [1, 4, 5] and len(dropped) == 3
    # without a measured floor: the lowest floor-class plane
    k, _ = _one_floor_ceiling(SimpleNamespace(floor_y=float("nan")), cand, keep, LayoutConfig())
    assert sorted(k.tolist()) == [2, 4, 5]


def test_surfaces_beyond_the_observed_range_are_dropped(trained):
    from scenelib.layout.proposals import _within_range
    from scenelib.scene import LayoutSurface

    frame, _, _ = box_room(rotation(0, 15, 0), camera=CAM)
    pre, lp = run(frame, trained)
    R = pre.R_room
    r_max = np.percentile(np.linalg.norm(pre.points_room().reshape(-1, 3)[pre.depth.ravel() > 0], axis=1), 99.5)
    far = LayoutSurface(5, room_plane_to_camera(R, 2, -1, -(r_max + 3.0)),
                        np.array([[-1, -1, -(r_max + 3.0)], [1, -1, -(r_max + 3.0)], [1, 1, -(r_max + 3.0)],
                                  [-1, 1, -(r_max + 3.0)]]) @ R, id=99)
    wide = [s for s in lp.surfaces if s.label == 1][0]
    Pw = wide.polygon @ R.T
    Pw[:, [0, 2]] *= 10.0                        # a floor reaching 10× too far
    wide.polygon = Pw @ R
    kept, notes = _within_range(pre, list(lp.surfaces) + [far], LayoutConfig())
    assert all(s is not far for s in kept) and any("away" in n for n in notes)
    P = wide.polygon @ R.T
    obs = pre.points_room().reshape(-1, 3)[pre.depth.ravel() > 0]
    assert P[:, 0].max() <= max(obs[:, 0].max(), 0) + LayoutConfig().range_margin + 1e-6
    assert P[:, 2].min() >= min(obs[:, 2].min(), 0) - LayoutConfig().range_margin - 1e-6


def test_floor_height_is_not_a_table_top_with_points_under_it():
    from scenelib.preprocess import floor_height

    rng = np.random.default_rng(1)
    up = np.array([0.0, 1.0, 0.0])
    top = np.column_stack([rng.uniform(-1, 1, 6000), rng.normal(-0.65, 0.01, 6000), rng.uniform(-3, -2, 6000)])
    floor = np.column_stack([rng.uniform(-2, 2, 400), rng.normal(-1.42, 0.01, 400), rng.uniform(-4, -3, 400)])
    # clothes / legs / cabinet fronts down to the floor: many points below the top, not facing up
    sides = np.column_stack([rng.uniform(-2, 2, 3000), rng.uniform(-1.4, -0.7, 3000), rng.uniform(-3.5, -2, 3000)])
    P = np.vstack([top, floor, sides])
    N = np.vstack([np.tile(up, (6400, 1)), np.tile([0.0, 0.0, 1.0], (3000, 1))])
    assert floor_height(P, N) == pytest.approx(-1.42, abs=0.02)
    # without the floor's own points no floor is measured (rather than the table top)
    assert np.isnan(floor_height(np.vstack([top, sides]), np.vstack([np.tile(up, (6000, 1)),
                                                                     np.tile([0.0, 0.0, 1.0], (3000, 1))])))


def test_unseen_floor_closes_at_the_lowest_point_when_the_prior_is_higher(trained):
    # a level camera 2.4 m up in a 4 m deep room: the floor is out of view; the walls are seen
    # down to about 1.6 m below the camera, lower than the prior's most likely floor
    frame, _, _ = box_room(rotation(), floor=-2.4, front=-4.0, camera=CAM)
    pre, lp = run(frame, trained)
    assert not np.isfinite(pre.floor_y)
    floors = by_label(lp, LAYOUT_LABELS["floor"])
    assert len(floors) == 1 and "floor from the prior" in lp.message
    ps = _point_set(pre)
    lowest = float(np.percentile(ps.P[:, 1], 0.5))
    prior = trained.planes.prior_grid[int(np.argmax(trained.planes.prior_logpdf[0]))]
    assert lowest < prior
    assert room_offset(lp, floors[0]) == pytest.approx(lowest, abs=0.01)
