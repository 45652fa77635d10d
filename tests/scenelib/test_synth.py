"""SynthRooms: determinism, GT consistency, sensor model, variety, placement, CLI."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scenelib.camera import NYU_CAMERA
from scenelib.render import render
from scenelib.synth import (CATEGORIES, CATEGORY_ID, FURNITURE, ROOM_SHAPES, SMALL, SynthConfig,
                            build_object, generate_scene, split_of)
from scenelib.synth.pose import (NYU_PITCH_RANGE_DEG, NYU_PITCH_SKEWNORM, camera_rotation, sample_pitch_deg,
                                  wall_label)
from scenelib.synth.sensor import KinectModel, kinect_depth
from scenelib.voxel import VoxelGrid, voxelize_mesh
from ..shared_data import SHARED

SMALL_CFG = SynthConfig(width=160, height=120)


@pytest.fixture(scope="module")
def scenes():
    return [generate_scene(7, i, SMALL_CFG) for i in range(4)]


def test_same_seed_identical_different_seed_differs(scenes):
    a = scenes[1]
    b = generate_scene(7, 1, SMALL_CFG)
    for name in ("rgb", "depth", "depth_raw", "labels", "instances"):
        x, y = getattr(a.frame, name), getattr(b.frame, name)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
    assert a.depth_clean.tobytes() == b.depth_clean.tobytes()
    assert a.gt.to_json() == b.gt.to_json()
    c = generate_scene(8, 1, SMALL_CFG)
    assert c.frame.rgb.tobytes() != a.frame.rgb.tobytes()
    assert not np.array_equal(c.depth_clean, a.depth_clean)


def test_frame_contract(scenes):
    for s in scenes:
        f = s.frame
        assert f.rgb.shape == (120, 160, 3) and f.rgb.dtype == np.uint8
        assert f.depth.dtype == np.float32 and f.depth_raw.dtype == np.float32
        assert f.camera == NYU_CAMERA.scaled(0.25) == s.gt.camera
        f.validate_depth()
        raw = f.depth_raw
        assert ((raw == 0) | ((raw >= 0.5) & (raw <= 10.0))).all()
        assert (raw == 0).any() and (raw > 0).mean() > 0.6
        filled = f.depth[raw == 0]
        assert (filled > 0).mean() > 0.95           # NYU-like filled depth
        R = s.gt.room_from_camera
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
        assert f.gravity is None                    # NYU's labelled frames carry no gravity
        assert s.split == split_of(int(f.image_id))
        for o in s.gt.objects:
            assert o.exemplar == f"synthrooms/{s.split}/{f.image_id}/{o.id}"


def test_noisy_gravity_is_one_to_three_degrees_off():
    cfg = SynthConfig(width=40, height=30, gravity="noisy")
    errs = []
    for i in range(6):
        s = generate_scene(3, i, cfg)
        up = s.gt.room_from_camera.T @ np.array([0, 1.0, 0])
        errs.append(np.degrees(np.arccos(np.clip(up @ s.frame.gravity, -1, 1))))
        assert s.attrs["gravity_mode"] == "noisy"
    assert 1.0 - 1e-6 <= min(errs) and max(errs) <= 3.0 + 1e-6, errs
    assert np.ptp(errs) > 0.2  # a random error, not a fixed offset
    with pytest.raises(ValueError, match="gravity"):
        SynthConfig(gravity="exact")
    with pytest.raises(ValueError, match="version"):
        SynthConfig(version="synthrooms/1")


#: sha256 of scene (3, 1) of synthrooms/3 at 160x120, computed with the generator
#: before synthrooms/4 existed: the old version must stay reproducible by name.
_V3_HASHES = {1: "32a1fe893919ad9a54de31bd88e1a3517b5fb4b95af57d81703d191e827f629c"}
#: made by the synthrooms/4 generator before synthrooms/5 existed (seed 3, scene 1, 160x120)
_V4_HASHES = {1: "67c820e418307a3d0241d1358ebd9eab3f33094ef9eab9134959f7a832528a09"}
#: made by the synthrooms/5 generator before synthrooms/6 existed (seed 3, scene 1, 160x120)
_V5_HASHES = {1: "cd9d11934677c8ae2588fcc80948583fc8cb59557bbe3a2e76f7b11b30d6a0f1"}
#: made by the synthrooms/6 generator before synthrooms/7 existed (seed 103, scene 34, 160x120:
#: an L-shaped office whose hall behind a door reached into the room)
_V6_HASHES = {(103, 34): "55a80c349ccf7e1e6aa8ca2f5bd4ebeff8fafff61ae889d6830b1577590bdae9"}
#: made by the synthrooms/7 generator before synthrooms/8 existed (seed 3, scene 1, 160x120)
_V7_HASHES = {(3, 1): "b422306edb03cfd0cc6c5c2a61efc55a0c6cb12ebb6a1ef8c4ea255b98f9f0df"}
#: made by the synthrooms/8 generator before synthrooms/9 existed (seed 2026, scene 26, 160x120:
#: a kitchen with a counter)
_V8_HASHES = {(2026, 26): "928e8fbc16c6fd54501a4fa3600c98d2511bbb82b03c1e4a6d40cfa69a99fd2d"}
#: made by the synthrooms/9 generator before synthrooms/10 existed (seed 3, scene 2, 160x120: its
#: wall ahead is 4.3 m away, beyond synthrooms/10's range)
_V9_HASHES = {(3, 2): "50cdd00cafb9cfc4b45ce01cf2fdf03d5ff3fe549612142790233cea634ce9b2"}


def _scene_hash(s) -> str:
    import hashlib

    m = hashlib.sha256()
    f = s.frame
    for a in (f.rgb, f.depth, f.depth_raw, f.labels, f.instances, s.depth_clean, s.layout):
        m.update(np.ascontiguousarray(a).tobytes())
    m.update(np.asarray(f.gravity if f.gravity is not None else [], np.float64).tobytes())
    m.update(s.gt.to_json().encode())
    return m.hexdigest()


def test_old_generator_version_reproduces_its_scenes():
    cfg = SynthConfig(width=160, height=120, version="synthrooms/3")
    s = generate_scene(3, 1, cfg)
    assert s.attrs["generator"] == "synthrooms/3" and s.frame.gravity is not None
    assert _scene_hash(s) == _V3_HASHES[1]
    v4 = generate_scene(3, 1, SynthConfig(width=160, height=120, version="synthrooms/4"))
    assert v4.attrs["generator"] == "synthrooms/4" and v4.frame.gravity is None
    assert _scene_hash(v4) == _V4_HASHES[1]
    v5 = generate_scene(3, 1, SynthConfig(width=160, height=120, version="synthrooms/5"))
    assert v5.attrs["generator"] == "synthrooms/5" and v5.frame.gravity is None
    assert _scene_hash(v5) == _V5_HASHES[1]
    v6 = generate_scene(103, 34, SynthConfig(width=160, height=120, version="synthrooms/6"))
    assert v6.attrs["generator"] == "synthrooms/6" and _scene_hash(v6) == _V6_HASHES[(103, 34)]
    v7 = generate_scene(3, 1, SynthConfig(width=160, height=120, version="synthrooms/7"))
    assert v7.attrs["generator"] == "synthrooms/7" and _scene_hash(v7) == _V7_HASHES[(3, 1)]
    v8 = generate_scene(2026, 26, SynthConfig(width=160, height=120, version="synthrooms/8"))
    assert v8.attrs["generator"] == "synthrooms/8" and _scene_hash(v8) == _V8_HASHES[(2026, 26)]
    assert _scene_hash(generate_scene(2026, 26, SynthConfig(width=160, height=120))) != _V8_HASHES[(2026, 26)]
    v9 = generate_scene(3, 2, SynthConfig(width=160, height=120, version="synthrooms/9"))
    assert v9.attrs["generator"] == "synthrooms/9" and _scene_hash(v9) == _V9_HASHES[(3, 2)]
    assert _scene_hash(generate_scene(3, 2, SynthConfig(width=160, height=120))) != _V9_HASHES[(3, 2)]
    new = generate_scene(3, 1, SynthConfig(width=160, height=120))
    assert new.attrs["generator"] == "synthrooms/10" and new.frame.gravity is None
    assert _scene_hash(new) not in (_V3_HASHES[1], _V4_HASHES[1], _V5_HASHES[1], _V7_HASHES[(3, 1)])
    assert _scene_hash(generate_scene(103, 34, SynthConfig(width=160, height=120))) != _V6_HASHES[(103, 34)]


def test_v10_shoots_closer_than_v9():
    """synthrooms/10: the wall straight ahead is 1.8-3.8 m from the camera (synthrooms/9: 2.2-4.6 m),
    with more box-outs; the rest of the preset is synthrooms/9's."""
    from scenelib.synth.generate import PRESETS

    v9, v10 = PRESETS["synthrooms/9"]["nyu"], PRESETS["synthrooms/10"]["nyu"]
    assert {k for k in v9 if v9[k] != v10[k]} == {"view_range", "jogs"}
    assert PRESETS["synthrooms/10"]["hard"]["view_range"] == (1.8, 3.8)
    dist = {v: [generate_scene(5, i, SynthConfig(width=40, height=30, version=v)).attrs["pose"]["view_distance"]
                for i in range(6)] for v in ("synthrooms/9", "synthrooms/10")}
    assert all(1.8 <= d <= 3.8 for d in dist["synthrooms/10"]), dist
    assert all(2.2 <= d <= 4.6 for d in dist["synthrooms/9"]), dist
    assert np.mean(dist["synthrooms/10"]) < np.mean(dist["synthrooms/9"])


