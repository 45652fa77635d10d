"""Furnishing a SynthRooms room: placement with support and context.

Objects stand against walls (beds, cabinets, counters …), in context
(night stands beside beds, chairs at tables and desks, coffee tables in front
of sofas, wall cabinets above counters), hang on walls (pictures,
whiteboards), or rest on the support surfaces of other objects (small things
on tables, books on shelves, pillows on beds) and on the floor (clutter).

Interpenetration is excluded exactly at part level: every part of every
object has a world-frame axis-aligned box, and a new object is accepted only
if none of its part boxes overlaps another object's part boxes, the room's
obstacles (soffits, door clearances, the space around the camera) or the
outside of the room. Boxes may touch (a cup *on* a table).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .library import ObjectShape, build_object
from .room import Room

__all__ = ["Placed", "Furnisher", "FurnishStyle", "SCENE_TYPES", "furnish"]

#: Scene types and their frequencies (NYU v2 is dominated by bedrooms, kitchens, living rooms).
SCENE_TYPES = {"bedroom": 0.25, "living_room": 0.16, "kitchen": 0.16, "office": 0.13,
               "bathroom": 0.12, "dining_room": 0.1, "classroom": 0.08}

_TOL = 1e-4


def _rot_y(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _world_boxes(boxes: np.ndarray, yaw: float, pos: np.ndarray) -> np.ndarray:
    """(P, 2, 3) object-frame part boxes -> world axis-aligned boxes."""
    R = _rot_y(yaw)
    lo, hi = boxes[:, 0], boxes[:, 1]
    corners = np.stack([np.stack([np.where(b & 1, hi[:, 0], lo[:, 0]), np.where(b & 2, hi[:, 1], lo[:, 1]),
                                  np.where(b & 4, hi[:, 2], lo[:, 2])], -1) for b in range(8)], 1)
    w = corners @ R.T + pos
    return np.stack([w.min(1), w.max(1)], 1)


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether any box of (P, 2, 3) ``a`` overlaps (not just touches) any box of ``b``."""
    if len(a) == 0 or len(b) == 0:
        return False
    lo = np.maximum(a[:, None, 0], b[None, :, 0])
    hi = np.minimum(a[:, None, 1], b[None, :, 1])
    return bool(np.any(np.all(hi - lo > _TOL, axis=-1)))


@dataclass(frozen=True)
class FurnishStyle:
    """How densely things overlap in the camera's view (synthrooms/4; the defaults are synthrooms/3).

    Attributes
    ----------
    big_clearance : float, metres the photographer keeps from big free-standing furniture
    front : float, mean number (per unit of clutter) of pieces put in front of the
        furniture standing at the walls in view (boxes, bags, chairs, stools, baskets …)
    cover : float, mean number of extra small things on each support surface in view
        (books, boxes, clothes, bags on tables, counters, dressers and shelves)
    under : float, probability that a chair at a table or desk is pushed under it
    near : float, mean number (per unit of clutter) of pieces standing close in front of the
        camera (0.3-1.6 m), cut by the image border: a hand-held camera is close to furniture
    big : float, mean number (per unit of clutter) of big pieces standing free in the middle
        ground, turned any way (sofas and dressers seen from the back, shelving as a room
        divider, kitchen islands, beds from the side): they hide the furniture at the walls
    tall : float, mean number (per unit of clutter) of tall closed storage pieces (wardrobes,
        pantry and storage cabinets, refrigerators) against the walls facing the camera, in
        corners and in runs: their front is all the camera sees of them
    exact_supports : float, if > 0 a thing put on a turned support must lie within the support's
        own rectangle, not only within its world-axis bounding box (synthrooms/5)
    near_max : float, metres, the farthest a piece close in front of the camera stands (its
        centre, less a third of its diagonal; the nearest is 0.3 m)
    tall_first : float, if > 0 the tall closed storage is placed before the scene type's own
        furniture (which then fills the walls around it; in bathrooms after the fittings),
        clear of the windows (synthrooms/6)
    front_gap : float, metres, the largest gap between a piece put in front of wall furniture and
        that furniture (the smallest is 0)
    fitted : float, probability that a tall closed cabinet placed with ``tall_first`` reaches up
        to the ceiling (fitted wardrobes and kitchen units)
    tall_min_dist : float, metres, the least floor-plan distance between the camera and the
        footprint of a piece of tall closed storage (0: no limit): a photographer steps back
        from a wardrobe rather than fill the view with its doors (synthrooms/6)
    """

    big_clearance: float = 1.0
    front: float = 0.0
    cover: float = 0.0
    under: float = 0.0
    near: float = 0.0
    big: float = 0.0
    tall: float = 0.0
    exact_supports: float = 0.0
    near_max: float = 1.6
    tall_first: float = 0.0
    front_gap: float = 0.5
    fitted: float = 0.0
    tall_min_dist: float = 0.0

    @classmethod
    def from_preset(cls, preset: dict) -> "FurnishStyle":
        return cls(**{k: float(preset[k]) for k in ("big_clearance", "front", "cover", "under", "near", "big",
                                                    "tall", "exact_supports", "near_max", "tall_first", "front_gap", "fitted", "tall_min_dist")
                     if k in preset})


@dataclass(eq=False)
class Placed:
    """An object instance placed in the world frame (``p = R_y(yaw) p_obj + pos``)."""

    shape: ObjectShape
    yaw: float
    pos: np.ndarray
    boxes: np.ndarray                  # (P, 2, 3) world part boxes
    support: int = -1                  # index of the supporting object; -1 floor, -2 wall
    role: str = "floor"
    wall: int = -1                     # index of the wall it stands against, -1 none

    @property
    def category(self) -> str:
        return self.shape.category

    def transform(self) -> np.ndarray:
        """(4, 4) object-to-world."""
        T = np.eye(4)
        T[:3, :3] = _rot_y(self.yaw)
        T[:3, 3] = self.pos
        return T

    @property
    def lo(self) -> np.ndarray:
        return self.boxes[:, 0].min(0)

    @property
    def hi(self) -> np.ndarray:
        return self.boxes[:, 1].max(0)

    def world_supports(self) -> np.ndarray:
        """(S, 6) supports as world rectangles ``(x0, x1, z0, z1, y, clearance)``."""
        s = self.shape.supports
        if len(s) == 0:
            return np.empty((0, 6))
        boxes = np.stack([np.stack([s[:, 0], s[:, 4], s[:, 2]], -1),
                          np.stack([s[:, 1], s[:, 4], s[:, 3]], -1)], 1)
        w = _world_boxes(boxes, self.yaw, self.pos)
        return np.column_stack([w[:, 0, 0], w[:, 1, 0], w[:, 0, 2], w[:, 1, 2], w[:, 0, 1], s[:, 5]])


