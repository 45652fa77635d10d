"""Retrieval: CCA metric learning beats raw 1-NN, features, codebooks, library round trip."""

import numpy as np
import pytest
import trimesh

from scenelib.retrieval import (CCAMetric, Codebook, EuclideanMetric, Exemplar, ExemplarLibrary,
                                dense_descriptors, exemplar_geometry, feature_columns, feature_groups,
                                learn_codebook, prepare_image, region_features, region_features_batch,
                                retrieve)


def toy_problem(n_per=60, noise_dims=30, seed=0):
    """3 classes separated in 2 low-variance dims, buried in high-variance noise dims."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    X, y = [], []
    for c in range(3):
        inf = centres[c] + 0.15 * rng.standard_normal((n_per, 2))
        X.append(np.hstack([inf, 3.0 * rng.standard_normal((n_per, noise_dims))]))
        y += [f"class{c}"] * n_per
    return np.vstack(X), np.array(y)


def one_nn_accuracy(train_X, train_y, test_X, test_y, metric):
    ids, _ = retrieve(test_X, train_X, metric, k=1)
    return float(np.mean(train_y[ids[:, 0]] == test_y))


def test_cca_beats_raw_euclidean_1nn_on_toy_problem():
    Xtr, ytr = toy_problem(seed=0)
    Xte, yte = toy_problem(n_per=40, seed=1)
    raw = one_nn_accuracy(Xtr, ytr, Xte, yte, EuclideanMetric.fit(Xtr))
    cca = CCAMetric.fit(Xtr, ytr, dim=2, reg=1e-2)
    learned = one_nn_accuracy(Xtr, ytr, Xte, yte, cca)
    assert learned > 0.9
    assert learned > raw + 0.2, (raw, learned)
    assert cca.alpha.shape == (Xtr.shape[1], 2)
    assert np.all(cca.correlations <= 1 + 1e-9) and cca.correlations[0] > 0.8


def test_cca_projection_whitens_and_distance_matches_mahalanobis():
    X, y = toy_problem(n_per=30, noise_dims=5)
    reg = 1e-3
    m = CCAMetric.fit(X, y, reg=reg)
    assert m.alpha.shape[1] == 2                       # min(D, C - 1)
    Xs = (X - m.mean) / m.scale
    Xs -= Xs.mean(0)
    Cxx = Xs.T @ Xs / (len(X) - 1)
    Cr = Cxx + reg * np.trace(Cxx) / len(Cxx) * np.eye(len(Cxx))
    np.testing.assert_allclose(m.alpha.T @ Cr @ m.alpha, np.eye(2), atol=1e-8)
    a, b = X[0], X[50]
    da, db = (a - m.mean) / m.scale, (b - m.mean) / m.scale
    expect = np.sqrt((da - db) @ m.W @ (da - db))
    assert m.distances(a, b)[0, 0] == pytest.approx(expect, rel=1e-9)
    arrays, attrs = m.to_store()
    back = CCAMetric.from_store(arrays, attrs)
    np.testing.assert_allclose(back.distances(X[:5], X[5:9]), m.distances(X[:5], X[5:9]))


def test_retrieve_returns_sorted_k_nearest():
    lib = np.array([[0.0], [5.0], [1.0], [3.0], [10.0]])
    ids, d = retrieve(np.array([[0.9], [4.2]]), lib, None, k=3)
    np.testing.assert_array_equal(ids, [[2, 0, 3], [1, 3, 2]])
    np.testing.assert_allclose(d, [[0.1, 0.9, 2.1], [0.8, 1.2, 3.2]])
    ids, d = retrieve(np.zeros(1), lib, k=10)         # k larger than the library
    assert ids.shape == (1, 5)
    with pytest.raises(ValueError, match="columns"):
        retrieve(np.zeros((1, 2)), lib)


def test_dense_descriptor_orientation_of_a_vertical_edge():
    img = np.zeros((40, 40))
    img[:, 20:] = 1.0                                  # gradient along +x only
    pos, desc = dense_descriptors(img, step=8)
    assert desc.shape == (len(pos), 128)
    at_edge = np.flatnonzero(pos[:, 1] == 24)
    d = desc[at_edge[0]].reshape(16, 8)
    per_bin = d.sum(0)
    assert np.argmax(per_bin) == 0 and per_bin[1:].max() < 0.05 * per_bin[0]
    flat = np.flatnonzero(pos[:, 1] >= 32)             # windows 4+ px from the edge are flat
    assert len(flat) and np.allclose(desc[flat], 0)


def _scene_arrays(H=60, W=80):
    rng = np.random.default_rng(3)
    rgb = np.full((H, W, 3), 90, np.uint8)
    rgb[20:40, 30:60] = [200, 30, 30]
    depth = np.full((H, W), 3.0, np.float32)
    depth[20:40, 30:60] = 2.0
    v, u = np.mgrid[0:H, 0:W]
    f = 60.0
    pts_cam = np.stack([(u - W / 2) / f * depth, (v - H / 2) / f * depth, depth], -1)
    R = np.diag([1.0, -1.0, 1.0])                      # room y up
    pts_room = pts_cam @ R.T
    normals = np.zeros((H, W, 3))
    normals[..., 2] = -1.0
    rgb = np.clip(rgb + rng.integers(0, 20, rgb.shape), 0, 255).astype(np.uint8)
    return rgb, depth, pts_room, normals


def test_region_features_groups_and_box_values():
    rgb, depth, pts, nrm = _scene_arrays()
    book = learn_codebook([(rgb, depth)], k=8, rng=0)
    assert book.rgb.shape == (8, 128) and book.depth.shape == (8, 128)
    mask = np.zeros(depth.shape, bool)
    mask[20:40, 30:60] = True
    f, groups = region_features(rgb, depth, pts, nrm, mask, book)
    assert f.shape == (14 + 13 + 24 + 16,)
    assert groups["sift"].stop == len(f) and groups["normal"].start == 0
    bb = f[groups["bbox"]]
    assert bb[0] == pytest.approx(20 / 60) and bb[1] == pytest.approx(30 / 80)   # 2D box h, w
    assert bb[3] == pytest.approx(1.0)                                            # fill ratio
    assert bb[10] == pytest.approx(2.0)                                           # median depth
    # normals all face -z (horizontal): elevation histogram peaks in the middle bins
    elev = f[groups["normal"]][:8]
    assert elev.sum() == pytest.approx(1.0) and elev[3:5].sum() == pytest.approx(1.0)
    # red object: hue histogram in the first bin
    hue = f[groups["color"]][:12]
    assert hue[0] + hue[11] > 0.9                   # red: hue near 0 (circular, either end)
    ctx = prepare_image(rgb, depth, pts, nrm, book)
    batch = region_features_batch(ctx, np.stack([mask, ~mask]))
    np.testing.assert_allclose(batch[0], f)
    cols = feature_columns(groups, "3d+sift-color")
    assert len(cols) == 14 + 13 + 16 and groups["color"].start not in cols
    assert len(feature_columns(groups, "3d-SIFT")) == 14 + 13 + 24
    with pytest.raises(ValueError, match="unknown feature group"):
        feature_columns(groups, "3d+cnn")
    with pytest.raises(ValueError, match="mask"):
        region_features(rgb, depth, pts, nrm, mask[:10], book)


def test_exemplar_library_round_trip():
    box = trimesh.creation.box([0.4, 0.8, 0.6])
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.2, 3.0]
    R = np.diag([1.0, -1.0, -1.0])
    verts, ext = exemplar_geometry(box.vertices + T[:3, 3], R)
    np.testing.assert_allclose(ext, [0.4, 0.8, 0.6])
    np.testing.assert_allclose(verts.min(0), -ext / 2)
    lib = ExemplarLibrary()
    lib.add(Exemplar("synth/train/0/1", "cabinet", verts, box.faces, ext, np.arange(5.0)))
    lib.add(Exemplar("synth/train/0/2", "chair", verts[:4] * 2, box.faces[:2], ext * 2, np.ones(5)))
    arrays, attrs = lib.to_store()
    back = ExemplarLibrary.from_store(arrays, attrs)
    assert back.ids == lib.ids and back.categories == ["cabinet", "chair"]
    np.testing.assert_allclose(back[1].vertices, lib[1].vertices, atol=1e-6)
    np.testing.assert_array_equal(back[0].faces, lib[0].faces)
    np.testing.assert_allclose(back.features, lib.features)
    with pytest.raises(ValueError, match="features"):
        lib.add(Exemplar("x", "y", verts, box.faces, ext, np.ones(3)))


def _dense_reference(img, step=8, cell=4, bins=8, sigma=1.0, min_contrast=1e-3):
    """Dense descriptors written plainly: one masked channel per bin, a 2-D box filter."""
    from scipy import ndimage

    H, W = img.shape
    half = 2 * cell
    rs, cs = np.arange(half, H - half + 1, step), np.arange(half, W - half + 1, step)
    gy, gx = np.gradient(ndimage.gaussian_filter(img, sigma))
    mag = np.hypot(gx, gy)
    ang = (np.arctan2(gy, gx) % (2 * np.pi)) / (2 * np.pi) * bins
    b0 = np.floor(ang).astype(np.int64) % bins
    frac = ang - np.floor(ang)
    chans = [np.where(b0 == b, mag * (1 - frac), 0) + np.where((b0 + 1) % bins == b, mag * frac, 0)
             for b in range(bins)]
    sums = np.stack([ndimage.uniform_filter(c, size=cell, mode="constant") for c in chans]) * cell * cell
    offs = -2 * cell + np.arange(4) * cell + cell // 2
    rr, cc = np.meshgrid(rs, cs, indexing="ij")
    pos = np.stack([rr.ravel(), cc.ravel()], 1)
    oi, oj = np.meshgrid(offs, offs, indexing="ij")
    pr = np.clip(pos[:, 0:1] + oi.ravel()[None], 0, H - 1)
    pc = np.clip(pos[:, 1:2] + oj.ravel()[None], 0, W - 1)
    return sums[:, pr, pc].transpose(1, 2, 0).reshape(len(pos), 16 * bins)


def test_dense_descriptors_equal_the_per_bin_formula():
    from scipy import ndimage

    rng = np.random.default_rng(5)
    img = ndimage.gaussian_filter(rng.random((50, 70)), 2) + (rng.random((50, 70)) > 0.97)
    pos, desc = dense_descriptors(img)
    raw = _dense_reference(img)
    assert len(pos) == len(raw) > 20
    # the same raw cell sums, hence the same descriptors after normalisation
    flat = np.linalg.norm(raw, axis=1) < 1e-3 * 16
    n = np.linalg.norm(raw, axis=1, keepdims=True)
    d = np.minimum(np.where(n > 1e-9, raw / np.maximum(n, 1e-12), 0), 0.2)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(n > 1e-9, d / np.maximum(n, 1e-12), 0)
    d[flat] = 0
    np.testing.assert_array_equal(desc, d.astype(np.float32))


def _features_reference(ctx, mask, k):
    """Normal / box / colour groups of one region read from the full-image arrays."""
    H, W = ctx.depth.shape
    valid = mask & (ctx.depth > 0)
    n = ctx.normals_room[mask]
    n = n[np.linalg.norm(n, axis=1) > 0.5]
    hist = lambda x, b, lo, hi: np.histogram(x, bins=b, range=(lo, hi))[0] / max(len(x), 1)  # noqa: E731
    azim = np.arctan2(n[:, 2], n[:, 0]) % (np.pi / 2)
    normal = np.concatenate([hist(n[:, 1], 8, -1, 1), hist(azim[np.hypot(n[:, 0], n[:, 2]) > 0.5], 6, 0, np.pi / 2)])
    rows, cols = np.nonzero(mask)
    h2, w2 = (rows.max() - rows.min() + 1) / H, (cols.max() - cols.min() + 1) / W
    area = mask.sum() / (H * W)
    p = ctx.points_room[valid]
    lo, hi = np.percentile(p, 5, axis=0), np.percentile(p, 95, axis=0)
    ext = hi - lo
    bb = [h2, w2, area, area / max(h2 * w2, 1e-12), rows.mean() / H, cols.mean() / W, ext[1],
          max(ext[0], ext[2]), min(ext[0], ext[2]), float(np.prod(ext)) ** (1 / 3),
          float(np.median(ctx.depth[valid])), lo[1] - ctx.floor_y, hi[1] - ctx.floor_y]
    hsv = ctx.hsv[mask]
    color = np.concatenate([hist(hsv[:, 0], 12, 0, 1), hist(hsv[:, 1], 6, 0, 1), hist(hsv[:, 2], 6, 0, 1)])
    return np.concatenate([normal, bb, color])


def test_region_features_of_irregular_and_border_regions_equal_full_image_formulas():
    rgb, depth, pts, nrm = _scene_arrays()
    rng = np.random.default_rng(8)
    nrm = nrm + rng.normal(size=nrm.shape) * 0.4
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    book = learn_codebook([(rgb, depth)], k=8, rng=0)
    ctx = prepare_image(rgb, depth, pts, nrm, book)
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    masks = [(u - 30) ** 2 + (v - 25) ** 2 < 150,          # disc
             (u < 12) | (v >= H - 5),                       # L along two image borders
             rng.random((H, W)) > 0.7,                      # scattered pixels over the whole image
             (u == W - 1) & (v > 10)]                        # one column at the right border
    got = region_features_batch(ctx, np.stack(masks))
    stop = feature_groups(8)["color"].stop
    for m, f in zip(masks, got):
        np.testing.assert_array_equal(f[:stop], _features_reference(ctx, m, 8))
    # regions given with a window that holds them (a loose one, the whole image): the same features
    boxes = [(10, 45, 10, 50), (0, H, 0, W), (0, H, 0, W), (5, H, W - 3, W)]
    np.testing.assert_array_equal(region_features_batch(ctx, np.stack(masks), np.array(boxes)), got)
    with pytest.raises(ValueError, match="boxes"):
        region_features_batch(ctx, np.stack(masks), np.zeros((2, 4), np.int64))


def test_region_histograms_equal_numpy_histogram_on_edges_nans_and_integers():
    from scenelib.retrieval import _hist

    rng = np.random.default_rng(5)
    for _ in range(300):
        bins = int(rng.integers(1, 40))
        lo = float(rng.normal())
        hi = lo + float(rng.uniform(0.01, 5.0))
        n = int(rng.integers(0, 200))
        x = rng.uniform(lo - 0.5, hi + 0.5, n)
        x[: n // 3] = rng.choice(np.linspace(lo, hi, bins + 1), n // 3)     # values on the bin edges
        if n > 5:
            x[0] = np.nan
        want = np.histogram(x, bins=bins, range=(lo, hi))[0].astype(np.float64)
        np.testing.assert_array_equal(_hist(x, bins, lo, hi), want / max(want.sum(), 1.0))
        words = rng.integers(-2, bins + 2, n)
        want = np.histogram(words, bins=bins, range=(-0.5, bins - 0.5))[0].astype(np.float64)
        np.testing.assert_array_equal(_hist(words, bins, -0.5, bins - 0.5), want / max(want.sum(), 1.0))
