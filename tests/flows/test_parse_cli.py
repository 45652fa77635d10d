"""``scene3d parse``: frame loading (files, frame folders, camera.json, depth scale), paths and
one-line errors for bad input (no models needed)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flows.cli import main
from scenelib.preprocess import work_scale_for
from service.errors import UserError
from service.frames import load_frame, load_frame_folder

from ..shared_data import SHARED

REAL = SHARED / "real"


def _write(tmp_path, depth_mm, camera: dict | None = None):
    rgb = np.full(depth_mm.shape + (3,), 120, np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(depth_mm).save(tmp_path / "depth.png")
    if camera is not None:
        (tmp_path / "camera.json").write_text(json.dumps(camera))
    return str(tmp_path / "rgb.png"), str(tmp_path / "depth.png")


CAM160 = {"width": 160, "height": 120, "fx": 130.0, "fy": 131.0, "cx": 80.0, "cy": 60.0}


def test_load_frame_png_mm_and_npy_m(tmp_path):
    depth = np.full((120, 160), 1500, np.uint16)
    depth[0, 0] = 0
    rgb, dpng = _write(tmp_path, depth)
    f = load_frame(rgb, dpng, "100,100,80,60")
    assert f.depth[5, 5] == pytest.approx(1.5) and f.depth[0, 0] == 0 and f.camera.fx == 100
    np.save(tmp_path / "d.npy", np.full((120, 160), 2.25, np.float32))
    g = load_frame(rgb, str(tmp_path / "d.npy"), "100,100,80,60")
    assert g.depth[3, 3] == pytest.approx(2.25) and g.camera.fx == 100
    # TUM RGB-D's own PNGs hold 5000 units per metre
    t = load_frame(rgb, dpng, "100,100,80,60", depth_scale=5000)
    assert t.depth[5, 5] == pytest.approx(0.3)


def test_nyu_default_only_for_640x480(tmp_path):
    rgb, dpng = _write(tmp_path, np.full((480, 640), 2000, np.uint16))
    f = load_frame(rgb, dpng)
    assert f.camera.fx == pytest.approx(518.8579) and work_scale_for(f.camera.width) == 4
    small = tmp_path / "small"
    small.mkdir()
    srgb, sdep = _write(small, np.full((120, 160), 2000, np.uint16))
    with pytest.raises(UserError, match="--camera camera.json or --intrinsics"):
        load_frame(srgb, sdep)


def test_camera_json_with_gravity_and_frame_folder(tmp_path):
    # SUN RGB-D's Rtilt for a camera pitched 20° down: up in the camera frame is (0, -cos, -sin)
    a = np.radians(20)
    rtilt = [[1, 0, 0], [0, np.cos(a), np.sin(a)], [0, -np.sin(a), np.cos(a)]]
    cam = dict(CAM160, gravity_rotation_rows=rtilt)
    rgb, dpng = _write(tmp_path, np.full((120, 160), 1800, np.uint16), cam)
    f = load_frame(rgb, dpng, camera=str(tmp_path / "camera.json"))
    assert f.camera.fy == 131.0 and f.gravity is not None
    assert np.allclose(f.gravity, [0, -np.cos(a), -np.sin(a)], atol=1e-9)
    g = load_frame_folder(str(tmp_path))
    assert g.camera == f.camera and g.image_id == tmp_path.name and np.allclose(g.gravity, f.gravity)
    # --intrinsics overrides the folder's camera.json; both --camera and --intrinsics is an error
    assert load_frame_folder(str(tmp_path), intrinsics="90,90,80,60").camera.fx == 90
    with pytest.raises(UserError, match="not both"):
        load_frame(rgb, dpng, "90,90,80,60", camera=str(tmp_path / "camera.json"))
    # a camera.json for another size
    (tmp_path / "other.json").write_text(json.dumps(dict(CAM160, width=320, height=240)))
    with pytest.raises(UserError, match="320x240"):
        load_frame(rgb, dpng, camera=str(tmp_path / "other.json"))


def test_frame_folder_errors(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_frame_folder(str(tmp_path / "nope"))
    _write(tmp_path, np.full((120, 160), 1000, np.uint16))
    with pytest.raises(UserError, match="lacks camera.json"):
        load_frame_folder(str(tmp_path))


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real frames not found at {REAL}")
def test_load_real_frames_as_folders():
    f = load_frame_folder(str(REAL / "tum_desk"))
    assert f.depth.shape == (480, 640) and 0.3 < np.median(f.depth[f.depth > 0]) < 5
    k = load_frame_folder(str(REAL / "sunrgbd_kv2_office"))
    assert k.camera.width == 730 and k.gravity is not None and k.gravity[1] < -0.9
    assert work_scale_for(k.camera.width) == 5


def _run(args, capsys):
    rc = main(["parse", *args])
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err


def test_parse_bad_inputs_one_line_each(tmp_path, capsys):
    ws = tmp_path / "ws"
    rgb, dpng = _write(tmp_path, np.full((120, 160), 1000, np.uint16), CAM160)
    cases = [
        (["--rgb", str(tmp_path / "nope.png"), "--depth", dpng, "--out", str(tmp_path / "x.glb")], "nope.png"),
        (["--rgb", rgb, "--depth", dpng, "--out", "x.obj"], "must end in .glb"),
        ([str(tmp_path), "--out", "/nonexistent_dir_scene3d/o.glb"], "/nonexistent_dir_scene3d does not exist"),
        ([str(tmp_path), "--out", str(tmp_path / "o.glb"), "--preview", str(tmp_path / "no" / "p.png")],
         "does not exist"),
        ([str(tmp_path), "--rgb", rgb, "--out", str(tmp_path / "o.glb")], "not both"),
        (["--rgb", rgb, "--out", str(tmp_path / "o.glb")], "both --rgb and --depth"),
        ([str(tmp_path), "--out", str(tmp_path / "o.glb"), "--depth-scale", "0"], "--depth-scale"),
        ([str(tmp_path), "--out", str(tmp_path / "o.glb"), "--depth-scale", "1"], "implausible"),
        ([str(tmp_path), "--out", str(tmp_path / "o.glb")], "does not exist"),            # the workspace
    ]
    for args, needle in cases:
        rc, err = _run([*args, "--workspace", str(ws)], capsys)
        assert rc == 2 and len(err) == 1 and err[0].startswith("error:"), (args, err)
        assert needle in err[0], (needle, err[0])
    assert not Path("/nonexistent_dir_scene3d").exists()
    assert not ws.exists()                              # reading never creates the workspace
    # an existing workspace without trained models: told to train first
    ws.mkdir()
    rc, err = _run([str(tmp_path), "--out", str(tmp_path / "s.glb"), "--workspace", str(ws)], capsys)
    assert rc == 2 and "scene3d train" in err[0]
    assert os.listdir(ws) == []
    # frame-level checks, independent of models
    zero = tmp_path / "zero"
    zero.mkdir()
    zrgb, zdep = _write(zero, np.zeros((120, 160), np.uint16))
    with pytest.raises(UserError, match="all zero"):
        load_frame(zrgb, zdep, "100,100,80,60")
    with pytest.raises(UserError, match="four numbers"):
        load_frame(rgb, dpng, "1,2,3")


def test_read_only_workspace_is_not_created(tmp_path):
    from storage import Workspace

    ws = Workspace(str(tmp_path / "typo"))
    assert ws.list_models() == [] and ws.list_datasets() == []
    assert not (tmp_path / "typo").exists()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        Workspace(str(tmp_path / "typo"), create=False)
    ws.dataset("d", create=True)                        # the first write makes it
    assert (tmp_path / "typo").is_dir()
