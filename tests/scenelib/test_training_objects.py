"""Object-model training: GT regions, codebooks + CCA + exemplar library from tiny
SynthRooms scenes, held-out retrieval beats chance, storage round trip, figures."""

from math import comb

import numpy as np
import pytest

from scenelib.camera import Camera
from scenelib.objects_pipeline import RetrievalEvalConfig, metric_projection, retrieval_eval_stage
from scenelib.preprocess import preprocess_features
from scenelib.retrieval import CCAMetric, EuclideanMetric, retrieve
from scenelib.scene import Frame, SceneModel, SceneObject
from scenelib.training_objects import (METHODS, ObjectModels, ObjectTrainConfig, cv_retrieval_accuracy,
                                       gt_object_regions, loo_retrieval_accuracy, train_object_models)

CFG = ObjectTrainConfig(codebook_k=24, max_descriptors=4000)


@pytest.fixture(scope="module")
def scenes():
    from scenelib.synth import SynthConfig, generate_scene

    cfg = SynthConfig(width=160, height=120, version="synthrooms/5")  # the scenes its thresholds were set on
    out = [generate_scene(3, i, cfg) for i in range(14)]
    train = [s for s in out if s.split == "train"][:7]
    test = [s for s in out if s.split == "test"][:4]
    assert len(train) >= 3 and len(test) >= 3
    return train, test


@pytest.fixture(scope="module")
def models(scenes):
    train, _ = scenes
    return train_object_models([(s.frame, s.gt) for s in train], CFG)


def _box_object(id, category, centre):
    v = np.array([[x, y, z] for x in (-.2, .2) for y in (-.2, .2) for z in (-.2, .2)])
    f = np.array([[0, 1, 2]])
    T = np.eye(4)
    T[:3, 3] = centre
    return SceneObject(v, f, T, category, exemplar=f"lib/{id}", id=id)


def test_gt_object_regions_maps_instance_values_to_object_ids_and_filters():
    cam = Camera(8, 6, 6.0, 6.0, 3.5, 2.5)
    inst = np.zeros((6, 8), np.int32)
    inst[0:2, 0:2] = 1      # object 0, 4 px
    inst[3:6, 3:8] = 6      # object 5, 15 px
    inst[5, 0] = 9          # no object 8 in the GT: ignored
    depth = np.ones((6, 8), np.float32)
    depth[3:6, 3:7] = 0     # object 5 keeps 3 valid-depth pixels
    gt = SceneModel(cam, np.eye(3), [], [_box_object(0, "chair", [0, 0, 2]), _box_object(5, "table", [0, 0, 3])])
    frame = Frame(np.zeros((6, 8, 3), np.uint8), depth, cam, instances=inst)
    regs = gt_object_regions(frame, gt)
    assert [(o.id, o.category, int(m.sum())) for m, o in regs] == [(0, "chair", 4), (5, "table", 15)]
    assert [o.id for _, o in gt_object_regions(frame, gt, min_pixels=5)] == [5]
    assert [o.id for _, o in gt_object_regions(frame, gt, min_valid_depth=4)] == [0]
    with pytest.raises(ValueError, match="instance map"):
        gt_object_regions(Frame(frame.rgb, depth, cam), gt)


def test_loo_accuracy_by_hand():
    # two images; features on a line; labels a a b | a b
    X = np.array([[0.0], [0.1], [5.0], [0.04], [5.1]])
    y = np.array(["a", "a", "b", "a", "b"])
    g = np.array([0, 0, 0, 1, 1])
    r = loo_retrieval_accuracy(X, y, g, k=2)
    # nearest in the OTHER image: q0 -> 3 (a), q1 -> 3 (a), q2 -> 4 (b), q3 -> 0 (a), q4 -> 2 (b): all right
    assert (r["num1"], r["numk"], r["den"]) == (5, 5, 5)
    y2 = np.array(["a", "b", "b", "a", "a"])
    r = loo_retrieval_accuracy(X, y2, g, k=2)
    # q0 (a): 3 (a) hit; q1 (b): 3, 4 both a, miss; q2 (b): 4, 3 both a, miss;
    # q3 (a): 0 (a, 0.04) hit; q4 (a): 2 (b), 1 (b) miss
    assert (r["num1"], r["numk"], r["den"]) == (2, 2, 5)


def test_trained_library_and_metrics(models, scenes):
    train, _ = scenes
    n_gt = sum(len(gt_object_regions(s.frame, s.gt, min_pixels=CFG.min_region_pixels,
                                     min_valid_depth=CFG.min_valid_depth)) for s in train)
    lib = models.library
    assert len(lib) == n_gt > 10
    assert set(models.metrics) == set(CFG.feature_sets)
    D = models.library.features.shape[1]
    assert D == 14 + 13 + 24 + 2 * CFG.codebook_k
    # every exemplar: upright mesh centred on its box, extents = box size, a known category
    for i in range(len(lib)):
        v = lib.vertices[i]
        lo, hi = v.min(0), v.max(0)
        np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-9)
        np.testing.assert_allclose(hi - lo, lib.extents[i], atol=1e-9)
    src = {o.exemplar: o for s in train for o in s.gt.objects}
    assert all(lib.categories[i] == src[lib.ids[i]].category for i in range(len(lib)))
    # a CCA metric works on its own columns only
    cols = models.columns("3d+sift-color")
    assert len(cols) == D - 24
    assert models.metrics["3d+sift-color"].alpha.shape[0] == len(cols)
    rep = models.report
    assert rep["regions"] == len(lib) and set(rep["train_retrieval_cv"]) == set(METHODS)


