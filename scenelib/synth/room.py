"""Manhattan rooms for SynthRooms: floor plans, walls, openings and soffits.

World frame (generation only): y up, floor at y = 0, x and z the two wall
directions, metres. Floor plans are rectilinear polygons in (x, z):
rectangles, L-shapes and rectangles with a niche (alcove). Walls carry
rectangular openings — windows, doors, shelving cut-outs — whose contents
(what the sensor sees behind them) are *backdrop* meshes that are not part of
the room model, as in NYU's 3D annotations. A soffit is a thin wall strip
below the ceiling, set in front of a wall, with its underside as a ceiling
surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import mesh as M

__all__ = ["Opening", "Wall", "Soffit", "Room", "ROOM_SHAPES", "make_room", "point_in_outline"]

ROOM_SHAPES = ("rectangle", "l_shape", "niche")


@dataclass
class Opening:
    """A rectangular hole in a wall, in wall coordinates.

    ``s0, s1`` metres along the wall from its start point; ``y0, y1`` heights.
    ``kind`` is window | door | shelf; ``behind`` says what the sensor sees
    through it: "missing" (glass, no return), "far" (distant scenery),
    "hall" (a corridor), "recess" (a shallow shelving recess).
    """

    kind: str
    s0: float
    s1: float
    y0: float
    y1: float
    behind: str


@dataclass
class Wall:
    p0: np.ndarray          # (2,) x, z start
    p1: np.ndarray          # (2,) x, z end
    normal: np.ndarray      # (2,) unit inward normal in (x, z)
    top: float              # wall height (lower under a soffit)
    openings: list[Opening] = field(default_factory=list)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    @property
    def direction(self) -> np.ndarray:
        return (self.p1 - self.p0) / max(self.length, 1e-12)

    def point(self, s: float, y: float, off: float = 0.0) -> np.ndarray:
        """World point at ``s`` along the wall, height ``y``, ``off`` into the room."""
        q = self.p0 + s * self.direction + off * self.normal
        return np.array([q[0], y, q[1]])


@dataclass
class Soffit:
    wall: int         # index of the wall it runs along
    depth: float      # distance in front of the wall
    bottom: float     # height of its underside


@dataclass
class Room:
    """A generated room (world frame).

    Attributes
    ----------
    shape : str, one of ROOM_SHAPES
    outline : (K, 2) float, rectilinear floor polygon (x, z), counter-clockwise
        when seen from above with the room on the left of each edge.
    height : float, ceiling height
    walls : list of Wall, one per outline edge
    soffits : list of Soffit
    """

    shape: str
    outline: np.ndarray
    height: float
    walls: list[Wall]
    soffits: list[Soffit] = field(default_factory=list)

    def inside(self, x: np.ndarray, z: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether floor points lie inside the outline (with ``margin`` from every wall)."""
        x = np.asarray(x, float)
        z = np.asarray(z, float)
        ok = point_in_outline(x, z, self.outline)
        if margin > 0:
            for dx, dz in ((margin, 0), (-margin, 0), (0, margin), (0, -margin)):
                ok &= point_in_outline(x + dx, z + dz, self.outline)
        return ok

    def ceiling_at(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Free height above floor points (the soffit bottom inside a soffit band)."""
        x = np.asarray(x, float)
        h = np.full(np.broadcast(x, z).shape, self.height)
        for s in self.soffits:
            w = self.walls[s.wall]
            off = (np.stack([x, np.asarray(z, float)], -1) - w.p0) @ w.normal
            h = np.where(off < s.depth + 1e-9, np.minimum(h, s.bottom), h)
        return h

    # -- layout surfaces --------------------------------------------------------
    def surfaces(self) -> list[dict]:
        """World-frame layout surfaces.

        Returns
        -------
        list of dict with ``kind`` (floor | ceiling | wall), ``normal`` (3,)
        into the room, ``polygon`` (K, 3) and ``holes`` [(4, 3)].
        """
        H = self.height
        out = [{"kind": "floor", "normal": np.array([0.0, 1.0, 0.0]),
                "polygon": np.column_stack([self.outline[:, 0], np.zeros(len(self.outline)),
                                            self.outline[:, 1]]), "holes": []}]
        ceil = self.outline.copy()
        for s in self.soffits:
            w = self.walls[s.wall]
            k = s.wall
            ceil[k] = ceil[k] + s.depth * w.normal
            ceil[(k + 1) % len(ceil)] = ceil[(k + 1) % len(ceil)] + s.depth * w.normal
        out.append({"kind": "ceiling", "normal": np.array([0.0, -1.0, 0.0]),
                    "polygon": np.column_stack([ceil[:, 0], np.full(len(ceil), H), ceil[:, 1]])[::-1],
                    "holes": []})
        for w in self.walls:
            L = w.length
            poly = np.array([w.point(0, 0), w.point(L, 0), w.point(L, w.top), w.point(0, w.top)])
            holes = [np.array([w.point(o.s0, o.y0), w.point(o.s1, o.y0), w.point(o.s1, o.y1),
                               w.point(o.s0, o.y1)]) for o in w.openings]
            n = np.array([w.normal[0], 0.0, w.normal[1]])
            out.append({"kind": "wall", "normal": n, "polygon": poly, "holes": holes})
        for s in self.soffits:
            w = self.walls[s.wall]
            L = w.length
            n = np.array([w.normal[0], 0.0, w.normal[1]])
            out.append({"kind": "wall", "normal": n, "holes": [],
                        "polygon": np.array([w.point(0, s.bottom, s.depth), w.point(L, s.bottom, s.depth),
                                             w.point(L, H, s.depth), w.point(0, H, s.depth)])})
            out.append({"kind": "ceiling", "normal": np.array([0.0, -1.0, 0.0]), "holes": [],
                        "polygon": np.array([w.point(0, s.bottom), w.point(L, s.bottom),
                                             w.point(L, s.bottom, s.depth), w.point(0, s.bottom, s.depth)])})
        return out

    def backdrops(self, rng: np.random.Generator, *, outside: bool = False) -> list[M.Mesh]:
        """World-frame meshes seen through openings (not part of the room model).

        With ``outside`` (synthrooms/7) no backdrop reaches into the room: behind a door or
        window of an L-shaped room the other arm of the room can lie, and a hall or distant
        scenery drawn there stood in front of the room's own walls (seen by the sensor, not in
        the ground truth). A hall or recess that would enter the room is made shallower (and
        no wider than its opening), distant scenery narrower; what still enters is left out
        (the sensor sees nothing there). The random draws are the same either way.
        """
        meshes: list[M.Mesh] = []
        for w in self.walls:
            t = np.array([w.direction[0], 0.0, w.direction[1]])
            n = np.array([w.normal[0], 0.0, w.normal[1]])
            for o in w.openings:
                if o.behind == "missing":
                    continue
                if o.behind == "far":
                    dist = rng.uniform(3.0, 9.0)
                    pad = dist * 1.5
                    c = w.point(0.5 * (o.s0 + o.s1), 0.5 * (o.y0 + o.y1), -dist)

                    def far_box(pad):
                        return (c - pad * np.abs(t) - pad * np.array([0, 1, 0]) - 0.05 * np.abs(n),
                                c + pad * np.abs(t) + pad * np.array([0, 1, 0]) + 0.05 * np.abs(n))
                    lo, hi = far_box(pad)
                    while outside and self._enters(lo, hi) and pad > 0.5 * (o.s1 - o.s0):
                        pad *= 0.5
                        lo, hi = far_box(pad)
                    if not (outside and self._enters(lo, hi)):
                        meshes.append(M.box(lo, hi))
                    continue
                depth = rng.uniform(1.2, 4.0) if o.behind == "hall" else rng.uniform(0.25, 0.45)
                extra = rng.uniform(0.3, 1.5) if o.behind == "hall" else 0.0
                y0, y1 = (0.0, max(o.y1, 2.3)) if o.behind == "hall" else (o.y0, o.y1)

                def shell_box(depth, extra):
                    a = w.point(o.s0 - extra, y0, -depth)
                    b = w.point(o.s1 + extra, y1, 0.0)
                    return np.minimum(a, b), np.maximum(a, b)
                lo, hi = shell_box(depth, extra)
                keep = True
                if outside and self._enters(lo, hi):
                    extra = 0.0
                    while self._enters(*shell_box(depth, extra)) and depth > 0.2:
                        depth *= 0.7
                    lo, hi = shell_box(depth, extra)
                    keep = not self._enters(lo, hi)
                th = 0.05
                # a hollow box behind the hole: back, sides, floor, top (each closed)
                for axis_lo, axis_hi in _shell(lo, hi, n, th) if keep else []:
                    meshes.append(M.box(axis_lo, axis_hi))
                if o.behind == "recess":
                    boards = int(rng.integers(0, 3))   # drawn even when the recess is left out
                    for k in range(boards if keep else 0):
                        y = o.y0 + (k + 1) * (o.y1 - o.y0) / (k + 2)
                        p = w.point(o.s0, y - 0.015, -depth)
                        q = w.point(o.s1, y + 0.015, -0.02)
                        meshes.append(M.box(np.minimum(p, q), np.maximum(p, q)))
        return meshes

    def _enters(self, lo: np.ndarray, hi: np.ndarray, step: float = 0.05) -> bool:
        """Whether the floor-plan footprint of the box ``lo``-``hi`` reaches 2 cm or more into the room
        (sampled every ``step`` metres; touching a wall from outside does not count)."""
        xs = np.linspace(lo[0], hi[0], max(2, int(np.ceil((hi[0] - lo[0]) / step)) + 1))
        zs = np.linspace(lo[2], hi[2], max(2, int(np.ceil((hi[2] - lo[2]) / step)) + 1))
        X, Z = np.meshgrid(xs, zs)
        return bool(self.inside(X.ravel(), Z.ravel(), margin=0.02).any())


def _shell(lo: np.ndarray, hi: np.ndarray, n: np.ndarray, th: float):
    """Boxes forming the walls of a hollow box open on the side facing ``n`` (the room)."""
    axis = int(np.argmax(np.abs(n[[0, 2]]))) * 2  # 0 (x) or 2 (z)
    side = 2 - axis
    inward = n[axis] > 0
    out = []
    # back plate: far from the room
    b_lo, b_hi = lo.copy(), hi.copy()
    if inward:   # room is at larger coordinate -> back at lo
        b_hi[axis] = lo[axis] + th
        b_lo[axis] = lo[axis]
    else:
        b_lo[axis] = hi[axis] - th
    out.append((b_lo, b_hi))
    for k in (0, 1):  # side walls
        s_lo, s_hi = lo.copy(), hi.copy()
        if k == 0:
            s_hi[side] = lo[side] + th
        else:
            s_lo[side] = hi[side] - th
        out.append((s_lo, s_hi))
    for k in (0, 1):  # floor, top
        s_lo, s_hi = lo.copy(), hi.copy()
        if k == 0:
            s_hi[1] = lo[1] + th
        else:
            s_lo[1] = hi[1] - th
        out.append((s_lo, s_hi))
    # keep the plates behind the wall plane (the room side is open)
    for p, q in out:
        if inward:
            q[axis] = min(q[axis], hi[axis] - 1e-3)
        else:
            p[axis] = max(p[axis], lo[axis] + 1e-3)
    return out


def point_in_outline(x: np.ndarray, z: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd test of floor points (x, z) against a (K, 2) polygon."""
    x = np.asarray(x, float)[..., None]
    z = np.asarray(z, float)[..., None]
    x0, z0 = poly[:, 0], poly[:, 1]
    x1, z1 = np.roll(x0, -1), np.roll(z0, -1)
    cond = (z0 > z) != (z1 > z)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (z - z0) * (x1 - x0) / (z1 - z0)
    return (np.sum(cond & (x < xc), axis=-1) % 2) == 1


