"""A procedural CAD-like object library for SynthRooms.

Furniture is assembled from closed parts (boxes, extruded convex polygons,
lofts) with parametric variation; small objects are extruded polygons, like
the Guo & Hoiem annotations the paper transfers (Sketchup exemplars for
furniture, extruded polygons for everything else). Every call draws a new
instance from ``rng``: no two scenes share a mesh.

Object frame: x width, y up, z depth with the object's front facing +z,
origin at the centre of the footprint on its bottom (y = 0), metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import mesh as M

__all__ = ["CATEGORIES", "CATEGORY_ID", "STRUCTURE", "FURNITURE", "SMALL", "WALL_MOUNTED",
           "TEX", "ObjectShape", "build_object"]

#: Fixed category id table of the ``categories`` map (index = id).
#: 0 unlabelled (openings / nothing), 1–3 layout structure, then objects.
CATEGORIES: list[str] = [
    "unlabelled", "floor", "ceiling", "wall",
    # furniture (built from parts)
    "bed", "sofa", "chair", "table", "desk", "cabinet", "dresser", "bookshelf",
    "night_stand", "tv", "monitor", "lamp", "counter", "toilet", "sink", "bathtub",
    "refrigerator", "whiteboard", "picture", "curtain", "rug",
    # small objects (extruded polygons)
    "box", "books", "pillow", "bottle", "cup", "bag", "clothes",
]
CATEGORY_ID: dict[str, int] = {c: i for i, c in enumerate(CATEGORIES)}
STRUCTURE = ("floor", "ceiling", "wall")
FURNITURE = ("bed", "sofa", "chair", "table", "desk", "cabinet", "dresser", "bookshelf",
             "night_stand", "tv", "monitor", "lamp", "counter", "toilet", "sink", "bathtub",
             "refrigerator", "whiteboard", "picture", "curtain", "rug")
SMALL = ("box", "books", "pillow", "bottle", "cup", "bag", "clothes")
WALL_MOUNTED = ("whiteboard", "picture")

#: Texture kinds used by the RGB shader.
TEX = {"plain": 0, "wood": 1, "fabric": 2, "metal": 3, "screen": 4, "paper": 5, "glossy": 6}

_WOOD = np.array([(150, 111, 72), (120, 85, 55), (185, 150, 105), (95, 62, 40), (205, 175, 130),
                  (62, 42, 30), (170, 120, 80)], float) / 255
_NEUTRAL = np.array([(232, 230, 222), (205, 203, 198), (165, 165, 162), (110, 110, 112),
                     (60, 60, 63), (30, 30, 33), (215, 205, 185)], float) / 255
_FABRIC = np.array([(120, 130, 150), (150, 62, 55), (82, 100, 72), (192, 182, 160), (72, 72, 92),
                    (200, 170, 120), (112, 82, 120), (62, 62, 64), (172, 160, 150), (40, 60, 110),
                    (215, 215, 210), (130, 95, 70)], float) / 255
_VIVID = np.array([(200, 40, 40), (40, 90, 180), (230, 190, 40), (40, 140, 80), (240, 240, 235),
                   (30, 30, 30), (220, 120, 40), (130, 60, 150), (90, 170, 200), (180, 170, 150)],
                  float) / 255
_METAL = np.array([(175, 177, 180), (95, 97, 100), (40, 40, 42), (200, 190, 160)], float) / 255


@dataclass(eq=False)
class ObjectShape:
    """One procedurally drawn object instance (object frame).

    Attributes
    ----------
    category : str
    vertices : (N, 3) float64, metres, object frame
    faces : (M, 3) int64
    face_part : (M,) int32, part index of each face
    part_boxes : (P, 2, 3) float64, axis-aligned (min, max) box of each part
    part_material : (P,) int32, palette index of each part
    palette : (K, 3) float64, albedo in [0, 1]
    palette_tex : (K,) int32, texture kind (``TEX``)
    supports : (S, 6) float64, horizontal support rectangles
        ``(x0, x1, z0, z1, y, clearance)`` other objects may stand on.
    part_category : tuple of str (one per part), optional: parts NYU's annotators
        label as another object (a kitchen counter's base cabinets are "cabinet",
        its top "counter"); None = every part is ``category``. See
        :meth:`labelled_pieces`.
    """

    category: str
    vertices: np.ndarray
    faces: np.ndarray
    face_part: np.ndarray
    part_boxes: np.ndarray
    part_material: np.ndarray
    palette: np.ndarray
    palette_tex: np.ndarray
    supports: np.ndarray = field(default_factory=lambda: np.empty((0, 6)))
    part_category: tuple[str, ...] | None = None

    def labelled_pieces(self) -> list["ObjectShape"]:
        """The shape as the objects an annotator labels: one shape per part category.

        The piece of the shape's own category comes first and keeps the support
        rectangles; every piece keeps the palette, so part materials stay valid.
        A shape without ``part_category`` is its own single piece.
        """
        if self.part_category is None:
            return [self]
        order = [self.category] + sorted(set(self.part_category) - {self.category})
        pieces = []
        for cat in order:
            parts = self.parts_of(cat)
            if not len(parts):
                continue
            fsel = np.isin(self.face_part, parts)
            used, inv = np.unique(self.faces[fsel], return_inverse=True)
            remap = np.full(len(self.part_boxes), -1, np.int32)
            remap[parts] = np.arange(len(parts), dtype=np.int32)
            pieces.append(ObjectShape(
                category=str(cat), vertices=self.vertices[used], faces=inv.reshape(-1, 3).astype(np.int64),
                face_part=remap[self.face_part[fsel]], part_boxes=self.part_boxes[parts],
                part_material=self.part_material[parts], palette=self.palette, palette_tex=self.palette_tex,
                supports=self.supports if cat == self.category else np.empty((0, 6))))
        return pieces

    def parts_of(self, category: str) -> np.ndarray:
        """Indices of the parts labelled ``category`` (every part is the shape's own without
        ``part_category``)."""
        if self.part_category is None:
            return np.arange(len(self.part_boxes)) if category == self.category else np.empty(0, np.int64)
        return np.flatnonzero(np.asarray(self.part_category) == category)

    @property
    def lo(self) -> np.ndarray:
        return self.vertices.min(0)

    @property
    def hi(self) -> np.ndarray:
        return self.vertices.max(0)

    @property
    def size(self) -> np.ndarray:
        """(3,) extent (width, height, depth) in metres."""
        return self.hi - self.lo


class _Builder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.meshes: list[M.Mesh] = []
        self.pmat: list[int] = []
        self.palette: list[np.ndarray] = []
        self.ptex: list[int] = []
        self.supports: list[tuple] = []
        self.pcat: list[str | None] = []
        self.part_cat: str | None = None  # the category parts added now are labelled with (None: the shape's)

    # materials ---------------------------------------------------------------
    def mat(self, table: np.ndarray | tuple, tex: str = "plain", jitter: float = 0.06) -> int:
        rgb = np.asarray(table, float)
        if rgb.ndim == 2:
            rgb = rgb[self.rng.integers(len(rgb))]
        rgb = np.clip(rgb * (1 + self.rng.normal(0, jitter, 3)), 0.02, 1.0)
        self.palette.append(rgb)
        self.ptex.append(TEX[tex])
        return len(self.palette) - 1

    # parts -------------------------------------------------------------------
    def add(self, mesh: M.Mesh, mat: int) -> None:
        self.meshes.append(mesh)
        self.pmat.append(mat)
        self.pcat.append(self.part_cat)

    def box(self, x0, x1, y0, y1, z0, z1, mat: int) -> None:
        self.add(M.box((min(x0, x1), min(y0, y1), min(z0, z1)), (max(x0, x1), max(y0, y1), max(z0, z1))), mat)

    def support(self, x0, x1, z0, z1, y, clear) -> None:
        if x1 - x0 > 0.06 and z1 - z0 > 0.06 and clear > 0.04:
            self.supports.append((x0, x1, z0, z1, y, clear))

    def u(self, a: float, b: float) -> float:
        return float(self.rng.uniform(a, b))

    def finish(self, category: str) -> ObjectShape:
        verts, faces, fpart, boxes = [], [], [], []
        off = 0
        for k, (v, f) in enumerate(self.meshes):
            verts.append(v)
            faces.append(f + off)
            fpart.append(np.full(len(f), k, np.int32))
            boxes.append(np.stack([v.min(0), v.max(0)]))
            off += len(v)
        return ObjectShape(category=category, vertices=np.vstack(verts), faces=np.vstack(faces),
                           face_part=np.concatenate(fpart), part_boxes=np.array(boxes),
                           part_material=np.array(self.pmat, np.int32),
                           palette=np.array(self.palette), palette_tex=np.array(self.ptex, np.int32),
                           supports=np.array(self.supports, float).reshape(-1, 6),
                           part_category=(tuple(c or category for c in self.pcat)
                                          if any(c is not None for c in self.pcat) else None))


# -- furniture ------------------------------------------------------------------

def _legs(b: _Builder, w, d, h, t, mat, inset=0.02, round_=False) -> None:
    for sx in (-1, 1):
        for sz in (-1, 1):
            cx, cz = sx * (w / 2 - inset - t / 2), sz * (d / 2 - inset - t / 2)
            if round_:
                b.add(M.cylinder(t / 2, 0, h, cx, cz, n=8), mat)
            else:
                b.box(cx - t / 2, cx + t / 2, 0, h, cz - t / 2, cz + t / 2, mat)


def _bed(b: _Builder) -> None:
    w = b.rng.choice([b.u(0.9, 1.05), b.u(1.35, 1.45), b.u(1.5, 1.95)])
    d = b.u(1.95, 2.15)
    wood = b.mat(_WOOD, "wood")
    frame_top = b.u(0.22, 0.38)
    legs = b.rng.random() < 0.4
    y0 = b.u(0.08, 0.16) if legs else 0.0
    if legs:
        _legs(b, w, d, y0 + 0.01, 0.06, wood)
    b.box(-w / 2, w / 2, y0, frame_top, -d / 2, d / 2, wood)
    hb_t = b.u(0.04, 0.1)
    hb_h = b.u(0.75, 1.3)
    b.box(-w / 2, w / 2, 0, hb_h, -d / 2, -d / 2 + hb_t, b.mat(_WOOD if b.rng.random() < 0.6 else _FABRIC, "wood"))
    if b.rng.random() < 0.35:
        b.box(-w / 2, w / 2, 0, frame_top + b.u(0.1, 0.35), d / 2 - hb_t, d / 2, wood)
        dz = hb_t
    else:
        dz = 0.0
    mt = frame_top + b.u(0.16, 0.28)
    b.box(-w / 2 + 0.02, w / 2 - 0.02, frame_top, mt, -d / 2 + hb_t, d / 2 - 0.02 - dz, b.mat(_NEUTRAL[:3], "fabric"))
    top = mt
    if b.rng.random() < 0.75:
        top = mt + b.u(0.03, 0.07)
        b.box(-w / 2 - 0.02, w / 2 + 0.02, mt - b.u(0.1, 0.25), top, -d / 2 + b.u(0.35, 0.6),
              d / 2 + (0.02 if dz == 0 else -dz), b.mat(_FABRIC, "fabric", 0.1))
    b.support(-w / 2 + 0.06, w / 2 - 0.06, -d / 2 + hb_t + 0.03, d / 2 - 0.15, top, 1.0)


def _sofa(b: _Builder) -> None:
    w, d = b.u(1.4, 2.4), b.u(0.8, 1.0)
    fab = b.mat(_FABRIC, "fabric")
    leg_h = b.u(0.0, 0.14)
    seat = b.u(0.4, 0.48)
    back_h, back_t = b.u(0.72, 0.95), b.u(0.15, 0.25)
    arm_h, arm_w = b.u(0.5, 0.68), b.u(0.08, 0.25)
    if leg_h > 0.03:
        _legs(b, w, d, leg_h + 0.01, 0.05, b.mat(_WOOD, "wood"), inset=0.04)
    b.box(-w / 2, w / 2, leg_h, seat - 0.12, -d / 2, d / 2, fab)
    b.box(-w / 2, w / 2, leg_h, back_h, -d / 2, -d / 2 + back_t, fab)
    for s in (-1, 1):
        b.box(s * w / 2, s * (w / 2 - arm_w), leg_h, arm_h, -d / 2, d / 2, fab)
    n = int(b.rng.integers(1, 4))
    xs = np.linspace(-w / 2 + arm_w, w / 2 - arm_w, n + 1)
    cush = b.mat(b.palette[fab], "fabric", 0.04)
    for a, c in zip(xs[:-1], xs[1:]):
        b.box(a + 0.005, c - 0.005, seat - 0.12, seat, -d / 2 + back_t, d / 2 - 0.01, cush)
        if b.rng.random() < 0.7:
            b.box(a + 0.01, c - 0.01, seat, back_h - b.u(0.02, 0.1), -d / 2 + back_t,
                  -d / 2 + back_t + b.u(0.08, 0.16), cush)
    b.support(-w / 2 + arm_w + 0.02, w / 2 - arm_w - 0.02, -d / 2 + back_t + 0.17, d / 2 - 0.05, seat, 0.4)


def _chair(b: _Builder) -> None:
    kind = b.rng.choice(["wood", "office", "arm", "stack"], p=[0.45, 0.3, 0.1, 0.15])
    if kind == "arm":
        w, d = b.u(0.7, 0.95), b.u(0.7, 0.9)
        fab = b.mat(_FABRIC, "fabric")
        seat = b.u(0.38, 0.46)
        b.box(-w / 2, w / 2, 0.05, seat, -d / 2, d / 2, fab)
        b.box(-w / 2, w / 2, 0.05, b.u(0.75, 1.0), -d / 2, -d / 2 + b.u(0.12, 0.2), fab)
        aw = b.u(0.08, 0.18)
        for s in (-1, 1):
            b.box(s * w / 2, s * (w / 2 - aw), 0.05, b.u(0.55, 0.65), -d / 2, d / 2, fab)
        _legs(b, w, d, 0.06, 0.04, b.mat(_WOOD, "wood"), inset=0.03)
        return
    w, d = b.u(0.42, 0.56), b.u(0.44, 0.56)
    seat = b.u(0.43, 0.49)
    if kind == "office":
        met = b.mat(_METAL[1:3], "metal")
        fab = b.mat(_FABRIC, "fabric")
        r = b.u(0.28, 0.34)
        for k in range(5):
            a = 2 * np.pi * k / 5 + b.u(0, 0.3)
            R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
            b.add(M.transform(M.box((0, 0.02, -0.02), (r, 0.07, 0.02)), R), met)
        b.add(M.cylinder(0.03, 0.05, seat - 0.06, n=8), met)
        b.add(M.prism(M.rounded_rect(w, d, 0.08), seat - 0.08, seat), fab)
        bh = b.u(0.35, 0.55)
        back = M.prism(M.rounded_rect(w * b.u(0.8, 1.0), 0.06, 0.1), 0, bh)
        # back panel stands on the rear edge, rotated into the x–y plane
        b.add(M.transform(back, np.eye(3), (0, seat + 0.06, -d / 2 + 0.03)), fab)
        b.box(-0.02, 0.02, seat - 0.02, seat + 0.08, -d / 2, -d / 2 + 0.04, met)
        if b.rng.random() < 0.5:
            for s in (-1, 1):
                b.box(s * (w / 2 - 0.05), s * (w / 2 + 0.0), seat, seat + 0.22, -0.12, -0.1, met)
                b.box(s * (w / 2 - 0.06), s * (w / 2 + 0.01), seat + 0.2, seat + 0.24, -0.18, 0.12, met)
        return
    m = b.mat(_WOOD if kind == "wood" else _METAL, "wood" if kind == "wood" else "metal")
    seat_m = m if b.rng.random() < 0.6 else b.mat(_FABRIC if kind == "wood" else _VIVID, "fabric")
    lt = b.u(0.025, 0.045)
    _legs(b, w, d, seat - 0.03, lt, m, inset=0.01, round_=kind == "stack")
    b.box(-w / 2, w / 2, seat - 0.04, seat, -d / 2, d / 2, seat_m)
    bh = b.u(0.35, 0.5)
    if b.rng.random() < 0.5:
        b.box(-w / 2, w / 2, seat, seat + bh, -d / 2, -d / 2 + 0.03, seat_m)
    else:
        for s in (-1, 1):
            b.box(s * (w / 2 - lt), s * w / 2, seat, seat + bh, -d / 2, -d / 2 + lt, m)
        for y in sorted(b.rng.uniform(0.15, 0.95, int(b.rng.integers(1, 4))) * bh)[::-1][:3]:
            b.box(-w / 2 + lt, w / 2 - lt, seat + y - 0.04, seat + y + 0.03, -d / 2, -d / 2 + 0.025, m)
        b.box(-w / 2, w / 2, seat + bh - 0.07, seat + bh, -d / 2, -d / 2 + 0.03, m)


def _table(b: _Builder, coffee: bool | None = None) -> None:
    coffee = b.rng.random() < 0.3 if coffee is None else coffee
    h = b.u(0.36, 0.5) if coffee else b.u(0.71, 0.78)
    wood = b.mat(_WOOD if b.rng.random() < 0.7 else _NEUTRAL, "wood")
    t = b.u(0.02, 0.05)
    if not coffee and b.rng.random() < 0.25:
        r = b.u(0.4, 0.6)
        b.add(M.cylinder(r, h - t, h, n=16), wood)
        b.add(M.cylinder(b.u(0.03, 0.06), 0, h - t, n=8), wood)
        b.add(M.cylinder(b.u(0.2, 0.3), 0, 0.03, n=12), wood)
        b.support(-0.7 * r, 0.7 * r, -0.7 * r, 0.7 * r, h, 1.0)
        return
    w = b.u(0.7, 1.3) if coffee else b.u(0.8, 1.8)
    d = b.u(0.45, 0.7) if coffee else b.u(0.65, 1.0)
    b.box(-w / 2, w / 2, h - t, h, -d / 2, d / 2, wood)
    legm = wood if b.rng.random() < 0.7 else b.mat(_METAL, "metal")
    _legs(b, w, d, h - t, b.u(0.035, 0.07), legm, inset=b.u(0.02, 0.08))
    if coffee and b.rng.random() < 0.5:
        b.box(-w / 2 + 0.05, w / 2 - 0.05, 0.08, 0.1, -d / 2 + 0.05, d / 2 - 0.05, wood)
    b.support(-w / 2 + 0.04, w / 2 - 0.04, -d / 2 + 0.04, d / 2 - 0.04, h, 1.0)


def _desk(b: _Builder) -> None:
    w, d, h = b.u(1.0, 1.7), b.u(0.55, 0.8), b.u(0.72, 0.77)
    m = b.mat(_WOOD if b.rng.random() < 0.5 else _NEUTRAL, "wood")
    t = b.u(0.025, 0.04)
    b.box(-w / 2, w / 2, h - t, h, -d / 2, d / 2, m)
    side = b.rng.choice([-1, 1])
    pw = b.u(0.35, 0.45) if b.rng.random() < 0.6 else 0.0
    if pw:
        b.box(side * w / 2, side * (w / 2 - pw), 0, h - t, -d / 2, d / 2 - 0.01, m)
        fr = b.mat(b.palette[m], "wood", 0.05)
        hm = b.mat(_METAL, "metal")
        n = int(b.rng.integers(2, 4))
        ys = np.linspace(0.05, h - t - 0.02, n + 1)
        for y0, y1 in zip(ys[:-1], ys[1:]):
            b.box(side * (w / 2 - 0.01), side * (w / 2 - pw + 0.01), y0 + 0.01, y1 - 0.01, d / 2 - 0.01, d / 2 + 0.005, fr)
            b.box(side * (w / 2 - pw / 2) - 0.05, side * (w / 2 - pw / 2) + 0.05, (y0 + y1) / 2 - 0.01,
                  (y0 + y1) / 2 + 0.01, d / 2 + 0.005, d / 2 + 0.025, hm)
    else:
        b.box(side * w / 2, side * (w / 2 - 0.03), 0, h - t, -d / 2, d / 2, m)
    b.box(-side * w / 2, -side * (w / 2 - 0.03), 0, h - t, -d / 2, d / 2, m)
    b.box(-w / 2 + 0.03, w / 2 - 0.03, h * 0.35, h - t, -d / 2 + 0.02, -d / 2 + 0.04, m)
    b.support(-w / 2 + 0.03, w / 2 - 0.03, -d / 2 + 0.03, d / 2 - 0.03, h, 1.0)


def _fronts(b: _Builder, w, y0, y1, zf, cols: int, rows: int, mat: int, handle: int, knob=False) -> None:
    xs = np.linspace(-w / 2, w / 2, cols + 1)
    ys = np.linspace(y0, y1, rows + 1)
    for a, c in zip(xs[:-1], xs[1:]):
        for p, q in zip(ys[:-1], ys[1:]):
            b.box(a + 0.006, c - 0.006, p + 0.006, q - 0.006, zf, zf + 0.018, mat)
            if knob:
                b.box((a + c) / 2 - 0.06, (a + c) / 2 + 0.06, q - 0.05, q - 0.03, zf + 0.018, zf + 0.035, handle)
            else:
                hx = c - 0.05 if (a + c) / 2 < 0 else a + 0.03
                b.box(hx, hx + 0.02, (p + q) / 2 - 0.07, (p + q) / 2 + 0.07, zf + 0.018, zf + 0.038, handle)


def _cabinet(b: _Builder, wall: bool = False, tall: bool = False, depth: float | None = None,
             height: float | None = None) -> None:
    if wall:
        w, h, d = b.u(0.5, 1.6), b.u(0.5, 0.9), b.u(0.3, 0.38)
    elif tall:  # a wardrobe, pantry or tall storage cabinet: closed doors, taller than the camera
        w, d, h = b.u(0.5, 2.0), b.u(0.45, 0.65), b.u(1.75, 2.3)
        if depth is not None:  # as deep as the piece beside it in a run
            d = float(np.clip(depth, 0.35, 0.8))
        if height is not None:  # fitted: up to the ceiling
            h = float(np.clip(height, 1.5, 3.2))
    else:
        w, d = b.u(0.4, 1.3), b.u(0.35, 0.62)
        h = b.rng.choice([b.u(0.55, 0.95), b.u(1.6, 2.2)], p=[0.5, 0.5])
    m = b.mat(_WOOD if b.rng.random() < 0.55 else _NEUTRAL, "wood")
    hm = b.mat(_METAL, "metal")
    plinth = 0.0 if wall else b.u(0.0, 0.1)
    if plinth > 0.02:
        b.box(-w / 2 + 0.03, w / 2 - 0.03, 0, plinth + 0.01, -d / 2, d / 2 - 0.04, m)
    b.box(-w / 2, w / 2, plinth, h, -d / 2, d / 2 - 0.018, m)
    cols = max(1, int(round(w / b.u(0.35, 0.6))))
    rows = 1 if h < 1.0 else int(b.rng.integers(1, 3))
    _fronts(b, w, plinth, h, d / 2 - 0.018, cols, rows, b.mat(b.palette[m], "wood", 0.04), hm)
    if h < 1.5 and not wall:
        b.support(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.04, h, 1.0)


def _dresser(b: _Builder) -> None:
    w, d, h = b.u(0.75, 1.6), b.u(0.4, 0.55), b.u(0.72, 1.25)
    m = b.mat(_WOOD if b.rng.random() < 0.7 else _NEUTRAL, "wood")
    legs = b.u(0.04, 0.12)
    _legs(b, w, d, legs + 0.01, 0.05, m, inset=0.02)
    b.box(-w / 2, w / 2, legs, h - 0.025, -d / 2, d / 2 - 0.018, m)
    b.box(-w / 2 - 0.01, w / 2 + 0.01, h - 0.025, h, -d / 2, d / 2 + 0.01, m)
    rows = max(2, int(round((h - legs) / b.u(0.18, 0.28))))
    cols = 1 if w < 1.0 else int(b.rng.integers(1, 3))
    _fronts(b, w, legs, h - 0.025, d / 2 - 0.018, cols, rows, b.mat(b.palette[m], "wood", 0.05),
            b.mat(_METAL, "metal"), knob=True)
    b.support(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.02, h, 1.0)


def _bookshelf(b: _Builder, height: float | None = None) -> None:
    w, d, h = b.u(0.6, 1.25), b.u(0.25, 0.42), b.u(0.8, 2.1)
    if height is not None:  # a wall-hung shelf unit
        h, d = height, b.u(0.2, 0.32)
    m = b.mat(_WOOD if b.rng.random() < 0.65 else _NEUTRAL, "wood")
    t = b.u(0.018, 0.03)
    b.box(-w / 2, -w / 2 + t, 0, h, -d / 2, d / 2, m)
    b.box(w / 2 - t, w / 2, 0, h, -d / 2, d / 2, m)
    b.box(-w / 2 + t, w / 2 - t, h - t, h, -d / 2, d / 2, m)
    base = b.u(0.04, 0.1)
    b.box(-w / 2 + t, w / 2 - t, 0, base, -d / 2, d / 2, m)
    bt = 0.008
    b.box(-w / 2 + t, w / 2 - t, base, h - t, -d / 2, -d / 2 + bt, m)
    n = max(1, int(round((h - base) / b.u(0.28, 0.4))))
    ys = np.linspace(base, h - t, n + 1)
    for k, (y0, y1) in enumerate(zip(ys[:-1], ys[1:])):
        if k > 0:
            b.box(-w / 2 + t, w / 2 - t, y0 - t, y0, -d / 2 + bt, d / 2 - 0.01, m)
        b.support(-w / 2 + t + 0.005, w / 2 - t - 0.005, -d / 2 + bt + 0.005, d / 2 - 0.015, y0,
                  y1 - y0 - t - 0.01)
    b.support(-w / 2 + 0.01, w / 2 - 0.01, -d / 2 + 0.01, d / 2 - 0.01, h, 1.0)


def _night_stand(b: _Builder) -> None:
    w, d, h = b.u(0.38, 0.56), b.u(0.33, 0.46), b.u(0.45, 0.66)
    m = b.mat(_WOOD if b.rng.random() < 0.7 else _NEUTRAL, "wood")
    legs = b.u(0.0, 0.15)
    if legs > 0.03:
        _legs(b, w, d, legs + 0.01, 0.035, m, inset=0.01)
    b.box(-w / 2, w / 2, legs, h - 0.02, -d / 2, d / 2 - 0.016, m)
    b.box(-w / 2 - 0.005, w / 2 + 0.005, h - 0.02, h, -d / 2, d / 2 + 0.005, m)
    _fronts(b, w, legs, h - 0.02, d / 2 - 0.016, 1, int(b.rng.integers(1, 3)),
            b.mat(b.palette[m], "wood", 0.05), b.mat(_METAL, "metal"), knob=True)
    b.support(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.02, h, 1.0)


def _screen(b: _Builder, w: float, stand: bool) -> None:
    h = w * b.u(0.55, 0.65)
    t = b.u(0.03, 0.07)
    body = b.mat(_METAL[1:3], "glossy")
    y0 = 0.0
    if stand:
        fw = b.u(0.2, 0.45) * w
        b.box(-fw / 2, fw / 2, 0, 0.02, -0.1 * w - 0.05, 0.1 * w + 0.02, body)
        neck = b.u(0.06, 0.15) * (1 + w)
        b.box(-0.03, 0.03, 0.02, neck + 0.05, -0.03 - t, -t / 2 + 0.01, body)
        y0 = neck
    b.box(-w / 2, w / 2, y0, y0 + h, -t / 2, t / 2, body)
    b.box(-w / 2 + 0.015, w / 2 - 0.015, y0 + 0.015, y0 + h - 0.015, t / 2, t / 2 + 0.004,
          b.mat((0.05, 0.05, 0.06), "screen", 0.2))


def _tv(b: _Builder) -> None:
    _screen(b, b.u(0.6, 1.35), stand=True)


def _monitor(b: _Builder) -> None:
    _screen(b, b.u(0.42, 0.68), stand=True)


def _lamp(b: _Builder, floor: bool | None = None) -> None:
    floor = b.rng.random() < 0.35 if floor is None else floor
    h = b.u(1.35, 1.75) if floor else b.u(0.32, 0.62)
    base = b.mat(_METAL if b.rng.random() < 0.5 else _NEUTRAL, "metal")
    rb = b.u(0.12, 0.18) if floor else b.u(0.06, 0.11)
    b.add(M.cylinder(rb, 0, 0.03, n=12), base)
    sh = b.u(0.18, 0.3) if floor else h * b.u(0.35, 0.5)
    b.add(M.cylinder(b.u(0.01, 0.02) if floor else b.u(0.015, 0.05), 0.03, h - sh * 0.7, n=8), base)
    r1 = b.u(0.12, 0.22) if floor else b.u(0.1, 0.18)
    b.add(M.frustum(r1, r1 * b.u(0.55, 0.9), h - sh, h, n=14), b.mat(_NEUTRAL[[0, 1, 6]], "fabric"))


def _counter(b: _Builder) -> None:
    w, d, h = b.u(1.2, 3.4), b.u(0.58, 0.66), b.u(0.86, 0.93)
    m = b.mat(_WOOD if b.rng.random() < 0.5 else _NEUTRAL, "wood")
    kick = b.u(0.08, 0.12)
    # NYU labels the base cabinets "cabinet" and the worktop "counter"
    b.part_cat = "cabinet"
    b.box(-w / 2, w / 2, 0, kick + 0.01, -d / 2, d / 2 - 0.07, b.mat(_NEUTRAL[3:6], "plain"))
    b.box(-w / 2, w / 2, kick, h - 0.035, -d / 2, d / 2 - 0.03, m)
    top = b.mat(_NEUTRAL if b.rng.random() < 0.6 else _WOOD, "glossy")
    b.part_cat = None
    b.box(-w / 2, w / 2, h - 0.035, h, -d / 2, d / 2 + 0.01, top)
    cols = max(1, int(round(w / b.u(0.4, 0.6))))
    b.part_cat = "cabinet"
    _fronts(b, w, kick, h - 0.035, d / 2 - 0.03, cols, 1, b.mat(b.palette[m], "wood", 0.03),
            b.mat(_METAL, "metal"))
    b.part_cat = None
    b.support(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.02, h, 1.0)


def _toilet(b: _Builder) -> None:
    w, d = b.u(0.36, 0.42), b.u(0.64, 0.74)
    p = b.mat((0.94, 0.94, 0.93), "glossy", 0.02)
    bh = b.u(0.36, 0.42)
    b.add(M.prism(M.ellipse(w * 0.3, d * 0.3, 12, 0, 0.05), 0, bh - 0.05), p)
    b.add(M.prism(M.ellipse(w / 2, d * 0.36, 14, 0, d * 0.12), bh - 0.1, bh), p)
    b.add(M.prism(M.ellipse(w / 2, d * 0.36, 14, 0, d * 0.12), bh, bh + 0.03), b.mat((0.95, 0.95, 0.94), "glossy", 0.02))
    tw, td = w * b.u(1.0, 1.3), b.u(0.16, 0.22)
    th = b.u(0.7, 0.8)
    b.box(-tw / 2, tw / 2, bh - 0.05, th, -d / 2, -d / 2 + td, p)
    b.box(-tw / 2 - 0.01, tw / 2 + 0.01, th, th + 0.03, -d / 2, -d / 2 + td + 0.01, p)
    b.support(-tw / 2 + 0.01, tw / 2 - 0.01, -d / 2 + 0.01, -d / 2 + td, th + 0.03, 0.5)


def _sink(b: _Builder, kind: str | None = None) -> None:
    kind = kind or b.rng.choice(["pedestal", "vanity", "basin"], p=[0.35, 0.45, 0.2])
    p = b.mat((0.94, 0.94, 0.93), "glossy", 0.02)
    met = b.mat(_METAL[:1], "metal")
    if kind == "basin":  # kitchen basin standing on a counter
        w, d = b.u(0.45, 0.8), b.u(0.38, 0.48)
        b.box(-w / 2, w / 2, 0, b.u(0.03, 0.06), -d / 2, d / 2, b.mat(_METAL[:1], "metal"))
        fh = b.u(0.2, 0.35)
        b.add(M.cylinder(0.018, 0, fh, 0, -d / 2 + 0.04, n=8), met)
        b.box(-0.015, 0.015, fh - 0.03, fh, -d / 2 + 0.04, -d / 2 + b.u(0.16, 0.24), met)
        return
    w, d = b.u(0.45, 0.75), b.u(0.4, 0.52)
    h = b.u(0.8, 0.88)
    if kind == "pedestal":
        b.add(M.prism(M.rounded_rect(0.16, 0.14, 0.05), 0, h - 0.14), p)
        b.add(M.prism(M.rounded_rect(w, d, 0.08), h - 0.16, h), p)
    else:
        m = b.mat(_WOOD if b.rng.random() < 0.5 else _NEUTRAL, "wood")
        b.part_cat = "cabinet"  # a vanity: NYU labels the cabinet under the basin "cabinet"
        b.box(-w / 2, w / 2, 0, h - 0.04, -d / 2, d / 2 - 0.02, m)
        _fronts(b, w, 0.02, h - 0.04, d / 2 - 0.02, 1 if w < 0.6 else 2, 1,
                b.mat(b.palette[m], "wood", 0.04), b.mat(_METAL, "metal"))
        b.part_cat = None
        b.box(-w / 2 - 0.01, w / 2 + 0.01, h - 0.04, h, -d / 2, d / 2 + 0.01, p)
    b.add(M.cylinder(0.016, h, h + b.u(0.1, 0.2), 0, -d / 2 + 0.05, n=8), met)
    b.box(-0.012, 0.012, h + 0.08, h + 0.1, -d / 2 + 0.05, -d / 2 + 0.17, met)
    b.support(-w / 2 + 0.02, -0.1, -d / 2 + 0.01, -d / 2 + 0.1, h, 0.5)


def _bathtub(b: _Builder) -> None:
    w, d, h = b.u(1.45, 1.75), b.u(0.68, 0.8), b.u(0.5, 0.6)
    p = b.mat((0.94, 0.94, 0.93), "glossy", 0.02)
    t = b.u(0.06, 0.1)
    b.box(-w / 2, w / 2, 0, 0.08, -d / 2, d / 2, p)
    b.box(-w / 2, w / 2, 0.08, h, -d / 2, -d / 2 + t, p)
    b.box(-w / 2, w / 2, 0.08, h, d / 2 - t, d / 2, p)
    b.box(-w / 2, -w / 2 + t, 0.08, h, -d / 2 + t, d / 2 - t, p)
    b.box(w / 2 - t, w / 2, 0.08, h, -d / 2 + t, d / 2 - t, p)


def _refrigerator(b: _Builder) -> None:
    w, d, h = b.u(0.6, 0.9), b.u(0.62, 0.75), b.u(1.5, 1.9)
    m = b.mat(_NEUTRAL[[0, 1, 2, 4]] if b.rng.random() < 0.8 else _METAL[:1], "glossy", 0.02)
    b.box(-w / 2, w / 2, 0.02, h, -d / 2, d / 2 - 0.05, m)
    b.box(-w / 2 + 0.02, w / 2 - 0.02, 0, 0.03, -d / 2 + 0.02, d / 2 - 0.08, b.mat(_NEUTRAL[4:6]))
    split = h * b.u(0.6, 0.72)
    hm = b.mat(_METAL, "metal")
    b.box(-w / 2, w / 2, 0.02, split - 0.005, d / 2 - 0.05, d / 2, m)
    b.box(-w / 2, w / 2, split + 0.005, h, d / 2 - 0.05, d / 2, m)
    hx = w / 2 - 0.06
    b.box(hx, hx + 0.025, split - 0.35, split - 0.05, d / 2, d / 2 + 0.04, hm)
    b.box(hx, hx + 0.025, split + 0.05, split + 0.3, d / 2, d / 2 + 0.04, hm)
    b.support(-w / 2 + 0.02, w / 2 - 0.02, -d / 2 + 0.02, d / 2 - 0.07, h, 0.5)


def _whiteboard(b: _Builder) -> None:
    w, h = b.u(1.2, 2.6), b.u(0.9, 1.25)
    fr = b.mat(_METAL[:2], "metal")
    b.box(-w / 2, w / 2, 0, h, -0.02, 0.0, fr)
    b.box(-w / 2 + 0.02, w / 2 - 0.02, 0.02, h - 0.02, 0.0, 0.006, b.mat((0.95, 0.95, 0.96), "glossy", 0.01))
    b.box(-w / 2 + 0.1, w / 2 - 0.1, -0.01, 0.0, -0.02, 0.06, fr)


def _picture(b: _Builder) -> None:
    w, h = b.u(0.3, 1.2), b.u(0.25, 0.9)
    t = b.u(0.015, 0.045)
    b.box(-w / 2, w / 2, 0, h, -t, 0.0, b.mat(_WOOD if b.rng.random() < 0.6 else _NEUTRAL, "wood"))
    b.box(-w / 2 + 0.03, w / 2 - 0.03, 0.03, h - 0.03, 0.0, 0.003, b.mat(_VIVID, "paper", 0.3))


def _curtain(b: _Builder, width: float | None = None, height: float | None = None) -> None:
    """A gathered curtain: vertical folds (thin slats at alternating depths)."""
    w = b.u(0.4, 1.0) if width is None else width
    h = b.u(1.4, 2.4) if height is None else height
    m = b.mat(np.vstack([_FABRIC, _NEUTRAL[[0, 1, 6]]]), "fabric", 0.05)
    n = max(2, int(w / b.u(0.07, 0.12)))
    xs = np.linspace(-w / 2, w / 2, n + 1)
    for k, (a, c) in enumerate(zip(xs[:-1], xs[1:])):
        z0 = 0.0 if k % 2 == 0 else b.u(0.03, 0.06)
        b.box(a - 0.01, c + 0.01, 0, h, z0, z0 + 0.02, m)


def _rug(b: _Builder) -> None:
    w, d = b.u(0.6, 2.2), b.u(0.5, 1.6)
    b.box(-w / 2, w / 2, 0, b.u(0.006, 0.015), -d / 2, d / 2, b.mat(np.vstack([_FABRIC, _VIVID[[0, 1, 7]]]), "fabric", 0.1))


# -- small objects (extruded polygons) -------------------------------------------

def _box(b: _Builder) -> None:
    w, d, h = b.u(0.1, 0.55), b.u(0.1, 0.45), b.u(0.06, 0.45)
    cardboard = np.array([(196, 160, 115), (180, 140, 95), (205, 180, 140)]) / 255
    m = b.mat(np.vstack([cardboard, cardboard, _NEUTRAL[[0, 1, 4]], _VIVID[[0, 1, 3, 8]]]), "plain", 0.08)
    b.box(-w / 2, w / 2, 0, h, -d / 2, d / 2, m)
    if b.rng.random() < 0.4:
        b.box(-w / 2 - 0.005, w / 2 + 0.005, h, h + 0.015, -d / 2 - 0.005, d / 2 + 0.005, m)


def _books(b: _Builder) -> None:
    n = int(b.rng.integers(2, 14))
    d = b.u(0.13, 0.25)
    if b.rng.random() < 0.3:  # a lying stack
        y = 0.0
        for _ in range(min(n, 6)):
            t, w = b.u(0.015, 0.05), b.u(0.14, 0.3)
            dx, dz = b.u(-0.02, 0.02), b.u(-0.02, 0.02)
            b.box(-w / 2 + dx, w / 2 + dx, y, y + t, -d / 2 + dz, d / 2 + dz, b.mat(_VIVID, "plain", 0.2))
            y += t
        return
    x = 0.0
    ts = b.rng.uniform(0.012, 0.055, n)
    x = -ts.sum() / 2
    for t in ts:
        h = b.u(0.16, 0.3)
        b.box(x, x + t, 0, h, -d / 2, -d / 2 + b.u(0.8, 1.0) * d, b.mat(_VIVID, "plain", 0.2))
        x += t


def _pillow(b: _Builder) -> None:
    w, t, d = b.u(0.35, 0.7), b.u(0.08, 0.18), b.u(0.28, 0.5)
    a = np.linspace(0, 2 * np.pi, 14, endpoint=False)
    ring = np.column_stack([w / 2 * np.sign(np.cos(a)) * np.abs(np.cos(a)) ** 0.5,
                            t / 2 + t / 2 * np.sign(np.sin(a)) * np.abs(np.sin(a)) ** 0.8])
    ring = ring[np.argsort(np.arctan2(ring[:, 1] - t / 2, ring[:, 0]))]
    b0 = np.column_stack([ring, np.full(len(ring), -d / 2)])
    b1 = np.column_stack([ring, np.full(len(ring), d / 2)])
    b.add(M.loft(b0, b1), b.mat(np.vstack([_FABRIC, _NEUTRAL[:2]]), "fabric", 0.1))


def _bottle(b: _Builder) -> None:
    r, h = b.u(0.025, 0.05), b.u(0.16, 0.34)
    m = b.mat(np.vstack([_VIVID, [[0.2, 0.45, 0.2], [0.45, 0.3, 0.1]]]), "glossy", 0.1)
    b.add(M.cylinder(r, 0, h * 0.65, n=10), m)
    b.add(M.frustum(r, r * 0.4, h * 0.65, h * 0.8, n=10), m)
    b.add(M.cylinder(r * 0.4, h * 0.8, h, n=8), m)
    b.add(M.cylinder(r * 0.45, h * 0.95, h + 0.015, n=8), b.mat(_VIVID, "plain"))


def _cup(b: _Builder) -> None:
    r, h = b.u(0.03, 0.05), b.u(0.07, 0.12)
    m = b.mat(np.vstack([_VIVID, _NEUTRAL[:2]]), "glossy")
    b.add(M.frustum(r * 0.85, r, 0, h, n=12), m)
    b.box(r * 0.9, r + 0.025, h * 0.25, h * 0.75, -0.005, 0.005, m)


def _bag(b: _Builder) -> None:
    w, h, d = b.u(0.25, 0.5), b.u(0.2, 0.45), b.u(0.1, 0.25)
    m = b.mat(np.vstack([_FABRIC, _VIVID[[0, 1, 5, 6]]]), "fabric")
    prof = np.array([[-w / 2, 0], [w / 2, 0], [w * 0.42, h], [-w * 0.42, h]])
    b.add(M.loft(np.column_stack([prof, np.full(4, -d / 2)]), np.column_stack([prof, np.full(4, d / 2)])), m)
    if b.rng.random() < 0.6:
        b.box(-w * 0.25, w * 0.25, h, h + b.u(0.05, 0.15), -0.01, 0.01, m)


def _clothes(b: _Builder) -> None:
    from scipy.spatial import ConvexHull

    s = b.u(0.25, 0.6)
    pts = b.rng.normal(0, 1, (12, 2)) * [s / 2, s / 2.5]
    hull = pts[ConvexHull(pts).vertices]
    b.add(M.prism(hull - hull.mean(0), 0, b.u(0.03, 0.12)), b.mat(np.vstack([_FABRIC, _VIVID]), "fabric", 0.1))


_BUILDERS = {
    "bed": _bed, "sofa": _sofa, "chair": _chair, "table": _table, "desk": _desk,
    "cabinet": _cabinet, "dresser": _dresser, "bookshelf": _bookshelf, "night_stand": _night_stand,
    "tv": _tv, "monitor": _monitor, "lamp": _lamp, "counter": _counter, "toilet": _toilet,
    "sink": _sink, "bathtub": _bathtub, "refrigerator": _refrigerator, "whiteboard": _whiteboard,
    "picture": _picture, "curtain": _curtain, "rug": _rug, "box": _box, "books": _books, "pillow": _pillow, "bottle": _bottle,
    "cup": _cup, "bag": _bag, "clothes": _clothes,
}


def build_object(category: str, rng: np.random.Generator, **variant) -> ObjectShape:
    """Draw a new random instance of ``category``.

    Parameters
    ----------
    category : str
        One of :data:`FURNITURE` or :data:`SMALL`.
    rng : numpy.random.Generator
    **variant
        Builder-specific switches: ``coffee=`` (table), ``floor=`` (lamp),
        ``wall=`` / ``tall=`` (cabinet: wall-hung / wardrobe; ``depth=`` / ``height=`` a wardrobe's carcass depth / height), ``kind=`` (sink: pedestal|vanity|basin),
        ``width=``/``height=`` (curtain), ``height=`` (bookshelf: a wall-hung unit).

    Returns
    -------
    ObjectShape
        Object frame, bottom at y = 0, front facing +z.
    """
    if category not in _BUILDERS:
        raise ValueError(f"category must be one of {sorted(_BUILDERS)}, got {category!r}")
    b = _Builder(np.random.default_rng(rng))
    _BUILDERS[category](b, **variant)
    shape = b.finish(category)
    lo = shape.vertices.min(0)
    if abs(lo[1]) > 1e-9:  # bottom on y = 0
        dy = np.array([0.0, -lo[1], 0.0])
        shape.vertices = shape.vertices + dy
        shape.part_boxes = shape.part_boxes + dy
        if len(shape.supports):
            shape.supports[:, 4] += dy[1]
    return shape