def test_metric_projection_reproduces_metric_distances(models):
    X = models.library.features
    for method in ("cca:3d+sift", "raw:sift"):
        cols = models.columns(method.partition(":")[2])
        m = models.metric(method)
        P = metric_projection(m)
        d_ref = m.distances(X[:5, cols], X[5:9, cols])
        diff = (X[:5, None, cols] - X[None, 5:9, cols]) @ P
        np.testing.assert_allclose(np.linalg.norm(diff, axis=2), d_ref, rtol=1e-6, atol=1e-9)


def test_held_out_retrieval_beats_chance(models, scenes):
    """GT regions of test scenes against the library of train scenes: top-10 (and top-1)
    accuracy above the exact accuracy of retrieving library items at random."""
    _, test = scenes
    labels = np.asarray(models.library.categories)
    M = len(labels)
    freq = {c: int((labels == c).sum()) for c in set(labels)}
    pooled: dict = {}
    chance1 = chance10 = 0.0
    nq = 0
    for s in test:
        ev = retrieval_eval_stage(s.frame, preprocess_features(s.frame), s.gt, models, RetrievalEvalConfig())
        for t in ev.true:
            n = freq.get(t, 0)
            chance1 += n / M                                   # a random library item has the category
            chance10 += 1 - comb(M - n, 10) / comb(M, 10)      # one of 10 random distinct items has it
            nq += 1
        for r in ev.rows:
            a = pooled.setdefault((r["method"], r["metric"]), [0.0, 0.0])
            a[0] += r["num"]
            a[1] += r["den"]
        assert len(ev.rows) == 2 * len(METHODS)
    assert nq >= 15
    acc = {k: a / b for k, (a, b) in pooled.items()}
    assert pooled[("cca:3d+sift", "top1_acc")][1] == nq
    for method in ("raw:3d+sift", "cca:3d+sift"):
        assert acc[(method, "top10_acc")] > chance10 / nq + 0.05, method
        assert acc[(method, "top1_acc")] > 1.25 * chance1 / nq, method
    # the confusion-matrix inputs agree with the rows
    ev = retrieval_eval_stage(test[0].frame, preprocess_features(test[0].frame), test[0].gt, models,
                              RetrievalEvalConfig(methods=("cca:3d+sift",)))
    assert ev.rows[0]["num"] == ev.hit1[0].sum() and ev.rows[1]["num"] == ev.hitk[0].sum()
    assert all((t == p) == h for t, p, h in zip(ev.true, ev.top1[0], ev.hit1[0]))


def test_stored_parts_round_trip_through_a_workspace(models, tmp_path):
    from storage import Workspace

    ws = Workspace(str(tmp_path / "ws"))
    for name, (arrays, meta) in models.to_parts().items():
        ws.save_model("m1", name, arrays, meta)
    back = ObjectModels.from_parts(lambda n: ws.load_model("m1", n))
    assert back.library.ids == models.library.ids and back.cfg == models.cfg
    q = models.library.features[:4]
    for fs in ("3d+sift", "3d+sift-bbox"):
        cols = models.columns(fs)
        a = retrieve(q, models.library.features, models.metrics[fs], k=5, columns=cols)
        b = retrieve(q, back.library.features, back.metrics[fs], k=5, columns=cols)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_allclose(a[1], b[1], rtol=1e-5)
    assert back.report["regions"] == models.report["regions"]


def test_cv_accuracy_separable_clusters_is_perfect():
    rng = np.random.default_rng(0)
    # 3 images, 2 categories far apart in every column of group "normal" (columns 0..13);
    # the other columns are noise that the feature set leaves out
    X = rng.normal(0, 0.01, (12, 40))
    y = np.array(["a", "b"] * 6)
    X[y == "b", :14] += 5
    X[:, 14:] = rng.normal(0, 10, (12, 26))
    g = np.repeat([0, 1, 2], 4)
    from scenelib.retrieval import feature_groups

    groups = feature_groups(0)
    r = cv_retrieval_accuracy(X, y, g, "raw:normal", groups, ObjectTrainConfig(k=3))
    assert (r["num1"], r["den"], r["folds"]) == (12, 12, 3)


def test_training_errors():
    with pytest.raises(ValueError, match="re-iterable"):
        train_object_models(iter([]), CFG)
    cam = Camera(16, 12, 12.0, 12.0, 7.5, 5.5)
    f = Frame(np.zeros((12, 16, 3), np.uint8), np.ones((12, 16), np.float32), cam,
              instances=np.zeros((12, 16), np.int32))
    with pytest.raises(ValueError):
        train_object_models([(f, SceneModel(cam, np.eye(3), [], []))], CFG)


def test_no_regions_gives_empty_retrievals_fits_and_an_object_free_composition(models, scenes):
    from scenelib.objects_pipeline import composition_stage, fitting_stage, retrieval_stage
    from scenelib.regions import RegionProposals

    s = scenes[1][0]
    pre = preprocess_features(s.frame)
    pre.sp_probs[:] = 0.5
    H, W = s.frame.depth.shape
    empty = RegionProposals(np.zeros((H, W), np.int32), np.zeros((0, 1), bool), [], [])
    ret = retrieval_stage(s.frame, pre, empty, models)
    assert len(ret) == 0 and ret.features.shape == (0, models.library.features.shape[1])
    fits = fitting_stage(s.frame, pre, empty, ret, models)
    assert len(fits) == 0
    comp = composition_stage(s.frame, pre, s.gt.layouts, empty, fits, models)
    assert len(comp.scene.objects) == 0 and len(comp.selected_layouts) >= 1