class Furnisher:
    """Places objects one by one into a room, keeping them apart.

    Parameters
    ----------
    room : Room
    rng : numpy.random.Generator
    visible : callable (N, 3) world points -> (N,) bool, optional
        Whether points are in the camera's view; placements are drawn to the
        visible part of the room with probability ``focus``.
    focus : float
    obstacles : (Q, 2, 3) world boxes no object may overlap (camera space …)
    floor_sampler : callable (rng, n) -> (m, 2) floor points (x, z) seen by the camera, optional
    camera_xz : (2,) camera position on the floor plan; big free-standing furniture keeps
        ``big_clearance`` (1 m) from it
    """

    def __init__(self, room: Room, rng: np.random.Generator, *, visible=None, focus: float = 0.75,
                 obstacles: np.ndarray | None = None, floor_sampler=None, camera_xz=None,
                 style: FurnishStyle = FurnishStyle()):
        self.room = room
        self.style = style
        self.floor_sampler = floor_sampler
        self.pending_pictures = 0
        self.camera_xz = None if camera_xz is None else np.asarray(camera_xz, float)
        self.big_clearance = style.big_clearance
        self.rng = rng
        self.visible = visible
        self.focus = focus
        self.objects: list[Placed] = []
        obs = [] if obstacles is None else list(np.asarray(obstacles).reshape(-1, 2, 3))
        H = room.height
        for s in room.soffits:
            w = room.walls[s.wall]
            a, b = w.point(0, s.bottom, -0.01), w.point(w.length, H + 0.01, s.depth)
            obs.append(np.stack([np.minimum(a, b), np.maximum(a, b)]))
        for w in room.walls:
            for o in w.openings:
                if o.kind == "door":
                    a, b = w.point(o.s0 - 0.1, 0, -0.01), w.point(o.s1 + 0.1, o.y1, 0.85)
                    obs.append(np.stack([np.minimum(a, b), np.maximum(a, b)]))
        self.obstacles = np.array(obs).reshape(-1, 2, 3)
        self._all = self.obstacles.copy()

    # -- checks -------------------------------------------------------------------
    def _fits_room(self, boxes: np.ndarray) -> bool:
        lo, hi = boxes[:, 0].min(0), boxes[:, 1].max(0)
        e = 1e-4  # objects may touch the walls: test points just inside the footprint
        gx = np.linspace(lo[0] + e, hi[0] - e, 5)
        gz = np.linspace(lo[2] + e, hi[2] - e, 5)
        X, Z = np.meshgrid(gx, gz)
        if not self.room.inside(X.ravel(), Z.ravel()).all() or lo[1] < -_TOL:
            return False
        return bool(np.all(hi[1] <= self.room.ceiling_at(X.ravel(), Z.ravel()) - 0.005))

    def try_add(self, shape: ObjectShape, yaw: float, pos: np.ndarray, *, support: int = -1,
                role: str = "floor", ignore_walls: bool = False) -> Placed | None:
        """Add the object if it fits; return it (or None)."""
        pos = np.asarray(pos, float)
        boxes = _world_boxes(shape.part_boxes, yaw, pos)
        if not self._fits_room(boxes) or _overlap(boxes, self._all):
            return None
        p = Placed(shape, float(yaw), pos, boxes, support, role)
        self.objects.append(p)
        self._all = np.concatenate([self._all, boxes])
        return p

    def remove_last(self) -> None:
        """Take the object added last out of the room again."""
        p = self.objects.pop()
        self._all = self._all[: len(self._all) - len(p.boxes)]

    def _pick_visible(self, pts: np.ndarray) -> np.ndarray:
        """Order candidate points: visible ones first with probability ``focus``."""
        order = self.rng.permutation(len(pts))
        if self.visible is not None and self.rng.random() < self.focus:
            order = order[self.visible(pts[order])]
        return order

    # -- strategies -------------------------------------------------------------------
    def against_wall(self, shape: ObjectShape, *, walls: list[int] | None = None, gap=(0.0, 0.04),
                     tries: int = 60, role: str = "wall", y: float = 0.0,
                     s_range: tuple[float, float] | None = None, corner: float = 0.3,
                     clear_openings: bool = False) -> Placed | None:
        """Back of the object against a wall, front facing into the room (snug into a corner
        with probability ``corner``; clear of the wall's windows and doors if ``clear_openings``)."""
        room = self.room
        if self.style.tall_first > 0 and role == "wall" and walls is None and s_range is None and _closed_tall(shape):
            p = self._join_run(shape)
            if p is not None:
                return p
        ks = list(range(len(room.walls))) if walls is None else list(walls)
        lengths = np.array([room.walls[k].length for k in ks])
        ks = [k for k, L in zip(ks, lengths) if L > shape.size[0] + 0.05]
        if not ks:
            return None
        L = np.array([room.walls[k].length for k in ks])
        cand = []
        for _ in range(tries):
            k = ks[int(self.rng.choice(len(ks), p=L / L.sum()))]
            w = room.walls[k]
            half = shape.size[0] / 2
            if s_range is None:
                s = self.rng.uniform(half + 0.01, w.length - half - 0.01)
                if self.rng.random() < corner:   # snug into a corner
                    s = half + 0.01 if self.rng.random() < 0.5 else w.length - half - 0.01
            else:
                s = self.rng.uniform(*s_range)
            off = -shape.lo[2] + self.rng.uniform(*gap)
            cand.append((k, s, off))
        pts = np.array([room.walls[k].point(s, y + min(0.5, shape.size[1] / 2), off) for k, s, off in cand])
        for i in self._pick_visible(pts):
            k, s, off = cand[i]
            w = room.walls[k]
            yaw = np.arctan2(w.normal[0], w.normal[1])
            pos = w.point(s, y, off)
            if (role == "on_wall" or clear_openings) and not self._clear_of_openings(w, s, shape, y):
                continue
            p = self.try_add(shape, yaw, pos, role=role, support=-2 if role == "on_wall" else -1)
            if p is not None and _closed_tall(shape) and _too_close(self, p):
                self.remove_last()
                continue
            if p is not None:
                p.wall = k
                return p
        return None

    def _join_run(self, shape: ObjectShape) -> Placed | None:
        """Beside a tall closed piece already at a wall (synthrooms/6): runs of wardrobes and
        kitchen units show their fronts only, their sides touch the next piece."""
        runs = [p for p in self.objects if p.role == "wall" and p.wall >= 0 and _closed_tall(p.shape)
                and abs(p.shape.size[2] - shape.size[2]) < 0.06]
        for i in self.rng.permutation(len(runs))[:4]:
            a = runs[int(i)]
            for side in self.rng.permutation(["left", "right"]):
                p = self.beside(shape, a, str(side), gap=(0.0, 0.02))
                if p is None:
                    continue
                p.wall = a.wall
                if _covers_opening(self, p) or _too_close(self, p):
                    self.remove_last()
                    continue
                return p
        return None

    def _clear_of_openings(self, w, s, shape, y) -> bool:
        half = shape.size[0] / 2
        return all(not (s - half < o.s1 + 0.05 and o.s0 - 0.05 < s + half
                        and y < o.y1 + 0.05 and o.y0 - 0.05 < y + shape.size[1]) for o in w.openings)

    def free(self, shape: ObjectShape, *, yaw_jitter: float = 0.0, tries: int = 60,
             centre: np.ndarray | None = None, spread: float = 1.0, role: str = "floor",
             axis_aligned: bool = True) -> Placed | None:
        """Free-standing on the floor, at a random position (near ``centre`` if given)."""
        o = self.room.outline
        lo, hi = o.min(0), o.max(0)
        if centre is None and self.floor_sampler is not None and self.rng.random() < self.focus:
            xz = self.floor_sampler(self.rng, tries)
            tries = len(xz)
        elif centre is None:
            xz = self.rng.uniform(lo, hi, (tries, 2))
        else:
            xz = np.asarray(centre)[None] + self.rng.normal(0, spread, (tries, 2))
        pts = np.column_stack([xz[:, 0], np.full(tries, 0.5), xz[:, 1]])
        big = shape.size[0] * shape.size[2] > 0.3
        for i in self._pick_visible(pts):
            base = self.rng.integers(4) * np.pi / 2 if axis_aligned else self.rng.uniform(0, 2 * np.pi)
            yaw = base + self.rng.uniform(-yaw_jitter, yaw_jitter)
            if big and self.camera_xz is not None:
                # photographers keep a step away from big furniture standing in the room
                r = np.linalg.norm(shape.size[[0, 2]]) / 2
                if np.hypot(*(xz[i] - self.camera_xz)) - r < self.big_clearance:
                    continue
            p = self.try_add(shape, yaw, np.array([xz[i, 0], 0.0, xz[i, 1]]), role=role)
            if p is not None:
                return p
        return None

    def near_camera(self, shape: ObjectShape, camera_yaw: float, *, distance=(0.3, 1.6), spread_deg: float = 35.0,
                    tries: int = 30, yaw_jitter: float = 0.15) -> Placed | None:
        """Free-standing on the floor close in front of the camera (its centre ``distance`` m away,
        within ``spread_deg`` of the view direction), turned to the room's axes."""
        if self.camera_xz is None:
            return None
        for _ in range(tries):
            r = self.rng.uniform(*distance) + np.linalg.norm(shape.size[[0, 2]]) / 3
            a = camera_yaw + np.radians(self.rng.uniform(-spread_deg, spread_deg))
            xz = self.camera_xz + r * np.array([np.sin(a), np.cos(a)])
            yaw = self.rng.integers(4) * np.pi / 2 + self.rng.uniform(-yaw_jitter, yaw_jitter)
            p = self.try_add(shape, yaw, np.array([xz[0], 0.0, xz[1]]), role="floor")
            if p is not None:
                return p
        return None

    def facing(self, shape: ObjectShape, anchor: Placed, *, distance: float, side: str = "front",
               yaw_jitter: float = 0.0, lateral: float = 0.0, role: str = "floor",
               face_anchor: bool = True) -> Placed | None:
        """In front of / beside ``anchor`` (object frame side), facing it."""
        R = _rot_y(anchor.yaw)
        a = anchor.shape
        ax = {"front": np.array([0, 0, 1.0]), "back": np.array([0, 0, -1.0]),
              "left": np.array([-1.0, 0, 0]), "right": np.array([1.0, 0, 0])}[side]
        ext = a.hi[2] if side == "front" else -a.lo[2] if side == "back" else \
            -a.lo[0] if side == "left" else a.hi[0]
        own = -shape.lo[2] if face_anchor else shape.size[0] / 2
        d_obj = ax * (ext + distance + own)
        lat = np.array([ax[2], 0, -ax[0]]) * lateral
        pos = anchor.pos + R @ (d_obj + lat)
        pos[1] = 0.0
        direction = -(R @ ax) if face_anchor else R @ np.array([0, 0, 1.0])
        yaw = np.arctan2(direction[0], direction[2]) + self.rng.uniform(-yaw_jitter, yaw_jitter)
        return self.try_add(shape, yaw, pos, role=role)

    def beside(self, shape: ObjectShape, anchor: Placed, side: str, gap=(0.02, 0.12)) -> Placed | None:
        """Next to ``anchor`` along the same wall, same orientation, backs aligned."""
        R = _rot_y(anchor.yaw)
        a = anchor.shape
        g = self.rng.uniform(*gap)
        if side == "left":
            x = a.lo[0] - g - shape.hi[0]
        else:
            x = a.hi[0] + g - shape.lo[0]
        z = a.lo[2] - shape.lo[2]
        pos = anchor.pos + R @ np.array([x, 0, z])
        pos[1] = 0.0
        return self.try_add(shape, anchor.yaw, pos, role="wall")

    def on(self, shape: ObjectShape, parent: int, *, tries: int = 12, yaw_jitter: float = 0.5,
           along_back: bool = False) -> Placed | None:
        """On one of the support surfaces of ``objects[parent]``."""
        sup = self.objects[parent].world_supports()
        ok = [k for k, s in enumerate(sup) if s[5] >= shape.size[1] + 0.01]
        if not ok:
            return None
        area = np.array([(sup[k, 1] - sup[k, 0]) * (sup[k, 3] - sup[k, 2]) for k in ok])
        for _ in range(tries):
            k = ok[int(self.rng.choice(len(ok), p=area / area.sum()))]
            x0, x1, z0, z1, y, _c = sup[k]
            yaw = self.rng.integers(4) * np.pi / 2 + self.rng.uniform(-yaw_jitter, yaw_jitter)
            if along_back:
                yaw = self.objects[parent].yaw + self.rng.uniform(-0.05, 0.05)
            boxes = _world_boxes(shape.part_boxes, yaw, np.zeros(3))
            blo, bhi = boxes[:, 0].min(0), boxes[:, 1].max(0)
            xa, xb = x0 - blo[0], x1 - bhi[0]
            za, zb = z0 - blo[2], z1 - bhi[2]
            if xa > xb or za > zb:
                continue
            pos = np.array([self.rng.uniform(xa, xb), y, self.rng.uniform(za, zb)])
            if along_back:  # books stand at the back of a shelf
                R = _rot_y(self.objects[parent].yaw)
                back = R @ np.array([0, 0, -1.0])
                t = [(z0 - blo[2]) if back[2] < -0.5 else (z1 - bhi[2]), (x0 - blo[0]) if back[0] < -0.5 else (x1 - bhi[0])]
                if abs(back[2]) > 0.5:
                    pos[2] = t[0]
                else:
                    pos[0] = t[1]
            if self.style.exact_supports > 0 and not self._within_support(parent, k, boxes, pos):
                continue
            p = self.try_add(shape, yaw, pos, support=parent, role="on")
            if p is not None:
                return p
        return None

    def _within_support(self, parent: int, k: int, boxes: np.ndarray, pos: np.ndarray) -> bool:
        """Whether the footprint of ``boxes`` (object at the origin) moved to ``pos`` lies on the
        parent's support ``k`` in the parent's own frame (it may be turned off the room's axes)."""
        par = self.objects[parent]
        x0, x1, z0, z1 = par.shape.supports[k, :4]
        lo, hi = boxes[:, 0].min(0) + pos, boxes[:, 1].max(0) + pos
        xz = np.array([[lo[0], lo[2]], [lo[0], hi[2]], [hi[0], lo[2]], [hi[0], hi[2]]]) - par.pos[[0, 2]]
        c, s = np.cos(par.yaw), np.sin(par.yaw)
        # world = R_y(yaw) obj: x_w = c x + s z, z_w = -s x + c z; invert
        ox = c * xz[:, 0] - s * xz[:, 1]
        oz = s * xz[:, 0] + c * xz[:, 1]
        e = 1e-6
        return bool((ox >= x0 - e).all() and (ox <= x1 + e).all() and (oz >= z0 - e).all() and (oz <= z1 + e).all())