def _outline(shape: str, rng: np.random.Generator, size: tuple[float, float]) -> np.ndarray:
    W, D = size
    if shape == "rectangle":
        pts = [(0, 0), (W, 0), (W, D), (0, D)]
    elif shape == "l_shape":
        cw, cd = W * rng.uniform(0.25, 0.5), D * rng.uniform(0.25, 0.5)
        pts = [(0, 0), (W, 0), (W, D - cd), (W - cw, D - cd), (W - cw, D), (0, D)]
    elif shape == "niche":
        nw = min(rng.uniform(0.8, 2.2), 0.6 * W)
        nd = rng.uniform(0.4, 1.2)
        a = rng.uniform(0.2, W - nw - 0.2)
        pts = [(0, 0), (W, 0), (W, D), (a + nw, D), (a + nw, D + nd), (a, D + nd), (a, D), (0, D)]
    else:
        raise ValueError(f"room shape must be one of {ROOM_SHAPES}, got {shape!r}")
    p = np.array(pts, float)
    # random mirror / swap of axes, then counter-clockwise order (room on the left)
    if rng.random() < 0.5:
        p[:, 0] = p[:, 0].max() - p[:, 0]
    if rng.random() < 0.5:
        p[:, 1] = p[:, 1].max() - p[:, 1]
    if rng.random() < 0.5:
        p = p[:, ::-1]
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if area < 0:
        p = p[::-1]
    return np.roll(p, -int(rng.integers(len(p))), axis=0)


