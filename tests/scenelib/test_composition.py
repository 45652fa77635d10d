"""Composition: depth term clipping by hand, incremental cost = from scratch, true object chosen."""

import numpy as np
import pytest

from scenelib.composition import (Composition, CompositionConfig, _State, compose, depth_term,
                                  prepare_candidates, selection_cost)
from scenelib.fitting import pose_to_camera
from scenelib.render import render
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, chair_mesh, layouts, planted_scene, room_from_camera


def test_depth_term_noise_floor_and_factor_two_clip():
    I = np.full(7, 2.0)
    d = np.array([2.0 * 1.02, 2.0 / 1.03, 4.0, 1.0, 3.0, 10.0, 0.0])
    c = depth_term(d, I)
    # within 3 %: 0; a factor of 2 either way: exactly 1; beyond: clipped to 1; not rendered: 1
    np.testing.assert_allclose(c[[0, 1]], 0, atol=1e-12)
    np.testing.assert_allclose(c[[2, 3, 5, 6]], 1, atol=1e-12)
    # 1.5x: (log2 1.5 - log2 1.03) / (1 - log2 1.03) = (0.5849625 - 0.0426443) / 0.9573557
    assert c[4] == pytest.approx(0.5664752, abs=1e-6)
    assert depth_term(np.array([3.0]), np.array([0.0]))[0] == 0     # no observation: no cost


def _candidates(scene, r):
    """True chair, a decoy 0.6 m to the side, and a duplicate 8 cm too far back."""
    true = scene.objects[0]
    mask = r.instance == true.id
    v, f = true.vertices, true.faces
    R = scene.room_from_camera

    def moved(dxyz_room, region, rid):
        T = true.object_to_camera.copy()
        T[:3, 3] += R.T @ np.asarray(dxyz_room, float)
        return SceneObject(v, f, T, "chair", exemplar="lib/chair", source_region=rid), region

    decoy_mask = np.roll(mask, 30, axis=1)
    return [moved([0.6, 0, 0], decoy_mask, 1),
            (SceneObject(v, f, true.object_to_camera, "chair", exemplar="lib/chair", source_region=0), mask),
            moved([0, 0, -0.08], mask, 0)]


def test_incremental_state_matches_from_scratch_cost():
    scene, r, _, _ = planted_scene()
    cands = _candidates(scene, r)
    P = (r.instance >= 0).astype(float) * 0.8 + 0.1
    cfg = CompositionConfig(work_width=80)
    prep = prepare_candidates(r.depth, CAM, P, scene.layouts, [c[0] for c in cands], [c[1] for c in cands], cfg)
    assert prep.stride == 2 and prep.depth.shape == (60, 80)
    st = _State(prep, cfg)
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(st.terms, selection_cost(prep, [], cfg))
    for _ in range(25):
        c = int(rng.integers(len(prep.models)))
        st.toggle(c)
        np.testing.assert_allclose(st.terms, selection_cost(prep, np.flatnonzero(st.sel), cfg), atol=1e-6)
        # the compiled deltas of adding any unselected model equal its own toggle's
        adds = np.flatnonzero(~st.sel)
        st.cache[:] = np.nan
        st._fill(adds)
        one_by_one = np.array([st._toggle(int(a), apply=False) for a in adds]).reshape(-1, 4)
        np.testing.assert_allclose(st.cache[adds], one_by_one, rtol=1e-12, atol=1e-9)
        assert (one_by_one[:, 0] != 0).any()
    # both chairs of region 0 selected: region term = pixels counted twice, overlap3d > 0
    sel = [0, 1, 3, 4]
    terms = selection_cost(prep, sel, cfg)
    assert terms[2] > 0 and terms[3] > 0


def test_compose_picks_true_object_over_decoy_and_duplicate():
    scene, r, _, _ = planted_scene()
    cands = _candidates(scene, r)
    P = np.where(r.instance >= 0, 0.9, 0.05)
    comp = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80),
                   room_from_camera=scene.room_from_camera)
    assert list(comp.selected_objects) == [1]
    assert sorted(comp.selected_layouts) == [0, 1]
    assert comp.terms["depth"] < 1.0 and comp.terms["overlap3d"] == 0
    got = render(comp.scene)
    assert np.abs(got.depth - r.depth).max() < 1e-4
    arrays, attrs = comp.to_store()
    back = Composition.from_store(arrays, attrs)
    assert back.scene.equals(comp.scene) and back.terms == comp.terms


def test_compose_without_candidates_selects_layout_only():
    scene, r, _, _ = planted_scene()
    comp = compose(r.depth, CAM, np.zeros(CAM.shape), scene.layouts, [], CompositionConfig(work_width=80))
    assert len(comp.selected_objects) == 0 and sorted(comp.selected_layouts) == [0, 1]


