"""Calibration of SynthRooms presets that differ from the shipped one in a few knobs.

    python benchmarks/synth_presets.py [--seed 101] [--scenes 40] [--size 160x120] [--jobs 2]
        [--version synthrooms/7] [--difficulty nyu] 'tall=4.5' 'tall=1.5,fitted=0.3' 'tall=0'

Each argument is one variant: comma-separated ``knob=value`` overrides of the version's preset
(the knobs of ``scenelib.synth.generate.PRESETS``; an empty string is the shipped preset; a range
knob takes ``lo:hi``, e.g. ``'view_range=1.8:3.8,height=0.9:1.3'``). Every
variant generates the same scenes (seed, indices ``0 .. scenes-1``) in memory, nothing is stored,
and prints the calibration statistics of ``scene3d synth`` for all its scenes pooled, with the
occupied voxels by category (share of the occupied voxels and the ``bbox`` baseline's recall of
them). For deciding on a preset before it becomes a generator version: the stored datasets only
ever come from the presets a version ships.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def parse_variant(text: str, preset: dict) -> dict:
    """``"tall=1.5,view_range=1.8:3.8"`` -> overrides of ``preset`` (known knobs only; numbers,
    and ``lo:hi`` for the knobs the preset holds as ranges)."""
    out: dict = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in preset:
            raise SystemExit(f"variant {text!r}: expected knob=value with a knob of the preset "
                             f"({', '.join(sorted(preset))}), got {part!r}")
        ranged = isinstance(preset[key], (tuple, list))
        try:
            parts = tuple(float(v) for v in value.split(":"))
        except ValueError:
            parts = ()
        if ranged and len(parts) == len(preset[key]):
            out[key] = parts
        elif not ranged and len(parts) == 1:
            out[key] = parts[0]
        else:
            want = ":".join(["number"] * len(preset[key])) if ranged else "a number"
            raise SystemExit(f"variant {text!r}: {key} must be {want}, got {value!r}")
    return out


def _one(args: tuple) -> dict:
    seed, index, size, version, difficulty, overrides = args
    from scenelib.synth import generate as G
    from scenelib.synth.stats import evaluation_stats, image_stats

    G.PRESETS[version][difficulty].update(overrides)       # in this worker process only
    cfg = G.SynthConfig(width=size[0], height=size[1], version=version, difficulty=difficulty)
    s = G.generate_scene(seed, index, cfg)
    row = image_stats(s.gt, s.frame.depth)
    row.update(evaluation_stats(s.frame, s.gt))
    return row


def main(argv: list[str] | None = None) -> int:
    from scenelib.synth.generate import GENERATOR_VERSION, PRESETS
    from scenelib.synth.stats import summarize
    from service.synth import calibration_report, parse_size

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("variants", nargs="*", default=[""])
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--size", default="160x120")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--version", default=None, help="generator version (default: the current one)")
    ap.add_argument("--difficulty", default="nyu")
    a = ap.parse_args(argv)
    a.version = a.version or GENERATOR_VERSION
    if a.version not in PRESETS or a.difficulty not in PRESETS[a.version]:
        raise SystemExit(f"unknown version / difficulty {a.version!r} / {a.difficulty!r}")
    size = parse_size(a.size)
    for text in a.variants:
        over = parse_variant(text, PRESETS[a.version][a.difficulty])
        jobs = [(a.seed, i, size, a.version, a.difficulty, over) for i in range(a.scenes)]
        # a fresh pool per variant: the override lives in the worker processes
        with ProcessPoolExecutor(max(1, a.jobs), mp_context=mp.get_context("spawn")) as pool:
            rows = list(pool.map(_one, jobs))
        print(f"{a.version} {a.difficulty} {text or '(as shipped)'}, seed {a.seed}, scenes 0-{a.scenes - 1}, {a.size}")
        print(calibration_report("all", summarize(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
