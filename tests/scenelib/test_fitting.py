"""Fitting: FittingCost by hand, planted chair pose recovered, screening, caster vs MeshSet."""

import numpy as np
import pytest
import trimesh

from scenelib.fitting import (FitConfig, FitResults, ObjectCaster, fit_models, fitting_cost,
                              pose_to_camera, rotation_y)
from scenelib.render import MeshSet
from scenelib.retrieval import Exemplar

from ._objects_scene import CAM, chair_mesh, planted_scene


def test_fitting_cost_hand_checked_3x3():
    I = np.array([[2.0, 2.0, 0.0], [2.0, 3.0, 2.0], [2.0, 2.0, 2.0]])
    d = np.array([[2.5, 0.0, 1.0], [1.5, 0.0, 2.5], [0.0, 1.0, 0.0]])
    r = np.array([[1, 1, 1], [1, 1, 0], [0, 0, 0]], bool)
    cost, (t1, t2, t3) = fitting_cost(I, d, r, 0.3, terms=True)
    # term 1: |2-2.5| + |2-1.5| (pixel (0,2) has no observed depth)
    assert t1 == pytest.approx(1.0)
    # term 2: region pixels (0,1) and (1,1) not rendered
    assert t2 == pytest.approx(0.6)
    # term 3: (2,1) rendered 1 m in front of the observed 2 m costs 1; (1,2) rendered
    # behind the observation (occluded) costs 0
    assert t3 == pytest.approx(1.0)
    assert cost == pytest.approx(2.6)


def test_object_caster_matches_meshset_and_back_depth_is_thickness():
    box = trimesh.creation.box([0.4, 0.4, 0.6])
    T = pose_to_camera(np.diag([1.0, -1.0, -1.0]), 1.5, 30.0, [0.1, -0.2, -3.0])
    cam_verts = box.vertices @ T[:3, :3].T + T[:3, 3]
    front_ref, _ = MeshSet([(cam_verts, box.faces)]).cast(CAM)
    oc = ObjectCaster(box.vertices, box.faces)
    front = oc.cast(T, CAM)
    np.testing.assert_allclose(front, front_ref, atol=1e-4)
    win = oc.window_of(T, CAM)
    r0, r1, c0, c1 = win
    assert (front[:r0] == 0).all() and (front[r1:] == 0).all() and (front[:, c1:] == 0).all()
    back = oc.cast(T, CAM, back=True)
    hit = front > 0
    np.testing.assert_array_equal(back > 0, hit)
    assert (back[hit] >= front[hit] - 1e-5).all()
    # centre ray through the box: thickness along z of the rotated, scaled box (0.9 m
    # deep face-on at 0°, the ray crosses 0.6·1.5/cos(30°) ≈ 1.04 m at most)
    assert 0.3 < np.max(back[hit] - front[hit]) < 1.1


def test_fit_recovers_planted_chair_translation_and_90_degree_rotation():
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    truth = scene.objects[0].object_to_camera
    mask = r.instance == 7
    ex = Exemplar("lib/0", "chair", v, f, ext, np.zeros(1))     # exemplar at rotation 0
    fits = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1),
                      room_from_camera=scene.room_from_camera, region=4)
    assert len(fits) == 1
    fit = fits[0]
    assert fit.rotation == pytest.approx(90.0)
    assert fit.region == 4 and fit.exemplar_id == "lib/0"
    assert np.linalg.norm(fit.object_to_camera[:3, 3] - truth[:3, 3]) < 0.03
    assert fit.scale == pytest.approx(1.0, abs=0.05)
    # the aligned model explains the region far better than the initial placement
    assert fit.cost < 0.3 * fit.init_cost


def test_screening_keeps_best_three_of_ten_and_ranks_true_exemplar_first():
    scene, r, (v, f, ext), centre = planted_scene(theta=0.0, centre_xz=(-0.3, -2.2))
    mask = r.instance == 7
    cands = []
    for k in range(9):  # decoys: thin tall slabs / flat wide boxes
        size = [0.15 + 0.1 * k, 1.6 - 0.12 * k, 0.1 + 0.05 * (k % 3)]
        b = trimesh.creation.box(size)
        cands.append(Exemplar(f"decoy/{k}", "other", b.vertices, b.faces, np.array(size), np.zeros(1)))
    cands.insert(6, Exemplar("true", "chair", v, f, ext, np.zeros(1)))
    fits = fit_models(r.depth, CAM, mask, cands, FitConfig(scales=(1.0,), rotations_deg=(-90.0, 0.0, 90.0)),
                      room_from_camera=scene.room_from_camera)
    assert len(fits) == 3
    assert fits[0].exemplar_id == "true" and fits[0].rank == 6
    assert [x.cost for x in fits] == sorted(x.cost for x in fits)
    arrays, attrs = FitResults(fits).to_store()
    back = FitResults.from_store(arrays, attrs)
    assert [x.exemplar_id for x in back.fits] == [x.exemplar_id for x in fits]
    np.testing.assert_allclose(back.fits[1].object_to_camera, fits[1].object_to_camera)
    obj = back.fits[0].to_scene_object(v, f, category="chair", id=3)
    np.testing.assert_allclose(obj.object_to_camera, fits[0].object_to_camera)


def test_degenerate_and_invalid_inputs():
    scene, r, (v, f, ext), _ = planted_scene()
    ex = Exemplar("lib/0", "chair", v, f, ext, np.zeros(1))
    empty = np.zeros(CAM.shape, bool)
    assert fit_models(r.depth, CAM, empty, [ex], room_from_camera=scene.room_from_camera) == []
    assert fit_models(r.depth, CAM, r.instance == 7, [], room_from_camera=scene.room_from_camera) == []
    with pytest.raises(ValueError, match="region_mask"):
        fit_models(r.depth, CAM, empty[:10], [ex], room_from_camera=scene.room_from_camera)
    with pytest.raises(ValueError, match="depth"):
        fit_models(r.depth[:, :5], CAM, empty, [ex], room_from_camera=scene.room_from_camera)
    np.testing.assert_allclose(rotation_y(90.0) @ [1, 0, 0], [0, 0, -1], atol=1e-12)