def test_sensor_calibration_error_moves_only_the_depth_by_its_disparity_field():
    """synthrooms/8: the same scene as synthrooms/7 (colour, labels, ground truth), seen by a Kinect
    whose disparity is off by the recorded calibration field: a depth error growing with z²."""
    from scenelib.synth.sensor import KinectModel, calibration_field

    old = generate_scene(3, 1, SynthConfig(width=160, height=120, version="synthrooms/7"))
    new = generate_scene(3, 1, SynthConfig(width=160, height=120, version="synthrooms/8"))
    for a in ("rgb", "labels", "instances"):
        assert np.array_equal(getattr(old.frame, a), getattr(new.frame, a)), a
    assert np.array_equal(old.depth_clean, new.depth_clean) and old.gt.to_json() == new.gt.to_json()
    assert "disparity_calibration_px" not in old.attrs
    terms = new.attrs["disparity_calibration_px"]
    assert set(terms) == {"offset", "tilt_x", "tilt_y", "radial"} and terms["offset"] != 0.0
    k = KinectModel.for_version("synthrooms/8")
    assert k.offset_sd > 0 and k.distortion_sd > 0
    assert KinectModel.for_version("synthrooms/7").offset_sd == 0.0

    # the field the generator drew, rebuilt from its terms, is what separates the two raw depths
    H, W = new.frame.depth_raw.shape
    y = ((np.arange(H) + 0.5) / H * 2 - 1)[:, None]
    x = ((np.arange(W) + 0.5) / W * 2 - 1)[None, :]
    field = terms["offset"] + terms["tilt_x"] * x + terms["tilt_y"] * y + terms["radial"] * (x**2 + y**2 - 2 / 3)
    fb = k.focal * k.baseline
    both = (old.frame.depth_raw > 0) & (new.frame.depth_raw > 0)
    shift = fb / new.frame.depth_raw[both] - fb / old.frame.depth_raw[both]
    # the same noise draws, then 1/8-px quantisation: each pixel within a step of the field
    assert np.abs(shift - field[both]).max() <= k.quant + 1e-4
    assert abs(np.mean(shift - field[both])) < 0.02

    # the field itself: a constant offset sd, low-order terms, drawn from its own stream
    rng = np.random.default_rng(0)
    offsets = [calibration_field(rng, (12, 16), k)[1]["offset"] for _ in range(400)]
    assert 0.12 < np.std(offsets) < 0.18
    f0, t0 = calibration_field(np.random.default_rng(5), (12, 16), KinectModel())
    assert not f0.any() and t0 == {"offset": 0.0, "tilt_x": 0.0, "tilt_y": 0.0, "radial": 0.0}


def test_nothing_seen_through_an_opening_stands_inside_the_room():
    """synthrooms/7: the hall behind a door of an L-shaped room no longer reaches into its other arm.

    In synthrooms/6 scene (103, 34) the hall's back plate stood 0.7 m in front of the room's walls
    across most of the view: in the sensor's depth and colour, not in the ground truth.
    """
    from scenelib.synth import room as room_module
    from scenelib.synth.stats import image_stats

    entered = {}
    real = room_module.Room.backdrops

    def spy(self, rng, *, outside=False):
        meshes = real(self, rng, outside=outside)
        entered[outside] = any(self._enters(v.min(0), v.max(0)) for v, _ in meshes)
        return meshes

    room_module.Room.backdrops = spy
    try:
        old = generate_scene(103, 34, SynthConfig(width=160, height=120, version="synthrooms/6"))
        new = generate_scene(103, 34, SynthConfig(width=160, height=120))
    finally:
        room_module.Room.backdrops = real
    assert entered == {False: True, True: False}
    assert image_stats(old.gt, old.frame.depth, freespace=False)["visible_err_m"] > 0.5
    # the sensor now sees the room's own walls where the ground truth has them
    assert image_stats(new.gt, new.frame.depth, freespace=False)["visible_err_m"] < 0.03