def test_annotated_mode_one_model_per_region():
    scene, r, _, _ = planted_scene()
    cands = _candidates(scene, r)
    # a second region with a single poor candidate must still get its model
    P = np.where(r.instance >= 0, 0.9, 0.05)
    comp = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80), mode="annotated")
    regions = sorted(cands[i][0].source_region for i in comp.selected_objects)
    assert regions == [0, 1]
    assert 1 in comp.selected_objects and 2 not in comp.selected_objects


def test_invalid_inputs():
    scene, r, _, _ = planted_scene()
    with pytest.raises(ValueError, match="p_object"):
        compose(r.depth, CAM, np.full(CAM.shape, 2.0), scene.layouts, [])
    with pytest.raises(ValueError, match="mode"):
        compose(r.depth, CAM, np.zeros(CAM.shape), scene.layouts, [], mode="gt")
    with pytest.raises(ValueError, match="region mask"):
        compose(r.depth, CAM, np.zeros(CAM.shape), scene.layouts,
                [(scene.objects[0], np.zeros((5, 5), bool))])


def _against_wall(gap_m):
    """A flat panel fitted to wall points: its front ``gap_m`` behind the front wall (room z = -5)."""
    R = room_from_camera()
    import trimesh

    m = trimesh.creation.box([2.0, 1.2, 0.2])
    T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, 0.2, -5.0 - gap_m - 0.1]))
    obj = SceneObject(np.asarray(m.vertices), np.asarray(m.faces), T, "picture", exemplar="lib/panel",
                      source_region=0)
    wall_scene = SceneModel(CAM, R, layouts(R), [])
    r_wall = render(wall_scene)                                   # observed: the flat wall
    r_obj = render(SceneModel(CAM, R, [], [obj]))
    mask = r_obj.instance >= 0
    return wall_scene, r_wall, obj, mask


@pytest.mark.parametrize("gap_m", [0.03, 0.08])
def test_object_against_wall_within_noise_is_drawn_in_front_and_wall_kept(gap_m):
    scene, r, obj, mask = _against_wall(gap_m)
    assert mask.sum() > 1000 and (r.depth[mask] > 0).all()
    P = np.where(mask, 0.9, 0.05)                                 # the classifier calls the panel an object
    cfg = CompositionConfig(work_width=80)
    comp = compose(r.depth, CAM, P, scene.layouts, [(obj, mask)], cfg, room_from_camera=scene.room_from_camera)
    # the object within sensor noise behind the wall is on the wall: it is selected and not hidden by it,
    # and the wall (visible around it) stays
    assert sorted(comp.selected_layouts) == [0, 1]
    assert list(comp.selected_objects) == [0]
    prep = prepare_candidates(r.depth, CAM, P, scene.layouts, [obj], [mask], cfg)
    wall_only, both = selection_cost(prep, [0, 1], cfg), selection_cost(prep, [0, 1, 2], cfg)
    assert both[1] < wall_only[1] - 0.5 * mask.sum() / 4         # object term: panel pixels count as object
    assert both[0] <= wall_only[0] + 1e-9                         # depth within noise either way


def test_object_far_behind_a_wall_stays_hidden():
    scene, r, obj, mask = _against_wall(0.6)                      # 12 % behind: outside the room
    P = np.where(mask, 0.9, 0.05)
    cfg = CompositionConfig(work_width=80)
    prep = prepare_candidates(r.depth, CAM, P, scene.layouts, [obj], [mask], cfg)
    np.testing.assert_allclose(selection_cost(prep, [0, 1, 2], cfg)[:2], selection_cost(prep, [0, 1], cfg)[:2])
    comp = compose(r.depth, CAM, P, scene.layouts, [(obj, mask)], cfg)
    assert sorted(comp.selected_layouts) == [0, 1] and len(comp.selected_objects) == 0


def test_layout_hidden_behind_selected_objects_is_kept():
    """A wall entirely behind a selected object leaves the cost unchanged: the room stays complete."""
    R = room_from_camera()
    import trimesh

    m = trimesh.creation.box([9.0, 3.6, 0.3])                     # wider and taller than the wall's view
    T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, 0.5, -4.5]))
    obj = SceneObject(np.asarray(m.vertices), np.asarray(m.faces), T, "cabinet", exemplar="lib/c", source_region=0)
    scene = SceneModel(CAM, R, layouts(R), [obj])
    r = render(scene)
    wall_px = render(SceneModel(CAM, R, [scene.layouts[1]], [])).depth > 0
    assert wall_px.any() and (r.instance[wall_px] >= 0).all()     # the wall is nowhere visible
    P = np.where(r.instance >= 0, 0.9, 0.05)
    cands = [(obj, r.instance >= 0)]
    for keep, want in ((0.0, [0]), (1.0, [0, 1])):
        comp = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80, closure_weight=keep))
        assert list(comp.selected_objects) == [0]
        assert sorted(comp.selected_layouts) == want