# -- recipes per scene type -------------------------------------------------------------

def _n(rng, mean: float, clutter: float) -> int:
    return int(rng.poisson(mean * clutter))


def _small_on(F: Furnisher, rng, parents: list[int], count: int, cats: list[str], p=None) -> None:
    parents = [i for i in parents if len(F.objects[i].shape.supports)]
    if not parents:
        return
    wts = np.ones(len(parents))
    if F.visible is not None:  # things on furniture in view are what the camera records
        tops = np.array([[(F.objects[i].lo[0] + F.objects[i].hi[0]) / 2, F.objects[i].hi[1],
                          (F.objects[i].lo[2] + F.objects[i].hi[2]) / 2] for i in parents])
        wts += 5.0 * F.visible(tops)
    wts /= wts.sum()
    for _ in range(count):
        cat = str(rng.choice(cats, p=p))
        i = parents[int(rng.choice(len(parents), p=wts))]
        F.on(build_object(cat, rng), i, along_back=(cat == "books" and F.objects[i].category == "bookshelf"))


def _floor_clutter(F: Furnisher, rng, count: int) -> None:
    for _ in range(count):
        cat = str(rng.choice(["box", "bag", "clothes", "box", "books"]))
        s = build_object(cat, rng)
        if rng.random() < 0.8:
            F.against_wall(s, gap=(0.0, 0.3), tries=10, role="floor")
        else:
            F.free(s, yaw_jitter=0.6, tries=10)


