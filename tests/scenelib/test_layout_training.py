"""Training of the layout models, the plane prior, the evaluation methods and `scene3d train`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenelib.camera import NYU_CAMERA
from scenelib.layout import LayoutConfig, visible_layout_labels
from scenelib.preprocess import preprocess
from scenelib.render import render
from scenelib.training import TrainedModels, label_candidates, plane_prior

from .layout_rooms import box_room, random_room, rotation, trained  # noqa: F401 (fixture)

CAM = NYU_CAMERA.scaled(0.25)


def test_plane_prior_peaks_at_training_offsets():
    grid, logpdf = plane_prior({1: [-1.3, -1.3, -1.5], 5: [-4.0]}, bandwidth=0.1)
    assert logpdf.shape == (5, len(grid))
    assert abs(grid[np.argmax(logpdf[0])] - (-1.3)) < 0.03
    assert abs(grid[np.argmax(logpdf[4])] - (-4.0)) < 0.03
    # a class never seen in training is flat and very unlikely
    assert np.ptp(logpdf[1]) == 0 and logpdf[1][0] < logpdf[0].max() - 5


def test_candidates_match_gt_planes_of_their_class_only():
    gt = [(1, -1.30, 0.5, 1), (5, -4.00, 0.5, 2), (3, -2.0, 25.0, 0)]   # (label, offset, angle, axis)
    labels = np.array([1, 1, 5, 2, 3])
    offsets = np.array([-1.34, -1.50, -4.08, -1.30, -2.0])
    y = label_candidates(labels, offsets, gt, LayoutConfig(match_dist=0.10))
    # floor within 4 cm yes, 20 cm no; front within 8 cm yes; a ceiling never matches a floor;
    # a GT plane 25° off its axis is no target
    assert y.tolist() == [1, 0, 1, 0, 0]


def test_training_report_and_parts_are_arrays_and_json(trained):
    rep = trained.report
    assert rep["images"] == 14
    s = rep["structure_held_out"]
    assert s["accuracy_floor"] > 0.8 and s["accuracy_wall"] > 0.8 and s["accuracy_object"] > 0.7
    assert rep["boundary_held_out"]["recall"] > 0.5
    assert rep["plane_svms"]["1:floor"]["held_out"]["recall"] > 0.8
    parts = trained.to_parts()
    assert set(parts) == set(TrainedModels.PARTS)
    for name, (arrays, meta) in parts.items():
        assert all(isinstance(a, np.ndarray) and a.dtype != object for a in arrays.values()), name
        json.dumps(meta, allow_nan=True)
    back = TrainedModels.from_parts(lambda n: parts[n])
    X = np.random.default_rng(1).normal(size=(7, len(trained.structure.feature_names)))
    assert np.allclose(back.structure.predict_proba(X), trained.structure.predict_proba(X))
    assert back.preprocess_cfg == trained.preprocess_cfg and back.layout_cfg == trained.layout_cfg


def test_visible_labeler_labels_visible_layout_but_not_behind_objects(trained):
    R = rotation(-10, 15, 0)
    boxes = [([-0.9, -1.3, -3.0], [0.2, -0.2, -2.4])]
    frame, gt, _ = box_room(R, camera=CAM, x=(-1.2, 1.4), front=-4.0, boxes=boxes, noise=0.002)
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    lab = visible_layout_labels(pre)
    assert lab.shape == (120, 160) and set(np.unique(lab)) <= {1, 2, 3, 4, 5}
    g = render(gt, what="layout").layout
    inst = render(gt).instance
    vis = (g > 0) & (inst < 0)
    occ = (g > 0) & (inst >= 0)
    assert (lab[vis] == g[vis]).mean() > 0.85
    # behind the box it can only guess from the box's own surfaces: worse than on visible pixels
    assert (lab[occ] == g[occ]).mean() < (lab[vis] == g[vis]).mean()


def test_methods_are_registered_and_predict(trained):
    from scenelib.evaluation import list_methods, predict

    assert {"ours_layout", "visible_labeler"} <= set(list_methods())
    parts = trained.to_parts()
    loader = lambda n: parts[n]  # noqa: E731
    frame, gt, _ = box_room(rotation(5, 15, 0), camera=CAM)
    p = predict("ours_layout", frame, models=loader)
    assert p.scene is not None and p.scene.layouts and {"layout_label", "layout_depth", "frame"} <= p.families
    q = predict("visible_labeler", frame, models=loader)
    assert q.layout_labels.shape == (120, 160) and q.families == frozenset({"layout_label"})
    with pytest.raises(ValueError, match="trained models"):
        predict("ours_layout", frame)


def test_scoring_task_and_plain_loop_score_the_same_layout_predictions(trained):
    """The orchestrated scoring task (from stored stage results) and the registered methods (from a
    frame) build ``ours_layout`` / ``visible_labeler`` with the same builders: same metric rows."""
    from scenelib.evaluation.scoring import evaluate_image
    from scenelib.layout import propose_layout
    from tasks.scoring import ScoringConfig, compute

    parts = trained.to_parts()
    loader = lambda n: parts[n]  # noqa: E731
    frame, gt, _ = box_room(rotation(5, 15, 0), camera=CAM, boxes=[([-0.5, -1.3, -3.0], [0.5, -0.5, -2.2], "box")])
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    lp = propose_layout(frame, pre, trained.planes, LayoutConfig())   # what the registered method runs
    task = compute(frame, {"gt": gt, "layout": lp, "preprocess": pre}, None, ScoringConfig(baselines=()),
                   np.random.default_rng(0))
    loop, errors = evaluate_image(frame, gt, ["ours_layout", "visible_labeler"], models=loader)
    assert not errors and not task.errors

    def metrics(rows, method):
        return sorted((r["family"], r["metric"], repr(r["value"])) for r in rows
                      if r["method"] == method and r["family"] != "timing")

    for m in ("ours_layout", "visible_labeler"):
        assert any(f.startswith("layout") for f, _, _ in metrics(task.rows, m))
        assert metrics(task.rows, m) == metrics(loop, m)


def test_scene3d_train_stores_models(tmp_path, capsys):
    from flows.cli import main
    from storage import Workspace

    url = str(tmp_path / "ws")
    ws = Workspace(url)
    ds = ws.dataset("rooms", create=True)
    for s in range(4):
        frame, gt, _ = random_room(s, camera=CAM)
        ds.write_image(f"r{s}", frame, split="train" if s < 3 else "test", gt=gt)
    assert main(["train", "--dataset", "rooms", "--model-id", "m1", "--workspace", url]) == 0
    out = capsys.readouterr().out
    assert "plane SVM 1:floor" in out and "structure classes" in out
    for part in TrainedModels.PARTS:
        assert ws.has_model("m1", part)
    tm = TrainedModels.from_parts(lambda n: ws.load_model("m1", n))
    assert tm.report["images"] == 3
    # too few train images, or an unknown dataset: one clear error line, exit 2
    assert main(["train", "--dataset", "rooms", "--limit", "1", "--workspace", url]) == 2
    assert "at least 2" in capsys.readouterr().err
    assert main(["train", "--dataset", "nope", "--workspace", url]) == 2
    assert "nope" in capsys.readouterr().err


def test_sensor_augment_corrupts_like_a_kinect():
    from scenelib.training import sensor_augment

    frame, gt, _ = random_room(3, camera=CAM, noise=0.0)
    a, b = sensor_augment(frame, 5), sensor_augment(frame, 5)
    assert np.array_equal(a.depth, b.depth) and np.array_equal(a.rgb, b.rgb)        # seeded
    c = sensor_augment(frame, 6)
    assert not np.array_equal(a.depth, c.depth)
    for f in (a, c):
        assert f.depth.shape == frame.depth.shape and f.camera == frame.camera
        assert np.array_equal(f.depth, f.depth_raw) and f.image_id.endswith("~aug")
        assert (f.depth > 0).mean() < (frame.depth > 0).mean() - 0.02                 # missing depth
        assert np.abs(f.rgb.astype(int) - frame.rgb.astype(int)).mean() > 2          # colour changed
        both = (f.depth > 0) & (frame.depth > 0)
        err = np.abs(f.depth - frame.depth)[both]
        z = frame.depth[both]
        near, far = err[z < np.percentile(z, 30)], err[z > np.percentile(z, 70)]
        assert far.mean() > near.mean() > 0                                          # noise grows with depth


def test_training_reports_clean_and_sensor_accuracy():
    from scenelib.preprocess import PreprocessConfig
    from scenelib.training import TrainConfig, train_models

    data = [random_room(s, camera=CAM)[:2] for s in range(4)]
    rep = train_models(data, cfg=TrainConfig(n_trees=5, folds=2),
                       preprocess_cfg=PreprocessConfig(work_scale=2)).report
    assert rep["augmented_copies"] == 1 and rep["work_width"] == 80
    for key in ("structure_held_out_clean", "structure_held_out_sensor"):
        assert 0.4 < rep[key]["overall_accuracy"] <= 1.0