def test_compose_confines_selected_objects_to_the_room():
    """A cabinet whose hidden back reaches 0.2 m through the wall is compressed onto it by composition."""
    R = room_from_camera()
    import trimesh

    m = trimesh.creation.box([1.0, 1.0, 0.6])
    T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, -1.3 + 0.5, -4.9]))   # room z from -5.2 to -4.6
    obj = SceneObject(np.asarray(m.vertices), np.asarray(m.faces), T, "cabinet", exemplar="lib/c", source_region=0)
    scene = SceneModel(CAM, R, layouts(R), [obj])
    r = render(scene)
    P = np.where(r.instance >= 0, 0.9, 0.05)
    cands = [(obj, r.instance >= 0)]
    loose = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80, confine=False),
                    room_from_camera=R)
    comp = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80), room_from_camera=R)
    assert list(comp.selected_objects) == [0] == list(loose.selected_objects)
    z = lambda c: (c.scene.objects[0].camera_vertices() @ R.T)[:, 2]  # noqa: E731
    assert z(loose).min() == pytest.approx(-5.2, abs=1e-6) and loose.notes == []
    assert z(comp).min() == pytest.approx(-5.0, abs=1e-6) and z(comp).max() == pytest.approx(-4.6, abs=1e-6)
    assert len(comp.notes) == 1 and "front_wall" in comp.notes[0]
    assert comp.scene.confine_objects() == []                        # confining again (as parse did) is a no-op
    back = Composition.from_store(*comp.to_store())
    assert back.notes == comp.notes and back.scene.equals(comp.scene)


def test_term_weights_validated():
    assert CompositionConfig(term_weights=[1, 1, 1, 0]).term_weights == (1.0, 1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="term_weights"):
        CompositionConfig(term_weights=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="term_weights"):
        CompositionConfig(term_weights=(1.0, -1.0, 1.0, 1.0))


def test_object_the_sensor_sees_through_is_never_selected():
    """A chair where the sensor saw the empty room behind it (P_object wrongly high there) is
    selected by the symmetric, saturating depth term alone, not with the see-through rule."""
    scene, r, _, _ = planted_scene()
    empty = render(SceneModel(CAM, scene.room_from_camera, scene.layouts, []))
    chair = scene.objects[0]
    mask = r.instance == chair.id
    P = np.where(mask, 0.95, 0.05)
    cands = [(SceneObject(chair.vertices, chair.faces, chair.object_to_camera, "chair", exemplar="lib/chair",
                          source_region=0), mask)]
    off = compose(empty.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80, see_through=1.0))
    assert list(off.selected_objects) == [0]
    on = compose(empty.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80))
    assert len(on.selected_objects) == 0 and sorted(on.selected_layouts) == [0, 1]
    # where the chair is observed, the rule keeps it
    seen = compose(r.depth, CAM, P, scene.layouts, cands, CompositionConfig(work_width=80))
    assert list(seen.selected_objects) == [0]
    with pytest.raises(ValueError, match="see_through"):
        CompositionConfig(see_through=0.0)
    with pytest.raises(ValueError, match="see_through_ratio"):
        CompositionConfig(see_through_ratio=0.9)
    with pytest.raises(ValueError, match="wall_touch"):
        CompositionConfig(wall_touch=1.5)