def _pictures(F: Furnisher, rng, count: int) -> None:
    """Queue ``count`` pictures; they are hung last, above whatever stands at the walls."""
    F.pending_pictures += count


def _hang_pictures(F: Furnisher, rng, count: int) -> None:
    for _ in range(count):
        s = build_object("picture", rng)
        F.against_wall(s, y=float(rng.uniform(0.9, 1.7)), gap=(0.0, 0.0), tries=10, role="on_wall")


def _window_dressing(F: Furnisher, rng, prob: float) -> None:
    """Curtains beside (or blinds over) windows, hung just in front of the wall."""
    room = F.room
    for k, w in enumerate(room.walls):
        for o in w.openings:
            if o.kind != "window" or rng.random() > prob:
                continue
            top = min(room.height - 0.02, w.top - 0.01) - rng.uniform(0.0, 0.15)
            if rng.random() < 0.3:  # blinds covering the window
                s = build_object("curtain", rng, width=o.s1 - o.s0 + 0.1, height=o.y1 - o.y0 + 0.1)
                y = o.y0 - 0.05
                pos = w.point(0.5 * (o.s0 + o.s1), y, -s.lo[2] + 0.01)
                F.try_add(s, np.arctan2(w.normal[0], w.normal[1]), pos, role="on_wall", support=-2)
                continue
            for side in (0, 1):
                cw = rng.uniform(0.3, 0.7)
                s = build_object("curtain", rng, width=cw, height=top)
                sc = o.s0 - cw / 2 + rng.uniform(0.0, 0.25) if side == 0 else o.s1 + cw / 2 - rng.uniform(0.0, 0.25)
                if sc - cw / 2 < 0.01 or sc + cw / 2 > w.length - 0.01:
                    continue
                F.try_add(s, np.arctan2(w.normal[0], w.normal[1]), w.point(sc, 0.0, -s.lo[2] + 0.03), role="wall")


def _table_with_chairs(F: Furnisher, rng, centre=None, n_chairs=None, coffee=False) -> Placed | None:
    t = F.free(build_object("table", rng, coffee=coffee), centre=centre, spread=0.8)
    if t is None:
        return None
    n = int(rng.integers(1, 5)) if n_chairs is None else n_chairs
    sides = list(rng.permutation(["front", "back", "left", "right"]))[:n]
    kind_rng = np.random.default_rng(rng.integers(2**32))
    for side in sides:
        _chair_at(F, rng, build_object("chair", kind_rng), t, distance=float(rng.uniform(0.0, 0.25)), side=side,
                  yaw_jitter=0.35, lateral=float(rng.uniform(-0.2, 0.2)))
    return t


def _chair_at(F: Furnisher, rng, chair: ObjectShape, anchor: Placed, *, distance: float, side: str = "front",
              yaw_jitter: float = 0.0, lateral: float = 0.0) -> Placed | None:
    """A chair at a table or desk: pushed under it (``F.style.under``) or standing out at ``distance``."""
    if F.style.under > 0 and rng.random() < F.style.under:
        for d in (-0.38, -0.3, -0.22, -0.14):  # as far under as the seat and the back allow
            p = F.facing(chair, anchor, distance=d, side=side, lateral=lateral, yaw_jitter=0.08)
            if p is not None:
                return p
    return F.facing(chair, anchor, distance=distance, side=side, yaw_jitter=yaw_jitter, lateral=lateral)


def _desk_set(F: Furnisher, rng, walls=None, screens=(1, 2)) -> None:
    d = F.against_wall(build_object("desk", rng), walls=walls)
    if d is None:
        return
    _chair_at(F, rng, build_object("chair", rng), d, distance=float(rng.uniform(0.0, 0.3)), yaw_jitter=0.5,
              lateral=float(rng.uniform(-0.3, 0.3)))
    i = F.objects.index(d)
    for _ in range(int(rng.integers(*screens)) if screens[1] > screens[0] else screens[0]):
        F.on(build_object("monitor", rng), i, yaw_jitter=0.3)
    if rng.random() < 0.4:
        F.on(build_object("lamp", rng, floor=False), i)