def test_gt_render_reproduces_clean_depth_and_maps(scenes):
    for s in scenes:
        r = render(s.gt)
        assert np.array_equal(r.depth, s.depth_clean)
        inst = s.frame.instances
        on = inst > 0
        assert np.array_equal(on, r.instance >= 0)
        cats = np.array([CATEGORY_ID[o.category] for o in s.gt.objects])
        ids = np.array([o.id for o in s.gt.objects])
        assert np.array_equal(ids, np.arange(len(ids)))
        assert np.array_equal(s.categories[on], cats[inst[on] - 1])
        # every pixel is an object, a layout surface, or an opening (a hole of a wall)
        lay = (~on) & (s.categories > 0)
        assert (r.layout[lay] > 0).all()
        miss = r.depth == 0
        hole_mask = np.zeros_like(miss)
        cam = s.gt.camera
        for surf in s.gt.layouts:
            for h in surf.holes:
                if (h[:, 2] <= 0.05).any():
                    hole_mask[:] = True   # a hole crossing the camera plane: skip the check
                    continue
                uv = cam.project(h)
                c0, c1 = int(np.floor(uv[:, 0].min())) - 1, int(np.ceil(uv[:, 0].max())) + 2
                r0, r1 = int(np.floor(uv[:, 1].min())) - 1, int(np.ceil(uv[:, 1].max())) + 2
                hole_mask[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = True
        assert (hole_mask[miss]).all()
        assert (s.categories[miss] == 0).all()
        # layout-only render has a surface wherever the full render hits layout
        assert (s.layout[lay] == r.layout[lay]).all()


def test_noise_grows_with_depth_squared():
    """Fit sigma(z) = a z^p on a plane at many depths: p ≈ 2 (disparity quantisation + noise)."""
    rng = np.random.default_rng(0)
    cam = NYU_CAMERA.scaled(0.5)
    zs = np.array([1.0, 1.5, 2.0, 3.0, 4.0, 5.0])
    sig = []
    for z in zs:
        depth = np.full(cam.shape, z, np.float32)
        normals = np.zeros(cam.shape + (3,), np.float32)
        normals[..., 2] = -1
        raw = kinect_depth(depth, normals, np.full(cam.shape, 0.6), np.zeros(cam.shape, bool), cam,
                           rng, KinectModel(far=(50.0, 60.0)))
        ok = raw > 0
        sig.append(np.std(raw[ok] - z))
    p, loga = np.polyfit(np.log(zs), np.log(sig), 1)
    assert 1.7 < p < 2.3, p
    # Kinect v1 magnitude: a few mm at 1 m, several cm at 5 m
    assert 0.0005 < sig[0] < 0.006 and 0.02 < sig[-1] < 0.12


def _plane(cam, normal, offset):
    """z-depth and normals of the plane ``n·X = offset`` (camera frame), 0 where it is behind."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    z = offset / (cam.rays().astype(float) @ n)
    z = np.where(z > 0, z, 0.0)
    return z.astype(np.float32), np.broadcast_to(n * -np.sign(offset), cam.shape + (3,)).astype(np.float32)


def test_disparity_gradient_of_a_plane_and_steep_dropout():
    """synthrooms/9: the disparity's image gradient on a plane is b·|n_xy|/|c| px per px (checked
    against finite differences of f·b/z); a surface seen edge-on close beside the camera loses its
    depth, a floor at the same incidence far away keeps it."""
    from scenelib.synth.sensor import disparity_gradient

    cam = NYU_CAMERA.scaled(0.5)
    k9, k8 = KinectModel.for_version("synthrooms/9"), KinectModel.for_version("synthrooms/8")
    assert k8.steep == (0.0, 0.0) and k9.steep[1] > k9.steep[0] > 0
    for bad in ((0.4, 0.25), (-0.1, 0.3), (0.3, 0.3)):
        with pytest.raises(ValueError, match="KinectModel.steep"):
            KinectModel(steep=bad)
    # a tilted plane 2 m away: the analytic gradient is the finite-difference one, at any scale
    z, n = _plane(cam, [0.3, -0.2, -1.0], -2.0)
    g = disparity_gradient(z, n, cam, k9.baseline)
    d = cam.fx * k9.baseline / z.astype(float)
    fd = np.hypot(np.gradient(d, axis=1), np.gradient(d, axis=0))
    assert np.allclose(g[5:-5, 5:-5], fd[5:-5, 5:-5], rtol=1e-3)
    assert np.allclose(disparity_gradient(*_plane(NYU_CAMERA, [0.3, -0.2, -1.0], -2.0), NYU_CAMERA).mean(),
                       g.mean(), rtol=1e-3)

    lit, no_shadow = np.full(cam.shape, 0.6), np.zeros(cam.shape, bool)
    # the side of a cabinet 0.15 m (0.5 px per px) and 0.2 m (0.375) to the right of the camera,
    # seen edge-on: lost, mostly lost; kept by synthrooms/8's sensor
    kept = []
    for x in (0.15, 0.2):
        z, n = _plane(cam, [1.0, 0.0, 0.0], x)
        side = (z > 0.6) & (z < 4.0)
        assert np.allclose(disparity_gradient(z, n, cam)[side], 0.075 / x)
        raw9 = kinect_depth(z, n, lit, no_shadow, cam, np.random.default_rng(1), k9)
        raw8 = kinect_depth(z, n, lit, no_shadow, cam, np.random.default_rng(1), k8)
        kept.append(((raw9[side] > 0).mean(), (raw8[side] > 0).mean()))
    assert kept[0][0] < 0.01 < kept[1][0] < 0.3 < 0.6 < min(kept[0][1], kept[1][1])
    # a floor 1.3 m below the camera, 5-8 m away (incidence 75-81°): 0.058 px per px, kept
    z, n = _plane(cam, [0.0, 1.0, 0.0], 1.3)
    far = (z > 5.0) & (z < 8.0)
    assert far.sum() > 50 and np.allclose(disparity_gradient(z, n, cam)[far], 0.075 / 1.3)
    k_near = replace(k9, far=(50.0, 60.0))
    raw = kinect_depth(z, n, lit, no_shadow, cam, np.random.default_rng(1), k_near)
    ref = kinect_depth(z, n, lit, no_shadow, cam, np.random.default_rng(1), replace(k_near, steep=(0.0, 0.0)))
    assert np.array_equal(raw > 0, ref > 0)


def test_counters_and_vanities_are_labelled_as_nyu_labels_them():
    """synthrooms/9: a kitchen counter is its base cabinets ("cabinet") with a worktop ("counter")
    standing on them, a vanity a cabinet with the sink on it; synthrooms/8 had one object."""
    from scenelib.synth.library import build_object

    rng = np.random.default_rng(4)
    for cat, kw, other in (("counter", {}, "cabinet"), ("sink", {"kind": "vanity"}, "cabinet")):
        shape = build_object(cat, rng, **kw)
        pieces = shape.labelled_pieces()
        assert [p.category for p in pieces] == [cat, other]
        assert sum(len(p.faces) for p in pieces) == len(shape.faces)
        assert sum(len(p.part_boxes) for p in pieces) == len(shape.part_boxes)
        assert len(pieces[0].supports) == len(shape.supports) and not len(pieces[1].supports)
        top, base = pieces
        assert base.lo[1] == shape.lo[1] and top.lo[1] == pytest.approx(base.hi[1], abs=0.02)
        for p in pieces:  # every face indexes the piece's own vertices, every part a material
            assert p.faces.max() == len(p.vertices) - 1 and p.face_part.max() == len(p.part_boxes) - 1
    bed = build_object("bed", rng)
    assert bed.part_category is None and bed.labelled_pieces() == [bed]

    def worktops_on_cabinets(scene):
        R = scene.gt.room_from_camera
        ext = {o.id: (o.camera_vertices() @ R.T) for o in scene.gt.objects}
        counters = [o for o in scene.gt.objects if o.category == "counter"]
        assert counters
        for c in counters:
            v = ext[c.id]
            assert np.ptp(v[:, 1]) < 0.05  # the worktop only
            below = scene.gt.objects[scene.attrs["support"][c.id]]
            assert below.category == "cabinet"
            assert ext[below.id][:, 1].max() == pytest.approx(v[:, 1].min(), abs=1e-6)
            assert (scene.frame.instances == c.id + 1).any()
        return counters, R

    # synthrooms/9 makes synthrooms/8's scenes (the same draws); synthrooms/10 labels its kitchens alike
    worktops_on_cabinets(generate_scene(2026, 34, SynthConfig(width=160, height=120)))
    new = generate_scene(2026, 26, SynthConfig(width=160, height=120, version="synthrooms/9"))
    old = generate_scene(2026, 26, SynthConfig(width=160, height=120, version="synthrooms/8"))
    counters, R = worktops_on_cabinets(new)
    old_counters = [o for o in old.gt.objects if o.category == "counter"]
    assert len(old_counters) == len(counters)
    assert all(np.ptp((o.camera_vertices() @ R.T)[:, 1]) > 0.8 for o in old_counters)
    # the same furniture in the same poses: the union of the meshes is unchanged
    assert sum(len(o.faces) for o in new.gt.objects) == sum(len(o.faces) for o in old.gt.objects)


def test_noise_on_generated_scenes_grows_with_depth(scenes):
    err, z = [], []
    for s in scenes:
        raw, clean = s.frame.depth_raw, s.depth_clean
        ok = (raw > 0) & (clean > 0) & (np.abs(raw - clean) < 0.3 * clean)
        err.append(raw[ok] - clean[ok])
        z.append(clean[ok])
    err, z = np.concatenate(err), np.concatenate(z)
    near = np.std(err[(z > 0.8) & (z < 1.8)])
    far = np.std(err[(z > 3.0) & (z < 5.0)])
    assert far > 2.5 * near


def test_dropout_concentrates_at_depth_edges(scenes):
    from scipy import ndimage

    rates_edge, rates_flat = [], []
    for s in scenes:
        d = s.depth_clean
        mx = ndimage.maximum_filter(d, 3)
        mn = ndimage.minimum_filter(np.where(d > 0, d, np.inf), 3)
        edge = (d > 0) & (mx - mn > 0.1 * d)
        flat = (d > 0) & ~ndimage.binary_dilation(edge, iterations=3) & (d < 4.0)
        miss = s.frame.depth_raw == 0
        rates_edge.append(miss[edge].mean())
        rates_flat.append(miss[flat].mean())
    assert np.mean(rates_edge) > 3 * np.mean(rates_flat)


NYU_ROTATIONS = SHARED / "nyu" / "camera_rotations_NYU.txt"


def _nyu_pitches_deg(path: Path) -> np.ndarray:
    """Pitch (degrees, negative = looking down) of NYU's real gravity-alignment rotations."""
    blocks = [b for b in path.read_text().split("\n\n") if b.strip()]
    R = np.array([np.loadtxt(b.splitlines()) for b in blocks])
    assert R.shape == (1449, 3, 3)
    # the optical axis (camera z) expressed in the aligned frame, elevation against its y axis;
    # the sign is chosen so that most cameras look down (a hand-held Kinect shooting rooms)
    return np.degrees(np.arcsin(R[:, 2, 1]))


