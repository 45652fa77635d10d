"""Fitting: no fitted object much larger than its category's largest exemplar."""

import numpy as np
import pytest
import trimesh

from scenelib.fitting import FitConfig, _capped_scales, fit_models, pose_to_camera
from scenelib.render import render
from scenelib.retrieval import Exemplar, ExemplarLibrary, box_dims
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, layouts, room_from_camera

FLOOR = -1.3


def _exemplar(name, category, size):
    m = trimesh.creation.box(size)
    return Exemplar(name, category, np.asarray(m.vertices), np.asarray(m.faces), np.asarray(size, float), np.zeros(1))


def _room_dims(fit, ex, R):
    q = (ex.vertices @ fit.object_to_camera[:3, :3].T + fit.object_to_camera[:3, 3]) @ R.T
    return box_dims(q.max(0) - q.min(0))


def test_size_limits_are_each_categorys_largest_box_whatever_its_heading():
    lib = ExemplarLibrary()
    for name, cat, size in [("a", "shelf", [0.3, 1.8, 0.9]), ("b", "shelf", [1.2, 1.0, 0.4]),
                            ("c", "cup", [0.1, 0.12, 0.08])]:
        lib.add(_exemplar(name, cat, size))
    lim = lib.size_limits()
    assert sorted(lim) == ["cup", "shelf"]
    # height, long side, short side: the 0.9 m side of "a" (along z) and the 1.2 m of "b" (along x) are both long
    np.testing.assert_allclose(lim["shelf"], [1.8, 1.2, 0.4])
    np.testing.assert_allclose(lim["cup"], [0.12, 0.1, 0.08])
    assert ExemplarLibrary().size_limits() == {}
    assert sorted(lib.size_limits(min_count=2)) == ["shelf"]        # one cup is not a range of sizes


def _block_region(length, z):
    """Depth and mask of one 0.8 m tall, 0.5 m deep block on the floor ``length`` long, ``z`` ahead."""
    R = room_from_camera()
    block = trimesh.creation.box([length, 0.8, 0.5])
    scene = SceneModel(CAM, R, layouts(R, FLOOR),
                       [SceneObject(block.vertices, block.faces,
                                    pose_to_camera(R, 1.0, 0.0, [0.0, FLOOR + 0.4, z]), "cabinet", id=2)])
    r = render(scene)
    return R, r, r.instance == 2


def test_a_region_spanning_a_long_run_does_not_blow_the_exemplar_up_past_its_category():
    """A 2.4 m long, 0.8 m tall counter-like block; the only exemplar is a 0.7 m cabinet."""
    R, r, mask = _block_region(2.4, -3.2)
    ex = _exemplar("lib/cab-0.7", "cabinet", [0.7, 0.8, 0.5])
    limits = {"cabinet": np.array([0.9, 1.0, 0.55])}      # the library's largest cabinet
    cfg = FitConfig(keep=1, init_scale_range=(0.6, 3.0))
    free = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=R)[0]
    capped = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=R, size_limits=limits)[0]
    cap = 1.25 * limits["cabinet"]
    assert np.any(_room_dims(free, ex, R) > cap + 0.05)      # unlimited, the cabinet grows along the block
    assert np.all(_room_dims(capped, ex, R) <= cap + 1e-6)
    assert capped.scale <= np.min(cap / box_dims(ex.extents)) + 1e-9
    off = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1, init_scale_range=(0.6, 3.0), size_margin=None),
                     room_from_camera=R, size_limits=limits)[0]
    np.testing.assert_allclose(off.object_to_camera, free.object_to_camera)   # None: no limit at all


def test_a_category_without_limits_is_fitted_as_before():
    R, r, mask = _block_region(1.2, -3.0)
    ex = _exemplar("lib/cab-0.7", "cabinet", [0.7, 0.8, 0.5])
    a = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1), room_from_camera=R)[0]
    b = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1), room_from_camera=R,
                   size_limits={"sofa": np.array([0.1, 0.1, 0.1])})[0]
    np.testing.assert_allclose(a.object_to_camera, b.object_to_camera)
    assert a.cost == b.cost


def test_capped_scales_keep_those_within_the_cap_and_the_cap_in_place_of_the_rest():
    assert _capped_scales(1.0, (0.8, 1.0, 1.2), None) == [0.8, 1.0, 1.2]
    assert _capped_scales(1.0, (0.8, 1.0, 1.2), 1.1) == pytest.approx([0.8, 1.0, 1.1])
    assert _capped_scales(1.0, (0.8, 1.0, 1.2), 1.0) == [0.8, 1.0]      # the cap is already there
    assert _capped_scales(1.0, (0.8, 1.0), 5.0) == [0.8, 1.0]
    assert _capped_scales(2.0, (0.8, 1.0), 1.0) == [0.5]


@pytest.mark.parametrize("field, bad", [("size_margin", -0.1), ("size_margin", float("nan")),
                                        ("size_min_exemplars", 0), ("size_min_exemplars", 1.5)])
def test_bad_size_limits_are_rejected_when_the_config_is_made(field, bad):
    with pytest.raises(ValueError, match=f"FitConfig.{field}"):
        FitConfig(**{field: bad})


def test_two_exemplars_under_one_id_get_their_own_ray_casting_scenes():
    """The process-wide caster cache tells meshes apart by their content, not by a sum
    (two boxes centred on the origin have the same vertex sum, 0)."""
    from scenelib.fitting import _shared_caster
    small, big = _exemplar("lib/same-id", "cabinet", [0.7, 0.8, 0.5]), _exemplar("lib/same-id", "cabinet", [1.4, 1.6, 1.0])
    assert _shared_caster(small) is not _shared_caster(big)
    assert _shared_caster(small) is _shared_caster(_exemplar("lib/same-id", "cabinet", [0.7, 0.8, 0.5]))