def _bedroom(F, rng, c):
    bed = F.against_wall(build_object("bed", rng))
    if bed is not None:
        for side in rng.permutation(["left", "right"])[: 1 + (rng.random() < 0.6)]:
            ns = F.beside(build_object("night_stand", rng), bed, side)
            if ns is not None and rng.random() < 0.75:
                F.on(build_object("lamp", rng, floor=False), F.objects.index(ns))
        bi = F.objects.index(bed)
        for _ in range(int(rng.integers(1, 4))):
            F.on(build_object("pillow", rng), bi, yaw_jitter=0.3)
        _small_on(F, rng, [bi], _n(rng, 1.0, c), ["clothes", "books", "bag", "pillow"])
    for cat, p in (("dresser", 0.7), ("cabinet", 0.6), ("bookshelf", 0.45), ("cabinet", 0.3)):
        if rng.random() < p:
            o = F.against_wall(build_object(cat, rng))
            if o is not None and cat == "dresser" and rng.random() < 0.35:
                F.on(build_object("tv", rng), F.objects.index(o))
    if rng.random() < 0.45:
        _desk_set(F, rng, screens=(0, 2))
    if rng.random() < 0.3:
        F.free(build_object("chair", rng), yaw_jitter=0.8)
    _pictures(F, rng, int(rng.integers(0, 3)))


def _living_room(F, rng, c):
    sofa = F.against_wall(build_object("sofa", rng))
    if sofa is not None:
        F.facing(build_object("table", rng, coffee=True), sofa, distance=float(rng.uniform(0.3, 0.6)),
                 side="front", face_anchor=False)
        si = F.objects.index(sofa)
        for _ in range(int(rng.integers(0, 4))):
            F.on(build_object("pillow", rng), si, yaw_jitter=0.4)
        if rng.random() < 0.5:
            F.beside(build_object("night_stand", rng), sofa, str(rng.choice(["left", "right"])))
    if rng.random() < 0.5:
        F.free(build_object("sofa", rng), yaw_jitter=0.1)
    for _ in range(int(rng.integers(0, 3))):
        F.free(build_object("chair", rng), yaw_jitter=0.6)
    tvs = F.against_wall(build_object("cabinet" if rng.random() < 0.6 else "dresser", rng))
    if tvs is not None and rng.random() < 0.8:
        F.on(build_object("tv", rng), F.objects.index(tvs), yaw_jitter=0.05)
    for cat, p in (("bookshelf", 0.55), ("bookshelf", 0.25), ("cabinet", 0.4), ("lamp", 0.5)):
        if rng.random() < p:
            if cat == "lamp":
                F.against_wall(build_object("lamp", rng, floor=True), gap=(0.05, 0.3))
            else:
                F.against_wall(build_object(cat, rng))
    if rng.random() < 0.25:
        _table_with_chairs(F, rng)
    _pictures(F, rng, int(rng.integers(1, 4)))


def _kitchen(F, rng, c):
    counters = []
    for _ in range(int(rng.integers(1, 4))):
        ct = None
        for attempt in range(4):  # a shorter run if the long one does not fit; any wall last
            focus, F.focus = F.focus, (F.focus if attempt < 3 else 0.0)
            ct = F.against_wall(build_object("counter", rng), gap=(0.0, 0.01))
            F.focus = focus
            if ct is not None:
                break
        if ct is None:
            continue
        k = ct.wall
        counters.append(F.objects.index(ct))
        for _ in range(int(rng.integers(1, 3))):
            cab = build_object("cabinet", rng, wall=True)
            F.against_wall(cab, walls=[k], y=float(rng.uniform(1.4, 1.55)), gap=(0.0, 0.0), tries=15,
                           role="on_wall")
    if counters and rng.random() < 0.8:
        F.on(build_object("sink", rng, kind="basin"), counters[0], yaw_jitter=0.0, tries=20)
    F.against_wall(build_object("refrigerator", rng))
    if rng.random() < 0.5:
        F.against_wall(build_object("cabinet", rng))
    if rng.random() < 0.45:  # a kitchen island
        isl = F.free(build_object("counter", rng), tries=40)
        if isl is not None:
            _small_on(F, rng, [F.objects.index(isl)], int(rng.integers(1, 5)), ["bottle", "cup", "box", "books"])
    if rng.random() < 0.6:
        _table_with_chairs(F, rng)


def _office(F, rng, c):
    for _ in range(int(rng.integers(1, 4))):
        _desk_set(F, rng)
    for cat, p in (("cabinet", 0.7), ("cabinet", 0.4), ("bookshelf", 0.5), ("bookshelf", 0.3)):
        if rng.random() < p:
            F.against_wall(build_object(cat, rng))
    if rng.random() < 0.35:
        F.against_wall(build_object("whiteboard", rng), y=float(rng.uniform(0.8, 1.0)), gap=(0.0, 0.0),
                       role="on_wall")
    if rng.random() < 0.3:
        _table_with_chairs(F, rng)
    if rng.random() < 0.3:
        F.free(build_object("chair", rng), yaw_jitter=0.8)


def _bathroom(F, rng, c):
    if rng.random() < 0.7:
        F.against_wall(build_object("bathtub", rng), gap=(0.0, 0.01))
    F.against_wall(build_object("toilet", rng), gap=(0.0, 0.05))
    F.against_wall(build_object("sink", rng, kind=str(rng.choice(["pedestal", "vanity"]))))
    if rng.random() < 0.5:
        F.against_wall(build_object("cabinet", rng))
    if rng.random() < 0.4:
        F.against_wall(build_object("cabinet", rng, wall=True), y=float(rng.uniform(1.3, 1.6)), gap=(0.0, 0.0),
                       role="on_wall")
    _pictures(F, rng, int(rng.random() < 0.3))


def _dining_room(F, rng, c):
    o = F.room.outline
    _table_with_chairs(F, rng, centre=o.mean(0), n_chairs=int(rng.integers(2, 5)))
    for cat, p in (("cabinet", 0.6), ("dresser", 0.4), ("bookshelf", 0.3), ("counter", 0.2),
                   ("refrigerator", 0.15)):
        if rng.random() < p:
            F.against_wall(build_object(cat, rng))
    if rng.random() < 0.3:
        F.against_wall(build_object("sofa", rng))
    if rng.random() < 0.3:
        F.against_wall(build_object("lamp", rng, floor=True), gap=(0.05, 0.3))
    _pictures(F, rng, int(rng.integers(0, 3)))


def _classroom(F, rng, c):
    o = F.room.outline
    lo, hi = o.min(0) + 1.0, o.max(0) - 1.0
    rows, cols = int(rng.integers(2, 5)), int(rng.integers(2, 5))
    for x in np.linspace(lo[0], hi[0], cols):
        for z in np.linspace(lo[1], hi[1], rows):
            d = F.free(build_object("desk", rng), centre=np.array([x, z]), spread=0.1, tries=6)
            if d is not None:
                _chair_at(F, rng, build_object("chair", rng), d, distance=float(rng.uniform(0.0, 0.3)), yaw_jitter=0.4)
    F.against_wall(build_object("whiteboard", rng), y=float(rng.uniform(0.8, 1.0)), gap=(0.0, 0.0),
                   role="on_wall")
    for cat, p in (("table", 0.6), ("bookshelf", 0.5), ("cabinet", 0.5), ("cabinet", 0.3)):
        if rng.random() < p:
            if cat == "table":
                F.free(build_object("table", rng))
            else:
                F.against_wall(build_object(cat, rng))