def test_pitch_distribution_percentiles():
    """The pitch draw reproduces NYU's |pitch| percentiles (5/25/50/75/95 % = 1.0/4.1/8.0/11.9/18.7°)."""
    rng = np.random.default_rng(0)
    p = np.array([sample_pitch_deg(rng) for _ in range(20000)])
    assert p.min() >= NYU_PITCH_RANGE_DEG[0] and p.max() <= NYU_PITCH_RANGE_DEG[1]
    # signed percentiles of the real file: -18.7 / -11.9 / -8.0 / -4.1 / +1.0 degrees
    expected = np.array([-18.7, -11.9, -8.0, -4.1, 1.0])
    assert np.allclose(np.percentile(p, [5, 25, 50, 75, 95]), expected, atol=0.8)
    assert 0.04 < np.mean(p > 0) < 0.10  # a few cameras look slightly up
    # a uniform -35..-5 range would put the median at -18.5: clearly not this
    assert np.median(p) > -10


def test_pitch_distribution_matches_real_nyu_file():
    if not NYU_ROTATIONS.exists():
        pytest.skip(f"{NYU_ROTATIONS} not present")
    from scipy import stats

    real = _nyu_pitches_deg(NYU_ROTATIONS)
    assert np.median(real) < 0  # cameras look down
    rng = np.random.default_rng(1)
    ours = np.array([sample_pitch_deg(rng) for _ in range(5000)])
    assert np.allclose(np.percentile(ours, [5, 25, 50, 75, 95]), np.percentile(real, [5, 25, 50, 75, 95]),
                       atol=0.8)
    assert stats.ks_2samp(real, ours).statistic < 0.05
    # the embedded constants are the maximum-likelihood skew-normal fit of the file
    a, loc, scale = stats.skewnorm.fit(real)
    assert np.allclose((a, loc, scale), NYU_PITCH_SKEWNORM, atol=0.05)


def test_camera_pose_ranges():
    pitches = []
    for i in range(12):
        s = generate_scene(3, i, SynthConfig(width=80, height=60))
        pose = s.attrs["pose"]
        pitches.append(pose["pitch_deg"])
        assert 1.0 <= pose["height"] <= 1.8
        assert NYU_PITCH_RANGE_DEG[0] <= pose["pitch_deg"] <= NYU_PITCH_RANGE_DEG[1]
        assert abs(pose["roll_deg"]) <= 2.5
        R = s.gt.room_from_camera
        fwd = R[:, 2]
        assert np.isclose(np.degrees(np.arcsin(fwd[1])), pose["pitch_deg"], atol=1e-6)
        # the floor lies 'height' below the camera: floor plane offset in camera frame
        floor = [l for l in s.gt.layouts if l.label == 1][0]
        assert np.isclose(floor.plane[3], pose["height"], atol=1e-9)
        assert np.allclose(floor.plane[:3], R.T @ [0, 1, 0])
    # nearly level, mostly looking down (NYU median -8 deg), never the old -18.5 deg median
    assert -14.0 < np.median(pitches) < -2.0, pitches


