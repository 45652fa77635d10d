"""Contact sheet: SynthRooms frames (colour + raw Kinect depth) beside the real RGB-D frames.

    python benchmarks/synth_contact_sheet.py OUT.png [--seed 21] [--scenes 12] [--size 320x240]
        [--version synthrooms/7] [--real DIR] [--thumb 200] [--colors 256]

Each tile is the colour image above its raw depth (turbo colour map, 0.5-6 m; missing depth
black), so the holes of the depth model can be compared with the real sensors' at a glance. The
real frames (``<real>/<name>/rgb.png``, ``depth.png`` in millimetres) make the last row.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from scenelib.synth import SynthConfig, generate_scene  # noqa: E402


def depth_rgb(depth_m: np.ndarray, lo: float = 0.5, hi: float = 6.0) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) uint8, turbo colour map, missing (0) black."""
    from matplotlib import colormaps

    t = np.clip((depth_m - lo) / (hi - lo), 0, 1)
    rgb = (colormaps["turbo"](t)[..., :3] * 255).astype(np.uint8)
    rgb[~(depth_m > 0)] = 0
    return rgb


def tile(rgb: np.ndarray, depth_m: np.ndarray, label: str, width: int) -> Image.Image:
    h = int(round(width * rgb.shape[0] / rgb.shape[1]))
    a = Image.fromarray(rgb).resize((width, h), Image.BILINEAR)
    b = Image.fromarray(depth_rgb(depth_m)).resize((width, h), Image.NEAREST)
    out = Image.new("RGB", (width, 2 * h + 14), "white")
    out.paste(a, (0, 14))
    out.paste(b, (0, 14 + h))
    ImageDraw.Draw(out).text((2, 1), label, fill="black")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--scenes", type=int, default=12)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--version", default=None)
    shared = os.environ.get("SCENE3D_SHARED_DATA") or str(Path(__file__).resolve().parents[2] / "shared" / "data")
    ap.add_argument("--real", default=str(Path(shared) / "real"),
                    help="folder of real frames (default: $SCENE3D_SHARED_DATA/real or ../shared/data/real)")
    ap.add_argument("--thumb", type=int, default=200, help="tile width in pixels")
    ap.add_argument("--cols", type=int, default=4)
    ap.add_argument("--colors", type=int, default=0, help="quantise to this many colours (smaller PNG)")
    a = ap.parse_args(argv)
    w, h = (int(x) for x in a.size.lower().split("x"))
    cfg = SynthConfig(width=w, height=h, **({"version": a.version} if a.version else {}))
    real = sorted(p for p in Path(a.real).glob("*") if (p / "rgb.png").exists())
    if not real:
        raise SystemExit(f"no real frames under {a.real!r} (expected <name>/rgb.png and depth.png)")
    tiles = []
    for i in range(a.scenes):
        s = generate_scene(a.seed, i, cfg)
        tiles.append(tile(s.frame.rgb, s.frame.depth_raw, f"{cfg.version} {a.seed}/{i} {s.attrs['scene_type']}",
                          a.thumb))
    for p in real:
        rgb = np.asarray(Image.open(p / "rgb.png").convert("RGB"))
        d = np.asarray(Image.open(p / "depth.png")).astype(np.float32) / 1000.0
        tiles.append(tile(rgb, d, f"real: {p.name}", a.thumb))
    tw, th = tiles[0].size
    rows = -(-len(tiles) // a.cols)
    sheet = Image.new("RGB", (a.cols * (tw + 4), rows * (th + 4)), "white")
    for k, t in enumerate(tiles):
        t = t.resize((tw, th)) if t.size != (tw, th) else t
        sheet.paste(t, ((k % a.cols) * (tw + 4), (k // a.cols) * (th + 4)))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    if a.colors:
        sheet = sheet.quantize(colors=a.colors, method=Image.Quantize.MEDIANCUT)
    sheet.save(a.out, optimize=True)
    print(f"wrote {a.out} ({sheet.size[0]}x{sheet.size[1]}, {len(tiles)} tiles)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