_RECIPES = {"bedroom": _bedroom, "living_room": _living_room, "kitchen": _kitchen, "office": _office,
            "bathroom": _bathroom, "dining_room": _dining_room, "classroom": _classroom}

_WALL_FILL = {
    "bedroom": ["dresser", "cabinet", "bookshelf", "night_stand", "desk", "cabinet", "box"],
    "living_room": ["cabinet", "bookshelf", "sofa", "dresser", "chair", "bookshelf", "night_stand"],
    "kitchen": ["counter", "cabinet", "cabinet", "refrigerator", "table", "box"],
    "office": ["cabinet", "bookshelf", "desk", "cabinet", "box", "table"],
    "bathroom": ["cabinet", "sink", "cabinet", "box", "toilet", "bathtub"],
    "dining_room": ["cabinet", "dresser", "chair", "bookshelf", "counter"],
    "classroom": ["cabinet", "bookshelf", "desk", "table", "cabinet"],
}


def fill_walls(F: Furnisher, rng, cats: list[str], fill: float) -> None:
    """Line the walls the camera sees with storage, as in NYU's cluttered rooms.

    Walks along every wall in 0.25 m steps; at each visible, still free
    position an object of a random category from ``cats`` is tried with
    probability ``fill``.
    """
    if F.visible is None:
        return
    for k, w in enumerate(F.room.walls):
        s_all = np.arange(0.15, w.length - 0.15, 0.25)
        if len(s_all) == 0:
            continue
        vis = np.zeros(len(s_all), bool)
        for hgt in (0.3, 1.0):
            vis |= F.visible(np.array([w.point(s, hgt, 0.3) for s in s_all]))
        for s in rng.permutation(s_all[vis]):
            if rng.random() > fill:
                continue
            shape = build_object(str(rng.choice(cats)), rng)
            half = shape.size[0] / 2
            if half + 0.01 > w.length - half - 0.01:
                continue
            lo, hi = max(half + 0.01, s - 0.2), min(w.length - half - 0.01, s + 0.2)
            if lo <= hi:
                F.against_wall(shape, walls=[k], s_range=(lo, hi), tries=6)


_MIDDLE = {  # mostly solid pieces: open ones (chairs, tables) hide much free space
    "bedroom": ["box", "bag", "dresser", "night_stand", "chair"],
    "living_room": ["sofa", "box", "night_stand", "table"],
    "kitchen": ["counter", "box", "table"],
    "office": ["cabinet", "box", "desk", "chair"],
    "bathroom": ["box", "bag", "clothes"],
    "dining_room": ["box", "sofa", "chair", "cabinet"],
    "classroom": ["desk", "cabinet", "box"],
}

_WALL_HANG = {
    "bedroom": ["shelf", "picture", "picture", "cabinet", "tv"],
    "living_room": ["shelf", "picture", "picture", "tv", "cabinet"],
    "kitchen": ["cabinet", "cabinet", "shelf", "picture"],
    "office": ["shelf", "cabinet", "whiteboard", "picture", "shelf"],
    "bathroom": ["cabinet", "shelf", "picture"],
    "dining_room": ["picture", "shelf", "cabinet", "picture"],
    "classroom": ["whiteboard", "shelf", "picture", "cabinet"],
}


def _height_below(F: Furnisher, w, s: float, half: float, reach: float = 0.45) -> float:
    """Top of the furniture standing against wall ``w`` around ``s`` (0 if none)."""
    a, b = w.point(s - half, 0.0, 0.0), w.point(s + half, 0.0, reach)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    top = 0.0
    for o in F.objects:
        bx = o.boxes
        hit = (bx[:, 0, 0] < hi[0]) & (bx[:, 1, 0] > lo[0]) & (bx[:, 0, 2] < hi[2]) & (bx[:, 1, 2] > lo[2])
        if hit.any() and o.role != "on_wall":
            top = max(top, float(bx[hit, 1, 1].max()))
    return top


def hang_wall_items(F: Furnisher, rng, cats: list[str], fill: float) -> None:
    """Wall-hung shelves, cabinets, screens and pictures above the furniture in view."""
    if F.visible is None:
        return
    for k, w in enumerate(F.room.walls):
        s_all = np.arange(0.3, w.length - 0.3, 0.3)
        if len(s_all) == 0:
            continue
        vis = np.zeros(len(s_all), bool)
        for hgt in (1.0, 1.3, 1.6):
            vis |= F.visible(np.array([w.point(s, hgt, 0.2) for s in s_all]))
        for s in rng.permutation(s_all[vis]):
            if rng.random() > fill:
                continue
            cat = str(rng.choice(cats))
            if cat == "shelf":
                shape = build_object("bookshelf", rng, height=float(rng.uniform(0.3, 0.9)))
            elif cat == "cabinet":
                shape = build_object("cabinet", rng, wall=True)
            else:
                shape = build_object(cat, rng)
            top = min(w.top, F.room.height) - 0.05
            half = shape.size[0] / 2
            base = _height_below(F, w, s, half)
            y0 = max(base + float(rng.uniform(0.05, 0.35)), 1.3 if cat == "cabinet" else 0.8)
            y = float(rng.uniform(y0, max(y0, min(top - shape.size[1], y0 + 0.4))))
            if y + shape.size[1] > top:
                continue
            lo, hi = max(half + 0.01, s - 0.15), min(w.length - half - 0.01, s + 0.15)
            if lo <= hi:
                F.against_wall(shape, walls=[k], s_range=(lo, hi), tries=5, y=y, gap=(0.0, 0.0),
                               role="on_wall")


_FRONT = {  # what stands in front of furniture at the walls
    "bedroom": ["box", "bag", "chair", "clothes", "night_stand", "box"],
    "living_room": ["box", "chair", "table", "bag", "night_stand", "box"],
    "kitchen": ["box", "chair", "bag", "box"],
    "office": ["chair", "box", "box", "bag", "cabinet"],
    "bathroom": ["box", "bag", "clothes"],
    "dining_room": ["chair", "box", "bag", "chair"],
    "classroom": ["chair", "box", "desk"],
}

_NEAR = {  # what stands close in front of a hand-held camera
    "bedroom": ["bed", "chair", "box", "night_stand", "dresser", "desk", "bag"],
    "living_room": ["sofa", "table", "chair", "box", "sofa", "night_stand"],
    "kitchen": ["table", "chair", "counter", "box"],
    "office": ["desk", "chair", "table", "cabinet", "box"],
    "bathroom": ["box", "bag", "cabinet"],
    "dining_room": ["table", "chair", "chair", "cabinet"],
    "classroom": ["desk", "chair", "table"],
}

_BIG = {  # big free-standing pieces in the middle ground
    "bedroom": ["bed", "dresser", "bookshelf", "desk", "cabinet"],
    "living_room": ["sofa", "sofa", "bookshelf", "dresser", "cabinet"],
    "kitchen": ["counter", "counter", "table", "cabinet"],
    "office": ["desk", "bookshelf", "cabinet", "table"],
    "bathroom": ["cabinet"],
    "dining_room": ["cabinet", "dresser", "sofa", "table"],
    "classroom": ["desk", "bookshelf", "cabinet"],
}