def _add_jogs(outline: np.ndarray, rng: np.random.Generator, n: int, *, clear: float = 0.9) -> np.ndarray:
    """Box-outs (chimney breasts, pipe casings, pillars at a wall) jutting into the room.

    Each replaces a stretch of a wall by three walls: two sides 0.15-0.5 m deep and
    a front 0.3-0.9 m wide. A jog keeps ``clear`` metres of floor in front of it and
    0.3 m from the wall's ends, so the outline stays a simple rectilinear polygon.
    """
    p = np.asarray(outline, float)
    for _ in range(n):
        for _attempt in range(10):
            K = len(p)
            k = int(rng.integers(K))
            p0, p1 = p[k], p[(k + 1) % K]
            L = float(np.linalg.norm(p1 - p0))
            jw, jd = float(rng.uniform(0.3, 0.9)), float(rng.uniform(0.15, 0.5))
            if L < jw + 0.6:
                continue
            d = (p1 - p0) / L
            nrm = np.array([-d[1], d[0]])
            s = float(rng.uniform(0.3, L - jw - 0.3))
            a, b = p0 + s * d, p0 + (s + jw) * d
            # the jog and the floor in front of it lie inside the room, clear of other walls
            u, v = np.meshgrid(np.linspace(-0.25, jw + 0.25, 6), np.linspace(0.02, jd + clear, 6))
            q = a[None] + u.reshape(-1, 1) * d + v.reshape(-1, 1) * nrm
            if not point_in_outline(q[:, 0], q[:, 1], p).all():
                continue
            p = np.insert(p, k + 1, [a, a + jd * nrm, b + jd * nrm, b], axis=0)
            break
    return p