def test_object_buried_in_the_floor_is_never_selected():
    """A slab fitted to floor points (its top on the floor, the rest under it) explains the
    floor's depth and a wrongly high P_object; confinement would lift it into the room."""
    import trimesh

    R = room_from_camera()
    slab = trimesh.creation.box([1.2, 0.3, 1.0])
    floor_y = -1.3
    T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, floor_y - 0.15 + 0.004, -2.6]))   # top 4 mm above the floor
    obj = SceneObject(np.asarray(slab.vertices), np.asarray(slab.faces), T, "box", exemplar="lib/box", source_region=0)
    empty = render(SceneModel(CAM, R, layouts(R, floor_y), []))
    mask = render(SceneModel(CAM, R, [], [SceneObject(obj.vertices, obj.faces, T, "box", id=0)])).depth > 0
    assert mask.sum() > 100
    P = np.where(mask, 0.95, 0.05)
    args = (empty.depth, CAM, P, layouts(R, floor_y), [(obj, mask)])
    off = compose(*args, CompositionConfig(work_width=80, min_rise=-1.0, see_through=1.0), room_from_camera=R,
                  floor_y=floor_y)
    assert list(off.selected_objects) == [0]
    # without the floor rule, the slab lifted onto the floor by confinement is seen through: dropped after it
    lifted = compose(*args, CompositionConfig(work_width=80, min_rise=-1.0), room_from_camera=R, floor_y=floor_y)
    assert len(lifted.selected_objects) == 0 and len(lifted.scene.objects) == 0
    assert any("dropped" in n for n in lifted.notes), lifted.notes
    on = compose(*args, CompositionConfig(work_width=80), room_from_camera=R, floor_y=floor_y)
    assert len(on.selected_objects) == 0
    unknown = compose(*args, CompositionConfig(work_width=80, see_through=1.0), room_from_camera=R,
                      floor_y=float("nan"))
    assert list(unknown.selected_objects) == [0]
    # 0.1 m above the floor, 0.2 m under it: still buried; 0.2 m above, 0.1 m under: kept
    for rise, want in ((0.1, []), (0.2, [0])):
        T2 = pose_to_camera(R, 1.0, 0.0, np.array([0.0, floor_y - 0.15 + rise, -2.6]))
        o2 = SceneObject(obj.vertices, obj.faces, T2, "box", exemplar="lib/box", source_region=0)
        seen = render(SceneModel(CAM, R, layouts(R, floor_y), [SceneObject(obj.vertices, obj.faces, T2, "box", id=0)]))
        got = compose(seen.depth, CAM, P, layouts(R, floor_y), [(o2, mask)], CompositionConfig(work_width=80),
                      room_from_camera=R, floor_y=floor_y)
        assert list(got.selected_objects) == want, rise


def test_candidates_of_one_exemplar_with_different_meshes_render_apart():
    """Two stretched copies of one exemplar (same id, same vertex count, same vertex sum) are
    two meshes: each candidate is rendered with its own."""
    R = room_from_camera()
    import trimesh

    cands = []
    for depth_m in (0.4, 0.8):
        m = trimesh.creation.box([1.0, 1.0, depth_m])                   # centred: vertex sum 0 for both
        T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, -0.8, -4.6 - depth_m / 2]))
        cands.append(SceneObject(np.asarray(m.vertices), np.asarray(m.faces), T, "cabinet", exemplar="lib/c"))
    scene = SceneModel(CAM, R, layouts(R), cands[:1])
    r = render(scene)
    mask = r.instance >= 0
    prep = prepare_candidates(r.depth, CAM, np.where(mask, 0.9, 0.05), scene.layouts, cands, [mask, mask],
                              CompositionConfig(work_width=80))
    a, b = prep.models[prep.n_layouts:]
    assert b.back.max() - a.back.max() == pytest.approx(0.4, abs=0.05)


def test_a_hidden_wall_leaves_the_object_it_would_crush_a_seen_wall_confines_it():
    """A cabinet whose hidden back reaches 0.27 m through the wall (it would keep 55 % of its
    depth): compressed onto a wall the sensor sees around it; left reaching through a wall the
    sensor sees through everywhere (the layout placed it 0.6 m in front of the room's end)."""
    R = room_from_camera()
    import trimesh

    m = trimesh.creation.box([1.0, 1.0, 0.6])
    T = pose_to_camera(R, 1.0, 0.0, np.array([0.0, -1.3 + 0.5, -5.0 + 0.33 - 0.3]))  # z from -5.27 to -4.67
    obj = SceneObject(np.asarray(m.vertices), np.asarray(m.faces), T, "cabinet", exemplar="lib/c", source_region=0)
    cfg = CompositionConfig(work_width=80, snap_walls=0.0)
    for wall_seen_at, want in ((-5.0, "compressed"), (-5.6, "left")):
        seen = render(SceneModel(CAM, R, layouts(R, wall_z=wall_seen_at), [obj]))
        mask = seen.instance >= 0
        P = np.where(mask, 0.9, 0.05)
        comp = compose(seen.depth, CAM, P, layouts(R), [(obj, mask)], cfg, room_from_camera=R)
        assert list(comp.selected_objects) == [0]
        wall_notes = [n for n in comp.notes if "front_wall" in n]
        assert len(wall_notes) == 1 and want in wall_notes[0], (wall_seen_at, comp.notes)
        z = (comp.scene.objects[0].camera_vertices() @ R.T)[:, 2]
        assert z.max() == pytest.approx(-4.67, abs=1e-6)                 # the seen front stays
        assert z.min() == pytest.approx(-5.0 if want == "compressed" else -5.27, abs=1e-6)