_TALL = {  # tall closed storage: a piece seen from the front only hides its whole depth
    "bedroom": ["wardrobe", "wardrobe", "cabinet"],
    "living_room": ["cabinet", "wardrobe"],
    "kitchen": ["cabinet", "refrigerator", "cabinet"],
    "office": ["cabinet", "cabinet", "wardrobe"],
    "bathroom": ["cabinet"],
    "dining_room": ["cabinet", "wardrobe"],
    "classroom": ["cabinet", "wardrobe"],
}


def _tall_shape(cat: str, rng, depth: float | None = None, height: float | None = None) -> ObjectShape:
    if cat == "refrigerator":
        return build_object("refrigerator", rng)
    kw = {k: v for k, v in (("depth", depth), ("height", height)) if v is not None}
    shape = build_object("cabinet", rng, tall=True, **kw)
    if cat == "cabinet" and shape.size[0] > 1.1:  # a storage cabinet, not a wardrobe: narrower
        shape = build_object("cabinet", rng, tall=True, **kw)
    return shape


def _tall_storage(F: Furnisher, rng, count: int, cats: list[str], camera_yaw: float) -> None:
    """Tall closed storage on the walls the camera faces, across from the camera and in runs.

    On the walls whose inward normal points back at the camera (within 60°), a piece
    stands across from the camera (the camera between the planes of its sides), else
    anywhere on them, snug into a corner; further pieces join it in a run. Seen straight
    on, such a piece shows its front only (its top is above the camera, its sides face
    away or touch the next piece), like the wardrobes and kitchen units of NYU's views.
    """
    h = np.array([np.sin(camera_yaw), np.cos(camera_yaw)])
    facing = [k for k, w in enumerate(F.room.walls) if w.normal @ h < -np.cos(np.radians(60.0))]
    tall = [p for p in F.objects if p.role == "wall" and p.shape.size[1] > 1.5]
    clear = F.style.tall_first > 0
    for _ in range(count):
        p = None
        if clear:  # synthrooms/6: a piece joining a run is as deep as its neighbour, on either side;
            # most are fitted up to the ceiling (no hidden strip of free space above them)
            cat = str(rng.choice(cats))
            fit = F.room.height - float(rng.uniform(0.005, 0.02)) if rng.random() < F.style.fitted else None
            if tall and rng.random() < 0.7:
                a = tall[int(rng.integers(len(tall)))]
                shape = _tall_shape(cat, rng, depth=float(a.shape.size[2]) - 0.03, height=fit)
                for side in rng.permutation(["left", "right"]):
                    p = F.beside(shape, a, str(side), gap=(0.0, 0.01))
                    if p is not None:
                        p.wall = a.wall
                        break
            else:
                shape = _tall_shape(cat, rng, height=fit)
        else:
            shape = _tall_shape(str(rng.choice(cats)), rng)
            if tall and rng.random() < 0.7:  # a run: beside a tall piece already there
                a = tall[int(rng.integers(len(tall)))]
                p = F.beside(shape, a, str(rng.choice(["left", "right"])), gap=(0.0, 0.02))
        half = shape.size[0] / 2
        for k in rng.permutation(facing) if p is None and F.camera_xz is not None else []:
            # across from the camera: the camera stands between the piece's side planes
            w = F.room.walls[int(k)]
            sc = float((F.camera_xz - w.p0) @ w.direction)
            lo, hi = max(half + 0.01, sc - 0.35 * shape.size[0]), min(w.length - half - 0.01, sc + 0.35 * shape.size[0])
            if lo <= hi:
                p = F.against_wall(shape, walls=[int(k)], gap=(0.0, 0.02), tries=12, s_range=(lo, hi),
                                   clear_openings=clear)
            if p is not None:
                break
        if p is None and facing:
            p = F.against_wall(shape, walls=facing, gap=(0.0, 0.02), tries=40, corner=0.6, clear_openings=clear)
        if p is not None and F.style.tall_first > 0 and _covers_opening(F, p):
            F.remove_last()  # no wardrobe in front of a window
            p = None
        if p is not None and _too_close(F, p):
            F.remove_last()
            p = None
        if p is not None:
            tall.append(p)


def _closed_tall(shape: ObjectShape) -> bool:
    """Tall closed storage: a cabinet or refrigerator taller than 1.5 m."""
    return shape.category in ("cabinet", "refrigerator") and shape.size[1] > 1.5


def _too_close(F: Furnisher, p: Placed) -> bool:
    """Whether a piece's footprint comes nearer the camera than ``style.tall_min_dist``."""
    if F.style.tall_min_dist <= 0 or F.camera_xz is None:
        return False
    c = np.asarray(F.camera_xz, float)
    lo, hi = p.lo[[0, 2]], p.hi[[0, 2]]
    return float(np.hypot(*np.maximum(np.maximum(lo - c, c - hi), 0.0))) < F.style.tall_min_dist


def _covers_opening(F: Furnisher, p: Placed) -> bool:
    """Whether a piece standing at a wall hides one of the wall's openings (its footprint
    within 0.3 m of the wall and overlapping the opening along it)."""
    for w in F.room.walls:
        for o in w.openings:
            a, b = w.point(o.s0, o.y0, -0.01), w.point(o.s1, o.y1, 0.3)
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            if np.all(p.hi > lo + _TOL) and np.all(p.lo < hi - _TOL):
                return True
    return False


_SOFT_MIX = ["pillow", "clothes", "clothes", "bag", "books", "pillow"]  # on beds and sofas

_COVER_MIX = ["books", "box", "books", "box", "bag", "clothes", "bottle", "cup", "books"]


def _in_front(F: Furnisher, rng, count: int, cats: list[str]) -> None:
    """Pieces standing in front of the furniture at the walls in view (they hide its lower front).

    Anchors are drawn by their volume: the big pieces (beds, wardrobes, dressers,
    counters, sofas) are the ones NYU's rooms show partly hidden.
    """
    anchors = [p for p in F.objects if p.role == "wall" and p.shape.size[1] > 0.3]
    if F.visible is not None and anchors:
        fronts = np.array([p.pos + _rot_y(p.yaw) @ np.array([0.0, 0.4, p.shape.hi[2] + 0.3]) for p in anchors])
        anchors = [p for p, v in zip(anchors, F.visible(fronts)) if v]
    if not anchors:
        return
    vol = np.array([np.prod(p.shape.size) for p in anchors])
    for _ in range(count):
        a = anchors[int(rng.choice(len(anchors), p=vol / vol.sum()))]
        cat = str(rng.choice(cats))
        shape = build_object(cat, rng, coffee=True) if cat == "table" else build_object(cat, rng)
        if shape.size[1] > 0.9 * a.shape.size[1] + 0.3:
            continue
        for _try in range(3):
            lat = float(rng.uniform(-0.5, 0.5)) * max(a.shape.size[0] - shape.size[0] * 0.5, 0.0)
            jit = 0.5 if cat in ("box", "bag", "chair", "clothes") else 0.1
            # facing() keeps half the width free; this piece keeps the anchor's orientation, so its
            # back (and the corners a turn swings out) must clear the anchor's front
            turn = np.hypot(*shape.size[[0, 2]]) / 2 * np.sin(jit) if jit > 0.2 else 0.02
            dist = float(rng.uniform(0.0, F.style.front_gap)) + max(0.0, -shape.lo[2] - shape.size[0] / 2) + turn
            p = F.facing(shape, a, distance=dist, side="front", face_anchor=False, lateral=lat, yaw_jitter=jit)
            if p is not None:
                if cat == "box" and rng.random() < 0.5:  # boxes are stacked
                    F.on(build_object("box", rng), F.objects.index(p), yaw_jitter=0.3)
                break