def test_wall_label_rule():
    # camera looking along +z (yaw 0): the wall at large z faces it (-z normal) -> front
    assert wall_label(np.array([0, 0, -1.0]), 0.0) == 5
    # camera right is -x for yaw 0 (x right in the camera = -x world); a wall whose
    # inward normal points to the camera's right is on the left
    R = camera_rotation(0.0, 0.0, 0.0)
    right = R[:, 0]
    assert wall_label(right, 0.0) == 3 and wall_label(-right, 0.0) == 4


def test_split_fraction_like_nyu():
    tr = np.mean([split_of(i) == "train" for i in range(2000)])
    assert 0.52 < tr < 0.58


def test_library_variety_and_fresh_instances():
    rng = np.random.default_rng(0)
    assert len(FURNITURE) >= 12 and len(SMALL) >= 4
    for c in FURNITURE + SMALL:
        a, b = build_object(c, rng), build_object(c, rng)
        assert a.category == c and len(a.faces) > 0
        assert a.vertices.min(0)[1] == pytest.approx(0.0, abs=1e-9)
        assert a.vertices.shape != b.vertices.shape or not np.allclose(a.vertices, b.vertices)
    assert len(set(CATEGORIES)) == len(CATEGORIES)
    with pytest.raises(ValueError, match="category"):
        build_object("spaceship", rng)
    with pytest.raises(ValueError, match="difficulty"):
        SynthConfig(difficulty="insane")
    with pytest.raises(ValueError, match="4:3"):
        SynthConfig(width=100, height=100)


def test_variety_over_40_scenes():
    cfg = SynthConfig(width=40, height=30)
    cats, shapes, types = set(), set(), set()
    for i in range(40):
        s = generate_scene(11, i, cfg)
        cats |= set(s.attrs["placed_categories"])
        shapes.add(s.attrs["room_shape"])
        types.add(s.attrs["scene_type"])
    assert set(FURNITURE) <= cats, set(FURNITURE) - cats
    assert set(ROOM_SHAPES) == shapes
    assert len(types) >= 6


def test_no_interpenetration_and_support(scenes):
    import open3d as o3d

    for s in scenes[:3]:
        R = s.gt.room_from_camera
        pts = np.concatenate([l.polygon for l in s.gt.layouts]) @ R.T
        off = np.array([0.0037, 0.0051, 0.0029])
        grid = VoxelGrid.around(pts.min(0) - 0.1, pts.max(0) + 0.1, 0.02)
        grid = VoxelGrid(tuple(np.array(grid.origin) + off), grid.size, grid.shape)
        count = np.zeros(grid.shape, np.int16)
        for o in s.gt.objects:
            count += voxelize_mesh(o.camera_vertices() @ R.T, o.faces, grid)
        assert count.max() <= 1, "objects interpenetrate"
        # every object placed on another rests on it: just below its bottom is inside the support
        floor_y = (np.array([l.polygon for l in s.gt.layouts if l.label == 1][0]) @ R.T)[:, 1].mean()
        for o, sup in zip(s.gt.objects, s.attrs["support"]):
            v = o.camera_vertices() @ R.T
            bottom = v[:, 1].min()
            if sup == -1:
                assert bottom == pytest.approx(floor_y, abs=1e-6)
            elif sup >= 0:
                parent = s.gt.objects[sup]
                pv = parent.camera_vertices() @ R.T
                sc = o3d.t.geometry.RaycastingScene()
                sc.add_triangles(o3d.core.Tensor(pv.astype(np.float32)),
                                 o3d.core.Tensor(parent.faces.astype(np.uint32)))
                foot = v[v[:, 1] < bottom + 1e-6].mean(0)
                start = foot + [0, 0.01, 0]  # 1 cm above the bottom (below any shelf above it)
                hit = sc.cast_rays(o3d.core.Tensor(np.r_[start, [0, -1, 0]][None].astype(np.float32)))
                t = float(hit["t_hit"].numpy()[0])
                # the downward ray meets the support's top exactly at the object's bottom
                assert t == pytest.approx(0.01, abs=1e-4), (o.category, parent.category, t)


def test_small_objects_rest_on_surfaces():
    """Small objects never float: each stands on the floor or on a support surface."""
    for i in range(6):
        s = generate_scene(5, i, SynthConfig(width=40, height=30))
        R = s.gt.room_from_camera
        floor_y = (np.array([l.polygon for l in s.gt.layouts if l.label == 1][0]) @ R.T)[:, 1].mean()
        tops = {}
        for o in s.gt.objects:
            tops[o.id] = np.round((o.camera_vertices() @ R.T)[:, 1], 5)
        for o, sup in zip(s.gt.objects, s.attrs["support"]):
            if o.category not in SMALL:
                continue
            bottom = (o.camera_vertices() @ R.T)[:, 1].min()
            if sup == -1:
                assert bottom == pytest.approx(floor_y, abs=1e-6)
            else:
                assert sup >= 0, (o.category, sup)
                assert np.isclose(tops[sup], round(bottom, 5), atol=2e-5).any()


def test_difficulty_knob_orders_occlusion():
    from scenelib.synth.stats import image_stats, summarize

    occ = {}
    for d in ("easy", "nyu", "hard"):
        cfg = SynthConfig(width=80, height=60, difficulty=d)
        rows = []
        for i in range(12):
            s = generate_scene(1, i, cfg)
            rows.append(image_stats(s.gt, s.frame.depth, freespace=False))
        occ[d] = summarize(rows)["occluded_frac"]
    assert occ["easy"] + 0.1 < occ["nyu"] < occ["hard"], occ


def test_cli_synth_writes_dataset(tmp_path, capsys):
    from flows.cli import main
    from storage import Workspace

    ws = str(tmp_path / "ws")
    assert main(["synth", "--scenes", "3", "--seed", "2", "--size", "80x60", "--jobs", "1",
                 "--dataset", "mini", "--workspace", ws]) == 0
    out = capsys.readouterr().out
    assert "generated 3 scenes" in out and "occluded pixels" in out
    assert "occupied voxels by category" in out
    ds = Workspace(ws).dataset("mini")
    assert ds.image_ids() == ["000000", "000001", "000002"]
    for i in ds.image_ids():
        ref = generate_scene(2, int(i), SynthConfig(width=80, height=60, prefix="mini"))
        f = ds.read_frame(i)
        assert np.array_equal(f.rgb, ref.frame.rgb) and np.array_equal(f.depth_raw, ref.frame.depth_raw)
        assert np.array_equal(ds.read_array(i, "depth_clean"), ref.depth_clean)
        assert ds.read_gt(i).equals(ref.gt)
        assert ds.image_attrs(i)["split"] == ref.split
    assert main(["synth", "--scenes", "2", "--size", "80x80", "--workspace", ws]) == 2
    assert "4:3" in capsys.readouterr().err


