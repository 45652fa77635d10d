"""Coarse-to-fine choice among an exemplar's aligned hypotheses (``FitConfig.coarse_*``)."""

import numpy as np
import pytest

from scenelib.fitting import (FitConfig, ObjectCaster, _hypothesis_costs, _model_costs, _prepare_region,
                              fit_models, pose_to_camera)
from scenelib.retrieval import Exemplar

from ._objects_scene import CAM, planted_scene


def _chair_case(theta=90.0):
    scene, r, (v, f, ext), _ = planted_scene(theta=theta)
    mask = r.instance == 7
    return scene, r, mask, Exemplar("lib/0", "chair", v, f, ext, np.zeros(1))


def test_the_coarse_grid_ranks_and_the_cost_grid_scores():
    scene, r, mask, ex = _chair_case()
    R = scene.room_from_camera
    cfg = FitConfig(coarse_min_pixels=1, coarse_keep=3)
    rd = _prepare_region(r.depth, CAM, mask, R, cfg)
    assert rd.coarse is not None
    # the coarse grid holds the region on every second cost-grid step; its costs are in the same units
    assert rd.coarse.n_mask < rd.n_mask and rd.coarse.unit == pytest.approx(4 * rd.unit)
    centre = np.median(rd.pts_cam @ R.T, axis=0)
    poses = [pose_to_camera(R, s, th, centre + [dx, 0.0, 0.0])
             for s in (0.8, 1.0, 1.2) for th in (0.0, 90.0) for dx in (-0.15, 0.0, 0.15)]
    oc = ObjectCaster(ex.vertices, ex.faces)
    got = _hypothesis_costs(oc, poses, rd, cfg)
    rough = np.asarray(_model_costs(oc, poses, rd.coarse, cfg))
    fine = _model_costs(oc, poses, rd, cfg)
    # the three of lowest coarse cost, in pose order, each with its cost on the cost grid
    assert [i for i, _ in got] == sorted(np.argsort(rough, kind="stable")[:3].tolist())
    assert [c for _, c in got] == [fine[i] for i, _ in got]
    # keeping at least as many as there are poses is the exhaustive evaluation
    every = _hypothesis_costs(oc, poses, rd, FitConfig(coarse_min_pixels=1, coarse_keep=len(poses)))
    assert every == list(enumerate(fine))


def test_coarse_ranking_finds_the_planted_pose_and_reports_its_full_cost():
    scene, r, mask, ex = _chair_case()
    R = scene.room_from_camera
    exhaustive = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1, coarse_factor=1),
                            room_from_camera=R)[0]
    cfg = FitConfig(keep=1, coarse_min_pixels=1, coarse_keep=2)
    coarse = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=R)[0]
    assert coarse.rotation == exhaustive.rotation == pytest.approx(90.0)
    np.testing.assert_allclose(coarse.object_to_camera, exhaustive.object_to_camera, atol=1e-9)
    # the fit's cost is its pose's cost on the cost grid, not the coarse grid's
    rd = _prepare_region(r.depth, CAM, mask, R, cfg)
    assert coarse.cost == _model_costs(ObjectCaster(ex.vertices, ex.faces), [coarse.object_to_camera], rd, cfg)[0]


def test_small_regions_are_scored_exhaustively():
    scene, r, mask, ex = _chair_case()
    rd = _prepare_region(r.depth, CAM, mask, scene.room_from_camera, FitConfig())
    assert rd.n_mask < 4 * 150 and rd.coarse is None    # under coarse_min_pixels on the coarse grid
    assert _prepare_region(r.depth, CAM, mask, scene.room_from_camera, FitConfig(coarse_factor=1,
                                                                               coarse_min_pixels=1)).coarse is None


@pytest.mark.parametrize("field,value", [("coarse_factor", 0), ("coarse_factor", 1.5), ("coarse_keep", 0),
                                         ("coarse_min_pixels", -1)])
def test_invalid_coarse_settings_are_clear_errors(field, value):
    with pytest.raises(ValueError, match=field):
        FitConfig(**{field: value})