def _cover_tops(F: Furnisher, rng, parents: list[int], mean: float) -> None:
    """More things on the support surfaces in view: tops of furniture are seldom bare."""
    if F.visible is None or not parents:
        return
    tops = np.array([[(F.objects[i].lo[0] + F.objects[i].hi[0]) / 2, F.objects[i].hi[1],
                      (F.objects[i].lo[2] + F.objects[i].hi[2]) / 2] for i in parents])
    for i, v in zip(parents, F.visible(tops)):
        if not v:
            continue
        soft = F.objects[i].category in ("bed", "sofa")
        for _ in range(int(rng.poisson(mean * (1.5 if soft else 1.0)))):
            cat = str(rng.choice(_SOFT_MIX if soft else _COVER_MIX))
            F.on(build_object(cat, rng), i, along_back=(cat == "books" and F.objects[i].category == "bookshelf"))


_SMALL_MIX = ["books", "box", "bottle", "cup", "books", "box", "bottle", "bag", "clothes"]


def furnish(room: Room, scene_type: str, rng: np.random.Generator, *, clutter: float = 1.0,
            visible=None, focus: float = 0.75, obstacles: np.ndarray | None = None,
            floor_sampler=None, camera_xz=None, middle: float = 2.0,
            style: FurnishStyle = FurnishStyle(), camera_yaw: float | None = None) -> list[Placed]:
    """Furnish ``room`` as a ``scene_type``; returns the placed objects.

    Parameters
    ----------
    clutter : float
        The difficulty knob: scales the numbers of extra furniture, small
        objects on surfaces and floor clutter, and how densely the walls in
        view are lined (the "nyu" preset of ``generate.DIFFICULTIES`` uses 1.5).
    middle : float
        Mean number of free-standing middle-ground pieces (chairs, tables,
        boxes, ...) per unit of clutter; they set the depth gap between the
        observed surface and the layout behind it.
    """
    if scene_type not in _RECIPES:
        raise ValueError(f"scene type must be one of {sorted(_RECIPES)}, got {scene_type!r}")
    rng = np.random.default_rng(rng)
    F = Furnisher(room, rng, visible=visible, focus=focus, obstacles=obstacles,
                  floor_sampler=floor_sampler, camera_xz=camera_xz, style=style)
    # a bathroom's fittings (bathtub, toilet, sink) need its walls first
    first = style.tall_first > 0 and scene_type != "bathroom"
    if first and style.tall > 0 and camera_yaw is not None:
        _tall_storage(F, rng, _n(rng, style.tall, clutter), _TALL[scene_type], camera_yaw)
    _RECIPES[scene_type](F, rng, clutter)
    _window_dressing(F, rng, 0.8)
    if not first and style.tall > 0 and camera_yaw is not None:
        _tall_storage(F, rng, _n(rng, style.tall, clutter), _TALL[scene_type], camera_yaw)
    if style.near > 0 and camera_yaw is not None:
        for _ in range(_n(rng, style.near, clutter)):
            cat = str(rng.choice(_NEAR[scene_type]))
            shape = build_object(cat, rng, coffee=bool(rng.random() < 0.4)) if cat == "table" else build_object(cat, rng)
            p = F.near_camera(shape, camera_yaw, distance=(0.3, style.near_max))
            if p is not None and cat in ("table", "desk") and rng.random() < 0.7:
                _chair_at(F, rng, build_object("chair", rng), p, distance=float(rng.uniform(0.0, 0.2)),
                          side=str(rng.choice(["front", "back", "left", "right"])), yaw_jitter=0.3)
    for _ in range(_n(rng, style.big, clutter) if style.big > 0 else 0):
        cat = str(rng.choice(_BIG[scene_type]))
        F.free(build_object(cat, rng), yaw_jitter=0.15, tries=40)
    # free-standing furniture in the middle ground, where the camera looks
    for _ in range(_n(rng, middle, clutter)):
        cat = str(rng.choice(_MIDDLE[scene_type]))
        shape = build_object(cat, rng, coffee=bool(rng.random() < 0.4)) if cat == "table" else build_object(cat, rng)
        F.free(shape, yaw_jitter=0.5 if cat in ("chair", "box") else 0.1, tries=60)
    # extra furniture grows with clutter: more storage against walls, chairs
    for _ in range(_n(rng, 5.0, clutter)):
        cat = str(rng.choice(["cabinet", "bookshelf", "chair", "dresser", "table", "night_stand", "box"],
                             p=[0.36, 0.26, 0.06, 0.14, 0.03, 0.07, 0.08]))
        s = build_object(cat, rng)
        if cat in ("chair", "table"):
            F.free(s, yaw_jitter=0.6)
        else:
            F.against_wall(s)
    fill_walls(F, rng, _WALL_FILL[scene_type], min(1.0, 0.9 * clutter))
    hang_wall_items(F, rng, _WALL_HANG[scene_type], min(1.0, 1.0 * clutter))
    if style.front > 0:
        _in_front(F, rng, _n(rng, style.front, clutter), _FRONT[scene_type])
    supports = [i for i, p in enumerate(F.objects) if len(p.shape.supports) and p.role != "on"]
    _small_on(F, rng, supports, _n(rng, 16.0, clutter), _SMALL_MIX)
    if style.cover > 0:
        _cover_tops(F, rng, supports, style.cover)
    shelves = [i for i, p in enumerate(F.objects) if p.category == "bookshelf"]
    for i in shelves:
        for _ in range(_n(rng, 5.0, clutter)):
            F.on(build_object("books" if rng.random() < 0.75 else "box", rng), i, along_back=True)
    if scene_type in ("bedroom", "living_room", "bathroom", "office", "dining_room") and rng.random() < 0.6:
        F.free(build_object("rug", rng), tries=30)
    _floor_clutter(F, rng, _n(rng, 4.0, clutter))
    _hang_pictures(F, rng, F.pending_pictures + _n(rng, 3.0, clutter))
    return F.objects