def test_bbox_recall_by_category_adds_up(scenes):
    """The per-category breakdown of the calibration covers the GT occupancy and pools into shares."""
    from scenelib.evaluation.scoring import prepare_ground_truth
    from scenelib.synth.stats import evaluation_stats, summarize

    rows = []
    for s in scenes[:2]:
        r = evaluation_stats(s.frame, s.gt)
        cats = r["bbox_by_category"]
        assert set(cats) <= {o.category for o in s.gt.objects}
        occupied = int(prepare_ground_truth(s.frame, s.gt).occupied.sum())
        total = sum(n for n, _ in cats.values())
        # objects touch but never interpenetrate: the union is the sum up to shared boundary voxels
        assert occupied <= total <= 1.1 * occupied, (occupied, total)
        assert all(0 <= hit <= n for n, hit in cats.values())
        hits = sum(hit for _, hit in cats.values())
        assert hits == pytest.approx(r["bbox_recall_num"], rel=0.1, abs=5)
        rows.append(r)
    sm = summarize(rows)["bbox_by_category"]
    assert sum(share for share, _ in sm.values()) == pytest.approx(1.0)
    shares = [share for share, _ in sm.values()]
    assert shares == sorted(shares, reverse=True)
    assert all(0.0 <= rc <= 1.0 for _, rc in sm.values())


@pytest.mark.slow
def test_calibrated_to_nyu():
    """At the default difficulty over >= 40 test scenes (see stats.py), every figure in NYU's band.

    Bands: occluded pixels 0.55-0.75 (NYU 0.66), gap 0.55-0.95 m (0.74), sensor freespace
    recall 0.70-0.90 (0.804), visible layout depth error 0.01-0.08 m (0.059), 4-8 layout
    surfaces per image, ``bbox`` occupancy precision 0.54 ± 0.12 (NYU 0.537) and recall
    0.26 ± 0.08 (NYU 0.262).
    """
    from scenelib.synth.stats import evaluation_stats, image_stats, summarize

    cfg = SynthConfig(width=160, height=120)
    rows, i = [], 0
    while len(rows) < 40:
        if split_of(i) == "test":
            s = generate_scene(0, i, cfg)
            r = image_stats(s.gt, s.frame.depth)
            r.update(evaluation_stats(s.frame, s.gt))
            rows.append(r)
        i += 1
    sm = summarize(rows)
    print("SynthRooms test split calibration:", sm)
    assert 0.55 <= sm["occluded_frac"] <= 0.75, sm
    assert 0.55 <= sm["gap_m"] <= 0.95, sm
    assert 0.70 <= sm["freespace_recall"] <= 0.90, sm
    # stats.py's scope opens the windows (their rays leave the room), the evaluation closes them
    assert abs(sm["freespace_recall"] - sm["sensor_freespace_recall"]) < 0.02, sm
    assert 0.01 <= sm["sensor_visible_err_m"] <= 0.08, sm
    assert 0.42 <= sm["bbox_precision"] <= 0.66, sm
    # this seed gives 0.273 (synthrooms/6: 0.347, and 0.367 at 320x240; synthrooms/5 0.357 / 0.398)
    assert 0.18 <= sm["bbox_recall"] <= 0.34, sm
    assert 4.0 <= sm["layout_surfaces"] <= 8.0, sm


