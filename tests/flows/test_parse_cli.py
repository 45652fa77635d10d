"""``scene3d parse``: frame loading and one-line errors for bad input (no models needed)."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flows.cli import main
from flows.commands.parse import load_frame

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"


def _write(tmp_path, depth_mm):
    rgb = np.full(depth_mm.shape + (3,), 120, np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    Image.fromarray(depth_mm).save(tmp_path / "depth.png")
    return str(tmp_path / "rgb.png"), str(tmp_path / "depth.png")


def test_load_frame_png_mm_and_npy_m(tmp_path):
    depth = np.full((120, 160), 1500, np.uint16)
    depth[0, 0] = 0
    rgb, dpng = _write(tmp_path, depth)
    f = load_frame(rgb, dpng)
    assert f.depth[5, 5] == pytest.approx(1.5) and f.depth[0, 0] == 0
    assert f.camera.width == 160 and f.camera.fx == pytest.approx(518.8579 / 4)  # NYU / 4
    np.save(tmp_path / "d.npy", np.full((120, 160), 2.25, np.float32))
    g = load_frame(rgb, str(tmp_path / "d.npy"), "100,100,80,60")
    assert g.depth[3, 3] == pytest.approx(2.25) and g.camera.fx == 100


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real frames not found at {REAL}")
def test_load_real_frame_with_intrinsics():
    d = REAL / "tum_desk"
    f = load_frame(str(d / "rgb.png"), str(d / "depth.png"), "535.4,539.2,320.1,247.6")
    assert f.depth.shape == (480, 640) and 0.3 < np.median(f.depth[f.depth > 0]) < 5


def test_parse_bad_inputs_one_line_each(tmp_path, capsys):
    ws = str(tmp_path / "ws")
    rgb, dpng = _write(tmp_path, np.full((120, 160), 1000, np.uint16))
    zero = tmp_path / "zero"
    zero.mkdir()
    zrgb, zdep = _write(zero, np.zeros((120, 160), np.uint16))
    odd = tmp_path / "odd"
    odd.mkdir()
    orgb, odep = _write(odd, np.full((100, 150), 1000, np.uint16))
    cases = [
        (["--rgb", str(tmp_path / "nope.png"), "--depth", dpng, "--out", "x.glb"], None),
        (["--rgb", rgb, "--depth", dpng, "--out", "x.obj"], "must end in .glb"),
    ]
    for args, needle in cases:
        assert main(["parse", *args, "--workspace", ws]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:"), err
        assert (needle or "nope.png") in err[0]
    # no trained models in the workspace: told to train first
    assert main(["parse", "--rgb", rgb, "--depth", dpng, "--out", str(tmp_path / "s.glb"), "--workspace", ws]) == 2
    assert "scene3d train" in capsys.readouterr().err
    # frame-level checks, independent of models
    with pytest.raises(Exception, match="all zero"):
        load_frame(zrgb, zdep)
    with pytest.raises(Exception, match="--intrinsics"):
        load_frame(orgb, odep)
    with pytest.raises(Exception, match="four numbers"):
        load_frame(rgb, dpng, "1,2,3")