def make_room(rng: np.random.Generator, *, shape: str, size: tuple[float, float],
              height: float, windows: int, doors: int, shelves: int,
              soffit_prob: float, jogs: int = 0) -> Room:
    """Draw a Manhattan room.

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : one of ROOM_SHAPES
    size : (W, D) metres, the bounding rectangle's sides (2.5–7 m)
    height : ceiling height (2.4–3.2 m)
    windows, doors, shelves : numbers of openings to try to place
    soffit_prob : probability of a soffit along one suitable wall
    jogs : number of box-outs to try to add to the walls (:func:`_add_jogs`)
    """
    rng = np.random.default_rng(rng)
    outline = _outline(shape, rng, size)
    if jogs > 0:
        outline = _add_jogs(outline, rng, jogs)
    K = len(outline)
    walls = []
    for k in range(K):
        p0, p1 = outline[k], outline[(k + 1) % K]
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        walls.append(Wall(p0=p0, p1=p1, normal=np.array([-d[1], d[0]]), top=height))
    room = Room(shape=shape, outline=outline, height=height, walls=walls)
    # soffit: along a wall whose neighbours are long enough
    if rng.random() < soffit_prob:
        depth = rng.uniform(0.25, 0.6)
        cands = [k for k in range(K) if walls[k].length > 1.5
                 and walls[k - 1].length > depth + 0.5 and walls[(k + 1) % K].length > depth + 0.5]
        if cands:
            k = int(rng.choice(cands))
            bottom = height - rng.uniform(0.15, 0.45)
            room.soffits.append(Soffit(wall=k, depth=depth, bottom=bottom))
            walls[k].top = bottom
    # openings
    plan = [("door", doors), ("window", windows), ("shelf", shelves)]
    for kind, count in plan:
        for _ in range(count):
            for _attempt in range(12):
                k = int(rng.integers(K))
                w = walls[k]
                if kind == "door":
                    ow, y0, y1 = rng.uniform(0.75, 0.95), 0.0, rng.uniform(2.0, 2.15)
                    behind = "hall"
                elif kind == "window":
                    ow = rng.uniform(0.6, 2.0)
                    y0 = rng.uniform(0.7, 1.05)
                    y1 = min(y0 + rng.uniform(0.9, 1.5), w.top - 0.12)
                    behind = "missing" if rng.random() < 0.55 else "far"
                else:
                    ow = rng.uniform(0.5, 1.5)
                    y0 = rng.uniform(0.6, 1.3)
                    y1 = min(y0 + rng.uniform(0.4, 1.2), w.top - 0.15)
                    behind = "recess"
                if y1 - y0 < 0.3 or y1 > w.top - 0.05 or w.length < ow + 0.5:
                    continue
                s0 = rng.uniform(0.25, w.length - ow - 0.25)
                s1 = s0 + ow
                if any(s0 < o.s1 + 0.2 and o.s0 - 0.2 < s1 for o in w.openings):
                    continue
                w.openings.append(Opening(kind, s0, s1, y0, y1, behind))
                break
    return room