@pytest.mark.slow
def test_ceiling_visible_in_a_share_of_images():
    """The near-level NYU pitch shows the ceiling in a good share of images (the old pitch range: 0 of 30)."""
    cfg = SynthConfig(width=80, height=60)
    seen, nsurf = [], []
    for i in range(40):
        s = generate_scene(5, i, cfg)
        r = render(s.gt, what="layout")
        seen.append(bool((r.layout == 2).any()))
        nsurf.append(len(np.unique(r.surface[r.surface >= 0])))
        # the camera sees the ceiling only if some image corner's ray points upwards (room y up)
        cam = cfg.camera
        corners = np.array([[(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0]
                            for u in (0, cam.width) for v in (0, cam.height)])
        if seen[-1]:
            assert (corners @ s.gt.room_from_camera.T)[:, 1].max() > 0
    # walls 2.2-4.6 m ahead, ceilings 2.3-3.0 m: a share of these 40 images show the ceiling
    assert 0.2 < np.mean(seen) < 0.9, np.mean(seen)
    assert np.mean(nsurf) >= 3.0, nsurf


# -- synthrooms/4: object visibility, support, Kinect holes -----------------------------------

def test_truncated_objects_are_truncated_in_their_instance_map(scenes):
    """Objects cut by the image border keep their in-image pixels (only those) in the instance map."""
    from scenelib.camera import Camera
    from scenelib.scene import SceneModel

    n_obj = n_cut = 0
    for s in scenes:
        cam = s.gt.camera
        pad = cam.width // 2  # a wider camera with the same focal length sees past the border
        big = Camera(cam.width + 2 * pad, cam.height + 2 * pad, cam.fx, cam.fy, cam.cx + pad, cam.cy + pad)
        for o in s.gt.objects:
            alone = render(SceneModel(big, s.gt.room_from_camera, [], [o]), big).instance >= 0
            inside = alone[pad:pad + cam.height, pad:pad + cam.width]
            mine = s.frame.instances == o.id + 1
            assert not (mine & ~inside).any()          # no pixel where the object is not
            if not mine.any():
                continue                              # a hidden support: in the GT, not in the image
            n_obj += 1
            if alone.sum() > inside.sum():             # the object extends past the image border
                n_cut += 1
                border = np.zeros(cam.shape, bool)
                border[0], border[-1], border[:, 0], border[:, -1] = True, True, True, True
                assert (inside & border).any()
    # a hand-held camera close to furniture cuts a good share of the objects it sees
    assert n_cut >= 0.2 * n_obj, (n_cut, n_obj)


def test_nothing_below_the_floor_or_floating_v4():
    """On the 3D GT of more synthrooms/4 scenes: every object is above the floor and supported."""
    for i in range(4, 8):
        s = generate_scene(7, i, SynthConfig(width=40, height=30))
        R = s.gt.room_from_camera
        floor_y = (np.array([l.polygon for l in s.gt.layouts if l.label == 1][0]) @ R.T)[:, 1].mean()
        walls = [l for l in s.gt.layouts if l.label >= 3]
        for o, sup in zip(s.gt.objects, s.attrs["support"]):
            v = o.camera_vertices() @ R.T
            assert v[:, 1].min() >= floor_y - 1e-6, o.category
            if sup == -1:
                assert v[:, 1].min() == pytest.approx(floor_y, abs=1e-6), o.category
            elif sup == -2:   # hung on a wall: its back touches a wall plane
                cv = o.camera_vertices()
                d = min(np.abs(cv @ w.plane[:3] + w.plane[3]).min() for w in walls)
                assert d < 0.02, (o.category, d)
            else:
                pv = s.gt.objects[sup].camera_vertices() @ R.T
                assert np.isclose(pv[:, 1], v[:, 1].min(), atol=2e-5).any(), (o.category, s.gt.objects[sup].category)


def test_chairs_pushed_under_tables_do_not_interpenetrate():
    from scenelib.synth.library import build_object
    from scenelib.synth.placement import Furnisher, FurnishStyle, _chair_at, _overlap
    from scenelib.synth.room import make_room

    rng = np.random.default_rng(4)
    room = make_room(rng, shape="rectangle", size=(5.0, 5.0), height=2.6, windows=0, doors=0, shelves=0,
                     soffit_prob=0.0)
    F = Furnisher(room, rng, style=FurnishStyle(under=1.0))
    t = F.free(build_object("table", rng), centre=room.outline.mean(0), spread=0.01)
    assert t is not None
    under = 0
    for side in ("front", "back", "left", "right"):
        c = _chair_at(F, rng, build_object("chair", rng), t, distance=0.1, side=side)
        if c is None:
            continue
        d = np.hypot(*(c.pos - t.pos)[[0, 2]])
        reach = np.hypot(*(t.shape.size[[0, 2]])) / 2
        under += d < reach           # the seat is inside the table's footprint radius
        others = np.concatenate([p.boxes for p in F.objects if p is not c])
        assert not _overlap(c.boxes, others)
    assert under >= 2


def test_guided_fill_keeps_object_edges():
    """A hole at an object's edge is filled from the object, not from the wall behind it."""
    from scenelib.synth.sensor import fill_depth

    raw = np.full((30, 40), 3.0, np.float32)
    raw[:, :20] = 1.0                      # an object at 1 m left of a wall at 3 m
    guide = np.where(np.arange(40) < 20, 1, 0)[None].repeat(30, 0)
    raw[:, 15:20] = 0                      # the object's right edge is missing
    raw[:, 20:23] = 0                      # and the wall's first columns (the projector shadow)
    plain, guided = fill_depth(raw), fill_depth(raw, guide=guide)
    assert np.allclose(guided[:, 15:20], 1.0) and np.allclose(guided[:, 20:23], 3.0)
    assert (plain[:, 15:20] > 1.5).any()   # the unguided fill bleeds the wall into the object
    with pytest.raises(ValueError, match="guide"):
        fill_depth(raw, guide=guide[:, :10])


def test_kinect_v4_holes_are_coherent_and_at_the_borders():
    """Far surfaces lose depth in patches (not salt and pepper) and the left band is invalid."""
    cam = NYU_CAMERA.scaled(0.5)
    normals = np.zeros(cam.shape + (3,), np.float32)
    normals[..., 2] = -1
    model = KinectModel.for_version("synthrooms/4")
    rng = np.random.default_rng(1)
    near = kinect_depth(np.full(cam.shape, 2.0, np.float32), normals, np.full(cam.shape, 0.6),
                        np.zeros(cam.shape, bool), cam, rng, model)
    band = int(model.border_px[0] * 0.5)
    assert (near[:, :band] == 0).all()
    assert (near[:, band + 24:-12] > 0).mean() > 0.99   # a flat lit wall at 2 m: no speckle
    far = kinect_depth(np.full(cam.shape, 7.0, np.float32), normals, np.full(cam.shape, 0.6),
                       np.zeros(cam.shape, bool), cam, rng, model)
    from scipy import ndimage

    miss = far[:, 30:-10] == 0
    assert 0.3 < miss.mean() < 0.9
    lab, n = ndimage.label(miss)
    assert miss.sum() / n > 50            # big patches, not isolated pixels
    old = kinect_depth(np.full(cam.shape, 7.0, np.float32), normals, np.full(cam.shape, 0.6),
                       np.zeros(cam.shape, bool), cam, rng, KinectModel())
    lab, n_old = ndimage.label(old == 0)
    assert (old == 0).sum() / n_old < miss.sum() / n


# -- synthrooms/5: box-outs, tall storage across from the camera, walls kept from the lens ----------

def test_box_outs_keep_a_simple_rectilinear_outline():
    from scenelib.synth.room import _add_jogs, make_room, point_in_outline

    rng = np.random.default_rng(2)
    base = make_room(np.random.default_rng(2), shape="rectangle", size=(4.0, 5.0), height=2.5, windows=0,
                     doors=0, shelves=0, soffit_prob=0.0)
    n_jogged = 0
    for i in range(20):
        room = make_room(np.random.default_rng(i), shape=str(rng.choice(ROOM_SHAPES)), size=(4.0, 5.0),
                         height=2.5, windows=1, doors=1, shelves=0, soffit_prob=0.3, jogs=2)
        o = room.outline
        e = np.roll(o, -1, axis=0) - o
        assert (np.linalg.norm(e, axis=1) > 0.1).all()
        assert (np.abs(e).min(axis=1) < 1e-9).all()              # every edge along x or z
        area = 0.5 * np.sum(o[:, 0] * np.roll(o[:, 1], -1) - np.roll(o[:, 0], -1) * o[:, 1])
        assert area > 0                                        # still counter-clockwise
        for w in room.walls:                                   # inward normals point into the room
            mid = 0.5 * (w.p0 + w.p1)
            assert point_in_outline(*(mid + 0.05 * w.normal), o) and not point_in_outline(*(mid - 0.05 * w.normal), o)
        n_jogged += len(o) > {"rectangle": 4, "l_shape": 6, "niche": 8}[room.shape]
    assert n_jogged >= 15
    jogged = _add_jogs(base.outline, np.random.default_rng(0), 1)
    assert len(jogged) == 8                                    # one box-out: three more walls (four edges)
    assert point_in_outline(2.0, 2.5, jogged)


def test_tall_storage_across_from_the_camera():
    """Tall closed pieces stand on the wall the camera faces, the camera between their sides."""
    from scenelib.synth.placement import Furnisher, _overlap, _tall_storage
    from scenelib.synth.room import make_room

    n_across = n_tall = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        room = make_room(rng, shape="rectangle", size=(4.5, 5.0), height=2.6, windows=0, doors=0, shelves=0,
                         soffit_prob=0.0)
        w = next(w for w in room.walls if w.normal[1] < -0.9)   # the wall a camera looking along +z faces
        z_wall = float(w.p0[1])
        cam = np.array([0.5 * (w.p0[0] + w.p1[0]), z_wall - 3.0])
        F = Furnisher(room, rng, camera_xz=cam)
        _tall_storage(F, rng, 3, ["wardrobe", "cabinet", "refrigerator"], camera_yaw=0.0)
        assert F.objects
        for p in F.objects:
            n_tall += 1
            assert p.shape.size[1] > 1.45 and p.lo[1] == pytest.approx(0.0)
            others = [q.boxes for q in F.objects if q is not p]
            assert not others or not _overlap(p.boxes, np.concatenate(others))
            n_across += bool(p.lo[2] > z_wall - 0.7 and p.lo[0] < cam[0] < p.hi[0])
    assert n_across >= 4, (n_across, n_tall)


@pytest.mark.slow
def test_v5_keeps_walls_away_from_the_lens_and_shows_more_layout():
    """No wall within ~1 m across the field of view; more layout surfaces per image than synthrooms/4."""
    from scenelib.camera import backproject

    nsurf = {"synthrooms/4": [], "synthrooms/5": []}
    near = []
    for v in nsurf:
        cfg = SynthConfig(width=40, height=30, version=v)
        for i in range(12):
            s = generate_scene(4, i, cfg)
            r = render(s.gt, what="layout")
            nsurf[v].append(len(np.unique(r.surface[r.surface >= 0])))
            if v == "synthrooms/5":
                walls = r.layout >= 3
                p = backproject(r.depth, cfg.camera)[walls] @ s.gt.room_from_camera.T
                near.append(np.hypot(p[:, 0], p[:, 2]).min() if len(p) else np.inf)
    assert np.mean(nsurf["synthrooms/5"]) >= np.mean(nsurf["synthrooms/4"]) + 0.4, nsurf
    assert min(near) > 0.6, near


# -- synthrooms/6: tall storage first, clear of the windows ---------------------------------------

def test_v6_tall_storage_first_clear_of_windows():
    """With ``tall_first`` the tall pieces keep clear of the windows and doors of their wall."""
    from scenelib.synth.placement import Furnisher, FurnishStyle, _covers_opening, _overlap, _tall_storage
    from scenelib.synth.room import make_room

    n_tall = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        room = make_room(rng, shape="rectangle", size=(4.5, 5.0), height=2.6, windows=2, doors=1, shelves=0,
                         soffit_prob=0.0)
        w = next(w for w in room.walls if w.normal[1] < -0.9)
        cam = np.array([0.5 * (w.p0[0] + w.p1[0]), float(w.p0[1]) - 3.0])
        F = Furnisher(room, rng, camera_xz=cam, style=FurnishStyle(tall=2.0, tall_first=1.0))
        _tall_storage(F, rng, 4, ["wardrobe", "cabinet", "refrigerator"], camera_yaw=0.0)
        for p in F.objects:
            n_tall += 1
            assert not _covers_opening(F, p), p.category
            others = [q.boxes for q in F.objects if q is not p]
            assert not others or not _overlap(p.boxes, np.concatenate(others))
    assert n_tall >= 8, n_tall


def test_v6_tall_storage_keeps_its_distance_from_the_camera():
    """``tall_min_dist``: no tall closed piece's footprint comes nearer the camera (without it, some do)."""
    from scenelib.synth.placement import Furnisher, FurnishStyle, _tall_storage
    from scenelib.synth.room import make_room

    def nearest(style, seed):
        rng = np.random.default_rng(seed)
        room = make_room(rng, shape="rectangle", size=(4.5, 5.0), height=2.6, windows=0, doors=0, shelves=0,
                         soffit_prob=0.0)
        w = next(w for w in room.walls if w.normal[1] < -0.9)
        cam = np.array([0.5 * (w.p0[0] + w.p1[0]), float(w.p0[1]) - 1.6])
        F = Furnisher(room, rng, camera_xz=cam, style=style)
        _tall_storage(F, rng, 4, ["wardrobe", "cabinet", "refrigerator"], camera_yaw=0.0)
        return [float(np.hypot(*np.maximum(np.maximum(p.lo[[0, 2]] - cam, cam - p.hi[[0, 2]]), 0.0)))
                for p in F.objects]

    free = [d for seed in range(6) for d in nearest(FurnishStyle(tall=2.0, tall_first=1.0), seed)]
    kept = [d for seed in range(6) for d in nearest(FurnishStyle(tall=2.0, tall_first=1.0, tall_min_dist=1.5), seed)]
    assert min(free) < 1.5, free
    assert kept and min(kept) >= 1.5, kept


def test_remove_last_frees_the_space_again():
    from scenelib.synth.placement import Furnisher
    from scenelib.synth.room import make_room

    rng = np.random.default_rng(0)
    room = make_room(rng, shape="rectangle", size=(4.0, 4.0), height=2.6, windows=0, doors=0, shelves=0,
                     soffit_prob=0.0)
    F = Furnisher(room, rng)
    shape = build_object("box", rng)
    n_boxes = len(F._all)
    assert F.try_add(shape, 0.0, np.array([2.0, 0.0, 2.0])) is not None
    assert F.try_add(shape, 0.0, np.array([2.0, 0.0, 2.0])) is None      # taken
    F.remove_last()
    assert len(F.objects) == 0 and len(F._all) == n_boxes
    assert F.try_add(shape, 0.0, np.array([2.0, 0.0, 2.0])) is not None  # free again


def test_v6_scenes_supported_not_floating_not_interpenetrating():
    """More synthrooms/6 (and 7-10: same furniture) scenes on the 3D GT: no object below the floor, none
    floating, none overlapping."""
    for i in range(8, 12):
        s = generate_scene(13, i, SynthConfig(width=40, height=30))
        assert s.attrs["generator"] == "synthrooms/10" and s.frame.gravity is None
        R = s.gt.room_from_camera
        floor_y = (np.array([l.polygon for l in s.gt.layouts if l.label == 1][0]) @ R.T)[:, 1].mean()
        walls = [l for l in s.gt.layouts if l.label >= 3]
        pts = np.concatenate([l.polygon for l in s.gt.layouts]) @ R.T
        grid = VoxelGrid.around(pts.min(0) - 0.1, pts.max(0) + 0.1, 0.03)
        grid = VoxelGrid(tuple(np.array(grid.origin) + [0.0041, 0.0057, 0.0023]), grid.size, grid.shape)
        count = np.zeros(grid.shape, np.int16)
        for o, sup in zip(s.gt.objects, s.attrs["support"]):
            v = o.camera_vertices() @ R.T
            count += voxelize_mesh(v, o.faces, grid)
            assert v[:, 1].min() >= floor_y - 1e-6, o.category
            if sup == -1:
                assert v[:, 1].min() == pytest.approx(floor_y, abs=1e-6), o.category
            elif sup == -2:
                cv = o.camera_vertices()
                assert min(np.abs(cv @ w.plane[:3] + w.plane[3]).min() for w in walls) < 0.02, o.category
            else:
                pv = s.gt.objects[sup].camera_vertices() @ R.T
                assert np.isclose(pv[:, 1], v[:, 1].min(), atol=2e-5).any(), o.category
        assert count.max() <= 1, "objects interpenetrate"


def test_preset_variants_take_numbers_and_ranges():
    """``benchmarks/synth_presets.py``: a variant overrides known knobs, numbers or ``lo:hi`` ranges."""
    import importlib.util
    from pathlib import Path

    from scenelib.synth.generate import GENERATOR_VERSION, PRESETS

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "synth_presets.py"
    spec = importlib.util.spec_from_file_location("synth_presets", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    preset = PRESETS[GENERATOR_VERSION]["nyu"]
    assert tool.parse_variant("", preset) == {}
    assert tool.parse_variant("tall=1.5, view_range=1.8:3.8", preset) == {"tall": 1.5, "view_range": (1.8, 3.8)}
    for bad in ("tall=1:2", "view_range=2", "view_range=a:b", "nonsense=1", "tall"):
        with pytest.raises(SystemExit, match="variant"):
            tool.parse_variant(bad, preset)
