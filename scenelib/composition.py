"""Scene composition: choose the layout surfaces and objects that explain the image.

Implements the paper's ``selectionCost`` (§3.4) and its 3-phase greedy search:

1. from y = 0, greedily add the model that most reduces the cost with the
   depth term weighted ×10;
2. greedily add or remove models on the unweighted cost until nothing helps;
3. for every unselected layout proposal and every unselected object proposal
   from an already-selected region or that was the second-best addition at a
   step of the search: add it, remove the selected models whose renderings
   overlap it, run the greedy search of phase 2, and keep the result if the
   cost went down.

After the search, layout proposals it left out are added back greedily where
they close the room behind the objects for less than they cost (each pixel no
selected layout surface covers counts ``closure_weight``): the cost sees only
the front-most rendering and cannot tell a room closed behind the objects from
an open one.

In "annotated" mode (ground-truth regions) there is exactly one object per
region: a greedy search under that constraint.

The selected objects are then kept inside the room the selected layout bounds
(``CompositionConfig.confine``, :meth:`scenelib.scene.SceneModel.confine_objects`),
so every consumer of the composed scene (evaluation, export) sees the same one.

Every candidate is rendered once (front depth and, for objects, back depth
from reversed rays) at a working resolution; a selection is evaluated by
z-buffer compositing of those maps in numpy (objects win against a layout
surface that is less than the sensor noise in front of them, see
:func:`compose`), incrementally: a move only
re-evaluates the pixels of the changed model's window, and cached move deltas
are invalidated only for candidates whose windows intersect it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import kernels
from .camera import Camera
from .fitting import ObjectCaster, subsample, subsample_camera
from .scene import LayoutSurface, SceneModel, SceneObject, triangulate_surface

__all__ = ["CompositionConfig", "Composition", "compose", "depth_term", "selection_cost",
           "prepare_candidates", "TERM_NAMES"]

TERM_NAMES = ("depth", "object", "region", "overlap3d")
_LOG_NOISE = float(np.log2(1.03))


@dataclass(frozen=True)
class CompositionConfig:
    """Parameters of scene composition.

    Attributes
    ----------
    work_width : int
        Cost maps are evaluated at about this width: every k-th pixel with
        k = round(W / work_width) (160 → 160×120 for NYU), rendered with a
        camera whose rays go through exactly those pixels. 0 = full resolution.
    depth_weight_init : float
        Weight of the depth term in phase 1 (paper: 10).
    noise_ratio : float
        Depth errors below this ratio cost 0 (paper: 1.03).
    min_thickness : float, metres
        Floor of the per-pixel thickness dividing the 3D overlap.
    phase3_overlap : float
        In phase 3, a selected model of the same kind (object / layout) is
        removed if at least this fraction of the smaller of the two renderings
        overlaps the added model's.
    tol : float
        Minimum cost decrease that counts as an improvement.
    confine : bool
        Keep the selected objects inside the room bounded by the selected
        layout surfaces (:meth:`scenelib.scene.SceneModel.confine_objects`):
        a fitted exemplar's hidden back or bottom that reaches through a wall
        or the floor is compressed onto it. The depth constrains only what the
        camera sees of an object; the selection cost is that of the selected
        models before confinement.
    confine_wall_keep : float
        With ``confine``, a wall or the ceiling the sensor hardly sees (``wall_seen``)
        compresses an object only if it keeps at least this share of its depth along
        the wall's normal; an object it would crush further is left reaching through
        (``confine_objects``' ``wall_min_factor``): such a wall, placed from what shows
        around the furniture in front of it, is then the likelier error. 0 = walls
        always confine (compress, else move the object).
    wall_seen : float
        A wall the observed depth matches (within ``noise_ratio``) on more than this
        share of the pixels where it is the front-most selected model is where the
        depth puts it and confines every object as the floor does.
    wall_touch : float
        With ``confine``, a wall or the ceiling that more than this share of an object's
        observed region points lie on (within 6 cm) or behind does not confine that object
        (``confine_objects``' ``touch``): it was placed at the object's front, the real
        wall is behind. 1 = off.
    snap_walls : float, metres
        After confinement, an object whose hidden back stops at most this far
        short of a wall is extended to it
        (:meth:`scenelib.scene.SceneModel.snap_to_walls`); 0 = off.
    term_weights : (4,) float
        Weights of the (depth, object, region, overlap3d) terms; the paper
        weights them uniformly ("uniform weighting to work at least as well
        as others").
    closure_weight : float
        After the search, each pixel that no selected layout surface covers
        counts this much while unselected layout proposals are added back
        greedily (see ``_close_room``); 1 = the per-pixel scale of the four
        terms, 0 = off.
    see_through : float
        With automatic proposals, an object candidate whose surface lies in front of
        the observed depth (rendered depth × ``see_through_ratio`` < observed) on more
        than this fraction of its rendered pixels with depth is never selected: the
        sensor saw through it. The selection cost's depth term is symmetric and
        saturates at a factor of 2, so a wrong P_object (e.g. a real carpet unlike
        SynthRooms' floors) can pay for a box over open floor. An object that confinement
        or wall contact moves in front of the observation this way is dropped after them
        (``Composition.notes``; the cost terms stay the search's). ≥ 1 = off.
    see_through_ratio : float
        How far in front of the observation (as a depth ratio) a pixel of a candidate
        counts as seen through.
    min_rise : float, metres
        With automatic proposals and a floor height given to :func:`compose`, an object
        candidate whose top rises less than this above the floor, or that has more than
        ``max_below_floor`` of its height under the floor, is never selected: it lies
        in the floor (e.g. a box fitted to points of the floor, its top on them), and
        confinement would lift it into the open room, in front of what the sensor saw
        there. Negative = off.
    max_below_floor : float, share of a candidate's height (see ``min_rise``).
    """

    work_width: int = 160
    depth_weight_init: float = 10.0
    noise_ratio: float = 1.03
    min_thickness: float = 0.02
    phase3_overlap: float = 0.1
    tol: float = 1e-6
    closure_weight: float = 1.0
    term_weights: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    confine: bool = True
    confine_wall_keep: float = 0.6
    wall_seen: float = 0.2
    wall_touch: float = 0.75
    snap_walls: float = 0.25
    see_through: float = 0.5
    see_through_ratio: float = 1.15
    min_rise: float = 0.05
    max_below_floor: float = 0.5

    def __post_init__(self) -> None:
        if not (0.0 < float(self.see_through)) or not np.isfinite(self.see_through):
            raise ValueError(f"see_through must be a fraction > 0 (≥ 1 = off), got {self.see_through!r}")
        if not (float(self.see_through_ratio) >= 1.0) or not np.isfinite(self.see_through_ratio):
            raise ValueError(f"see_through_ratio must be a depth ratio ≥ 1, got {self.see_through_ratio!r}")
        if not 0.0 <= float(self.wall_seen) <= 1.0:
            raise ValueError(f"wall_seen must be a share in [0, 1], got {self.wall_seen!r}")
        if not 0.0 <= float(self.wall_touch) <= 1.0:
            raise ValueError(f"wall_touch must be a share in [0, 1], got {self.wall_touch!r}")
        if not 0.0 <= float(self.confine_wall_keep) <= 1.0:
            raise ValueError(f"confine_wall_keep must be a share in [0, 1], got {self.confine_wall_keep!r}")
        w = tuple(float(x) for x in self.term_weights)
        if len(w) != 4 or not all(np.isfinite(w)) or min(w) < 0:
            raise ValueError(f"term_weights must be 4 non-negative numbers (depth, object, region, overlap3d), "
                             f"got {self.term_weights!r}")
        object.__setattr__(self, "term_weights", w)


def depth_term(rendered: np.ndarray, observed: np.ndarray, noise_ratio: float = 1.03) -> np.ndarray:
    """Per-pixel depth cost of the selection cost, in [0, 1].

    Parameters
    ----------
    rendered : (...) float, rendered depth d̂, metres; 0 or inf = nothing rendered
    observed : (...) float, observed depth I_d, metres; 0 = missing

    Returns
    -------
    cost : (...) float64: ``clip((|log2(d̂/I_d)| - log2 r) / (1 - log2 r), 0, 1)``
        with r = ``noise_ratio``; 1 where nothing is rendered, 0 where the
        observation is missing.

    Notes
    -----
    The paper writes ``clip(log2|d̂ - I_d| - log2(1.03), [0, 1])`` but explains
    that "errors less than 3 % of depth are within noise range" and that only
    depths "within a factor of 2" should be improved, which is a term on the
    log of the *ratio* d̂/I_d. We normalise it so that a ratio ≤ 1.03 costs 0
    and a factor-of-2 error (either way) costs exactly 1 (the literal formula
    would reach 1 only at a factor of 2.06).
    """
    d = np.asarray(rendered, np.float64)
    I = np.asarray(observed, np.float64)
    ln = np.log2(noise_ratio)
    drawn = np.isfinite(d) & (d > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.abs(np.log2(np.where(drawn, d, 1.0) / np.where(I > 0, I, 1.0)))
    c = np.clip((e - ln) / (1.0 - ln), 0.0, 1.0)
    c = np.where(drawn, c, 1.0)
    return np.where(I > 0, c, 0.0)


# --------------------------------------------------------------------------- candidates
@dataclass
class _Model:
    kind: int                                   # 0 layout, 1 object
    index: int                                  # index into layouts / objects
    win: tuple[int, int, int, int] | None       # bbox of the front rendering
    front: np.ndarray | None                    # crop, 0 = miss
    back: np.ndarray | None
    rwin: tuple[int, int, int, int] | None      # bbox of the region mask
    region: np.ndarray | None                   # crop (bool)
    region_id: int = -1
    key: np.ndarray | None = None               # z-test key of the front rendering (0 = miss)
    dt: np.ndarray | None = None                # depth term of its own front rendering (crop of ``win``)
    ot: np.ndarray | None = None                # object term |kind - P_object| (crop of ``win``)
    pix: np.ndarray | None = None               # flat image indices of its rendered pixels (row-major)
    pkey: np.ndarray | None = None              # ``key``, ``dt``, ``ot`` at ``pix``
    pdt: np.ndarray | None = None
    pot: np.ndarray | None = None
    rpix: np.ndarray | None = None              # flat image indices of its region's pixels
    see_through: float = 0.0                    # share of its rendered pixels in front of the observation
    buried: bool = False                        # its top is (about) at or under the floor

    @property
    def box(self):
        """Union of the rendering and region windows."""
        a, b = self.win, self.rwin
        if a is None:
            return b
        if b is None:
            return a
        return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))


def _layout_key(front: np.ndarray, cfg: "CompositionConfig") -> np.ndarray:
    """Z-test key of a layout rendering (0 = miss): its depth times ``noise_ratio``, so that a
    layout surface hides an object only where it is in front of it by more than the sensor
    noise (an object fitted to points on a wall is drawn in front of the wall)."""
    return front * cfg.noise_ratio


def _bbox(m: np.ndarray):
    rows = np.flatnonzero(m.any(1))
    cols = np.flatnonzero(m.any(0))
    if len(rows) == 0:
        return None
    return (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


def _crop(a, w):
    return a[w[0]:w[1], w[2]:w[3]]


def _inter(a, b):
    if a is None or b is None:
        return None
    r0, r1, c0, c1 = max(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), min(a[3], b[3])
    return (r0, r1, c0, c1) if r0 < r1 and c0 < c1 else None


def _stride(camera: Camera, work_width: int) -> int:
    if work_width <= 0 or work_width >= camera.width:
        return 1
    return max(1, int(round(camera.width / work_width)))


@dataclass
class Prepared:
    """Pre-rendered candidates and observations at the working resolution."""

    stride: int
    camera: Camera
    depth: np.ndarray
    p_object: np.ndarray
    models: list[_Model]
    n_layouts: int


def prepare_candidates(depth: np.ndarray, camera: Camera, p_object: np.ndarray,
                       layouts: Sequence[LayoutSurface], objects: Sequence[SceneObject],
                       masks: Sequence[np.ndarray], cfg: CompositionConfig = CompositionConfig()) -> Prepared:
    """Render every layout and object candidate once (front and back depth)."""
    k = _stride(camera, cfg.work_width)
    cam = subsample_camera(camera, k)
    d = subsample(depth, k).astype(np.float64)
    P = subsample(np.asarray(p_object, np.float64), k)
    models: list[_Model] = []
    for i, s in enumerate(layouts):
        v, f = triangulate_surface(s)
        F = ObjectCaster(v, f).cast(np.eye(4), cam).astype(np.float64)
        w = _bbox(F > 0)
        Fc = _crop(F, w) if w else None
        models.append(_Model(0, i, w, Fc, None, None, None, key=None if Fc is None else _layout_key(Fc, cfg)))
    casters: dict = {}
    regions: dict = {}
    for i, (o, m) in enumerate(zip(objects, masks)):
        # one caster per mesh: candidates of one exemplar share it (the vertices' bytes tell stretched copies apart)
        key = (o.exemplar, len(o.vertices), len(o.faces), hash(np.ascontiguousarray(o.vertices).tobytes()))
        if not o.exemplar or key not in casters:
            casters[key] = ObjectCaster(o.vertices, o.faces)
        cs = casters[key]
        T = o.object_to_camera
        w = cs.window_of(T, cam)
        F = B = None
        if w is not None:
            F = cs.cast(T, cam, w).astype(np.float64)
            B = cs.cast(T, cam, w, back=True).astype(np.float64)
            B = np.where(F > 0, np.maximum(B, F), 0)
            w2 = _bbox(F > 0)
            if w2 is None:
                w, F, B = None, None, None
            else:
                F, B = _crop(F, w2), _crop(B, w2)
                w = (w[0] + w2[0], w[0] + w2[1], w[2] + w2[2], w[2] + w2[3])
        if id(m) not in regions:             # candidates of one region share its mask
            rm = subsample(m, k).astype(bool)
            rw = _bbox(rm)
            regions[id(m)] = (rw, _crop(rm, rw) if rw else None)
        rw, rc = regions[id(m)]
        models.append(_Model(1, i, w, F, B, rw, rc, int(o.source_region), key=F))
    W = d.shape[1]
    for m in models:
        if m.win is not None:
            m.dt = depth_term(m.front, _crop(d, m.win), cfg.noise_ratio)
            m.ot = np.abs(float(m.kind) - _crop(P, m.win))
            rr, cc = np.nonzero(m.key > 0)
            m.pix = (rr + m.win[0]) * W + cc + m.win[2]
            m.pkey, m.pdt, m.pot = m.key[rr, cc], m.dt[rr, cc], m.ot[rr, cc]
            if m.kind == 1:
                obs = _crop(d, m.win)[rr, cc]
                seen = obs > 0
                if seen.any():
                    m.see_through = float(np.mean(m.front[rr, cc][seen] * cfg.see_through_ratio < obs[seen]))
        if m.rwin is not None:
            rr, cc = np.nonzero(m.region)
            m.rpix = (rr + m.rwin[0]) * W + cc + m.rwin[2]
    return Prepared(k, cam, d, P, models, len(layouts))


# --------------------------------------------------------------------------- cost from scratch
def _pair_overlap(a: _Model, b: _Model, min_thickness: float) -> float:
    """Σ_j overlap of the depth intervals [front, back] of two objects / min thickness."""
    if a.kind != 1 or b.kind != 1:
        return 0.0
    w = _inter(a.win, b.win)
    if w is None:
        return 0.0

    def sub(m: _Model, arr):
        return arr[w[0] - m.win[0]:w[1] - m.win[0], w[2] - m.win[2]:w[3] - m.win[2]]

    Fa, Ba, Fb, Bb = sub(a, a.front), sub(a, a.back), sub(b, b.front), sub(b, b.back)
    both = (Fa > 0) & (Fb > 0)
    if not both.any():
        return 0.0
    ov = np.minimum(Ba, Bb) - np.maximum(Fa, Fb)
    thick = np.maximum(np.minimum(Ba - Fa, Bb - Fb), min_thickness)
    return float(np.clip(ov / thick, 0, 1)[both].sum())


def selection_cost(prep: Prepared, selected: Sequence[int], cfg: CompositionConfig = CompositionConfig(),
                   ) -> np.ndarray:
    """The four selection-cost terms of a selection, composited from scratch.

    Parameters
    ----------
    prep : Prepared
    selected : model indices (layouts first, then objects, as in ``prep.models``)

    Returns
    -------
    terms : (4,) float64, (depth, object, region, overlap3d), sums over
        working-resolution pixels
    """
    h, w = prep.depth.shape
    Z = np.full((h, w), np.inf)     # z-test keys
    D = np.full((h, w), np.inf)     # rendered depth
    obj = np.zeros((h, w), bool)
    C = np.zeros((h, w), np.int64)
    sel = list(selected)
    for i in sel:
        m = prep.models[i]
        if m.win is not None:
            Zw = _crop(Z, m.win)
            closer = (m.key > 0) & (m.key < Zw)
            Zw[closer] = m.key[closer]
            _crop(D, m.win)[closer] = m.front[closer]
            _crop(obj, m.win)[closer] = m.kind == 1
        if m.kind == 1 and m.rwin is not None:
            _crop(C, m.rwin)[m.region] += 1
    t_depth = depth_term(D, prep.depth, cfg.noise_ratio).sum()
    t_obj = np.abs(obj - prep.p_object).sum()
    t_reg = np.maximum(C - 1, 0).sum()
    t_ov = sum(_pair_overlap(prep.models[a], prep.models[b], cfg.min_thickness)
               for x, a in enumerate(sel) for b in sel[x + 1:])
    return np.array([t_depth, t_obj, float(t_reg), t_ov])


# --------------------------------------------------------------------------- incremental state
def _concat(per_model, dtypes):
    """Offsets (N + 1,) and the concatenation of each of the models' parallel arrays (None: no entries)."""
    n = [0 if a is None else len(a[0]) for a in per_model]
    off = np.concatenate([[0], np.cumsum(n)]).astype(np.int64)
    cols = tuple(np.concatenate([np.zeros(0, dt)] + [np.asarray(a[j], dt) for a in per_model if a is not None])
                 for j, dt in enumerate(dtypes))
    return off, cols


class _State:
    """A selection with its composited maps, terms and cached move deltas.

    Besides the z-buffer (``Z`` keys, ``O`` owner) it keeps the per-pixel
    depth and object terms of the composite (``DT``, ``OT``); every candidate
    carries its own per-pixel terms (``_Model.dt`` / ``ot``, computed once), so
    the delta of adding a candidate is a masked difference over the pixels its
    rendering wins, and removing one re-composites only the pixels it owned.
    """

    def __init__(self, prep: Prepared, cfg: CompositionConfig):
        self.prep, self.cfg = prep, cfg
        n = len(prep.models)
        h, w = prep.depth.shape
        # flat (row-major) per-pixel maps of the composite
        self.Z = np.full(h * w, np.inf)                 # z-test keys
        self.O = np.full(h * w, -1, np.int64)           # owner (model index, -1 = nothing rendered)
        self.DT = (prep.depth > 0).astype(np.float64).ravel()  # depth term (nothing rendered: 1)
        self.OT = prep.p_object.astype(np.float64).ravel()     # object term (not object: P)
        self.C = np.zeros(h * w, np.int64)              # regions of selected objects covering the pixel
        self.sel = np.zeros(n, bool)
        self.is_obj = np.array([m.kind == 1 for m in prep.models], bool)
        self.terms = np.array([float((prep.depth > 0).sum()), float(prep.p_object.sum()), 0.0, 0.0])
        self.ov = np.zeros(n)                    # Σ over selected objects of pair overlap
        self.cache = np.full((n, 4), np.nan)     # delta of toggling each model (w/o overlap)
        B = np.array([m.box if m.box is not None else (0, 0, 0, 0) for m in prep.models], np.int64).reshape(n, 4)
        self.touch = ((np.maximum(B[:, None, 0], B[None, :, 0]) < np.minimum(B[:, None, 1], B[None, :, 1]))
                      & (np.maximum(B[:, None, 2], B[None, :, 2]) < np.minimum(B[:, None, 3], B[None, :, 3])))
        self._pairs: dict = {}
        self._ovrow: dict = {}                   # model -> (objects it touches, their pair overlaps)
        # every model's rendered pixels (and its object region's) concatenated, for the compiled add deltas
        ms = prep.models
        self._poff, (self._pix, self._pkey, self._pdt, self._pot) = _concat(
            [None if m.pix is None else (m.pix, m.pkey, m.pdt, m.pot) for m in ms],
            (np.int64, np.float64, np.float64, np.float64))
        self._roff, (self._rpix,) = _concat(
            [(m.rpix,) if m.kind == 1 and m.rpix is not None else None for m in ms], (np.int64,))

    def copy(self) -> "_State":
        s = object.__new__(_State)
        s.__dict__.update(self.__dict__)
        for k in ("Z", "O", "DT", "OT", "C", "sel", "terms", "ov", "cache"):
            setattr(s, k, getattr(self, k).copy())
        return s

    def pair(self, a: int, b: int) -> float:
        key = (min(a, b), max(a, b))
        if key not in self._pairs:
            self._pairs[key] = _pair_overlap(self.prep.models[a], self.prep.models[b], self.cfg.min_thickness)
        return self._pairs[key]

    def cost(self, weights) -> float:
        return float(self.terms @ weights)

    # --- deltas
    def _front_without(self, c: int, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Composite z-key / owner / depth term / object term at flat pixels ``p`` of the selection minus c."""
        Z = np.full(len(p), np.inf)
        O = np.full(len(p), -1, np.int64)
        DT = (self.prep.depth.ravel()[p] > 0).astype(np.float64)
        OT = self.prep.p_object.ravel()[p]
        r, q = np.divmod(p, self.prep.depth.shape[1])
        for j in np.flatnonzero(self.sel & self.touch[c]):
            if j == c:
                continue
            m = self.prep.models[j]
            if m.win is None:
                continue
            w = m.win
            ii = np.flatnonzero((r >= w[0]) & (r < w[1]) & (q >= w[2]) & (q < w[3]))
            if len(ii) == 0:
                continue
            rr, qq = r[ii] - w[0], q[ii] - w[2]
            K = m.key[rr, qq]
            closer = (K > 0) & (K < Z[ii])
            k = ii[closer]
            Z[k] = K[closer]
            O[k] = j
            DT[k] = m.dt[rr[closer], qq[closer]]
            OT[k] = m.ot[rr[closer], qq[closer]]
        return Z, O, DT, OT

    def _toggle(self, c: int, apply: bool) -> np.ndarray:
        m = self.prep.models[c]
        delta = np.zeros(4)
        adding = not self.sel[c]
        if m.pix is not None and len(m.pix):
            if adding:
                ch = m.pkey < self.Z[m.pix]
                p = m.pix[ch]
                if len(p):
                    newZ, newO, newDT, newOT = m.pkey[ch], c, m.pdt[ch], m.pot[ch]
            else:
                p = m.pix[self.O[m.pix] == c]
                if len(p):
                    newZ, newO, newDT, newOT = self._front_without(c, p)
            if len(p):
                delta[0] = (newDT - self.DT[p]).sum()
                delta[1] = (newOT - self.OT[p]).sum()
                if apply:
                    self.Z[p] = newZ
                    self.O[p] = newO
                    self.DT[p] = newDT
                    self.OT[p] = newOT
        if m.kind == 1 and m.rpix is not None:
            Cr = self.C[m.rpix]
            if adding:
                delta[2] = float((Cr >= 1).sum())
                if apply:
                    self.C[m.rpix] += 1
            else:
                delta[2] = -float((Cr >= 2).sum())
                if apply:
                    self.C[m.rpix] -= 1
        return delta

    def _fill(self, todo: np.ndarray) -> None:
        """Cache the toggle deltas of models ``todo``: additions in one compiled pass
        (:func:`scenelib.kernels.add_deltas`, the same terms as :meth:`_toggle`), removals one by one."""
        adds = todo[~self.sel[todo]]
        if len(adds):
            out = np.empty((len(adds), 4))
            kernels.add_deltas(adds.astype(np.int64), self._poff, self._pix, self._pkey, self._pdt, self._pot,
                               self._roff, self._rpix, self.Z, self.DT, self.OT, self.C, out)
            self.cache[adds] = out
        for c in todo[self.sel[todo]]:
            self.cache[c] = self._toggle(int(c), apply=False)

    def delta(self, c: int) -> np.ndarray:
        """Terms change of toggling model c (adding if unselected, else removing)."""
        if np.isnan(self.cache[c, 0]):
            self._fill(np.array([c], np.int64))
        d = self.cache[c].copy()
        d[3] = self.ov[c] if not self.sel[c] else -self.ov[c]
        return d

    def gains(self, cand: np.ndarray, weights) -> np.ndarray:
        """Weighted cost change of toggling each of ``cand`` (``delta(c) @ weights`` for all)."""
        self._fill(cand[np.isnan(self.cache[cand, 0])])
        D = self.cache[cand].copy()
        D[:, 3] = np.where(self.sel[cand], -self.ov[cand], self.ov[cand])
        return D @ np.asarray(weights, np.float64)

    def toggle(self, c: int) -> None:
        d = self.delta(c)
        self._toggle(c, apply=True)
        self.terms += d
        adding = not self.sel[c]
        self.sel[c] = adding
        touched = self.touch[c]
        self.cache[touched] = np.nan
        if self.is_obj[c]:
            row = self._ovrow.get(c)
            if row is None:
                idx = np.flatnonzero(touched & self.is_obj)
                idx = idx[idx != c]
                row = (idx, np.array([self.pair(c, int(j)) for j in idx], np.float64))
                self._ovrow[c] = row
            self.ov[row[0]] += (1.0 if adding else -1.0) * row[1]


# --------------------------------------------------------------------------- search
def _greedy(st: _State, weights, allowed: np.ndarray, *, remove: bool, second: set | None = None) -> _State:
    """Apply the best improving toggle until none improves the weighted cost."""
    while True:
        cand = np.flatnonzero(allowed & ~st.sel)
        if remove:
            cand = np.concatenate([cand, np.flatnonzero(st.sel)])
        if len(cand) == 0:
            return st
        gains = st.gains(cand, weights)
        order = np.argsort(gains, kind="stable")
        best = int(cand[order[0]])
        if second is not None:
            adds = [int(cand[o]) for o in order if not st.sel[cand[o]]]
            if len(adds) >= 2 and adds[0] == best:
                second.add(adds[1])
        if gains[order[0]] >= -st.cfg.tol:
            return st
        st.toggle(best)


def _render_overlap(a: _Model, b: _Model) -> float:
    """Fraction of the smaller rendering covered by both."""
    w = _inter(a.win, b.win)
    if w is None:
        return 0.0
    Fa = a.front[w[0] - a.win[0]:w[1] - a.win[0], w[2] - a.win[2]:w[3] - a.win[2]] > 0
    Fb = b.front[w[0] - b.win[0]:w[1] - b.win[0], w[2] - b.win[2]:w[3] - b.win[2]] > 0
    small = min((a.front > 0).sum(), (b.front > 0).sum())
    return float((Fa & Fb).sum()) / max(small, 1)


def _search_auto(st: _State, cfg: CompositionConfig) -> _State:
    unweighted = np.asarray(cfg.term_weights, np.float64)
    w1 = unweighted * np.array([cfg.depth_weight_init, 1.0, 1.0, 1.0])
    models = st.prep.models
    allowed = np.array([m.kind == 0 or (m.see_through <= cfg.see_through and not m.buried) for m in models], bool)
    second: set = set()
    st = _greedy(st, w1, allowed, remove=False, second=second)                    # phase 1
    st = _greedy(st, unweighted, allowed, remove=True, second=second)             # phase 2
    sel_regions = {models[i].region_id for i in np.flatnonzero(st.sel) if models[i].kind == 1}
    subset = [i for i, m in enumerate(models) if not st.sel[i] and allowed[i] and
              (m.kind == 0 or m.region_id in sel_regions or i in second)]
    for c in subset:                                                               # phase 3
        if st.sel[c] or models[c].win is None:
            continue
        trial = st.copy()
        trial.toggle(c)
        for j in np.flatnonzero(trial.sel & trial.touch[c]):
            if j != c and models[j].kind == models[c].kind and models[j].win is not None \
                    and _render_overlap(models[c], models[j]) >= cfg.phase3_overlap:
                trial.toggle(j)
        trial = _greedy(trial, unweighted, allowed, remove=True)
        if trial.cost(unweighted) < st.cost(unweighted) - cfg.tol:
            st = trial
    return st


def _close_room(st: _State, cfg: CompositionConfig) -> _State:
    """Add back the layout surfaces that close the room for less than they cost.

    The selection cost sees only the front-most rendering: a layout surface
    hidden behind the selected objects costs nothing and explains nothing, and
    one that explains nothing the objects do not, but crosses a few pixels of
    observed free space at its edge, costs a little. Dropping it leaves the
    room open behind the objects. This pass treats every pixel that no
    selected layout surface covers (the layout rendered alone) as costing
    ``closure_weight`` and greedily adds the surface with the largest net
    decrease, ``delta cost - closure_weight * (open pixels it covers)``, while
    that is negative or zero. A surface covering only pixels other selected
    surfaces already cover (a second wall in front of the chosen one) is never
    added here.
    """
    ones = np.asarray(cfg.term_weights, np.float64)
    prep = st.prep
    covered = np.zeros(prep.depth.shape, bool)       # pixels some selected layout surface covers
    for c in np.flatnonzero(st.sel[:prep.n_layouts]):
        m = prep.models[c]
        if m.win is not None:
            _crop(covered, m.win)[m.front > 0] = True
    while True:
        best, best_gain = -1, cfg.tol
        for c in range(prep.n_layouts):
            m = prep.models[c]
            if st.sel[c] or m.win is None:
                continue
            opened = int(((m.front > 0) & ~_crop(covered, m.win)).sum())
            if opened == 0:
                continue
            gain = float(st.delta(c) @ ones) - cfg.closure_weight * opened
            if gain <= best_gain:
                best, best_gain = c, gain
        if best < 0:
            return st
        st.toggle(best)
        m = prep.models[best]
        _crop(covered, m.win)[m.front > 0] = True


def _search_annotated(st: _State, cfg: CompositionConfig) -> _State:
    """Greedy search with exactly one object per region; layouts free."""
    models = st.prep.models
    ones = np.asarray(cfg.term_weights, np.float64)
    regions: dict[int, list[int]] = {}
    for i, m in enumerate(models):
        if m.kind == 1:
            regions.setdefault(m.region_id, []).append(i)
    chosen: dict[int, int] = {}
    layouts = [i for i, m in enumerate(models) if m.kind == 0]
    while True:
        moves = []  # (gain, kind, args)
        for i in layouts:
            moves.append((st.delta(i) @ ones, "layout", i))
        for r, ms in regions.items():
            if r not in chosen:
                for i in ms:
                    moves.append((st.delta(i) @ ones, "assign", (r, i)))
            else:
                cur = chosen[r]
                for i in ms:
                    if i == cur:
                        continue
                    trial = st.copy()
                    trial.toggle(cur)
                    moves.append((trial.delta(i) @ ones + st.delta(cur) @ ones, "swap", (r, cur, i)))
        if not moves:
            return st
        improving = [m for m in moves if m[0] < -cfg.tol]
        forced = [m for m in moves if m[1] == "assign"]
        pick = min(improving, key=lambda m: m[0]) if improving else (min(forced, key=lambda m: m[0]) if forced else None)
        if pick is None:
            return st
        _, what, args = pick
        if what == "layout":
            st.toggle(args)
        elif what == "assign":
            st.toggle(args[1])
            chosen[args[0]] = args[1]
        else:
            st.toggle(args[1])
            st.toggle(args[2])
            chosen[args[0]] = args[2]


def _region_points(prep: Prepared, i: int) -> np.ndarray | None:
    """Camera-frame points of the observed depth in model i's region (working resolution)."""
    m = prep.models[i]
    if m.rwin is None:
        return None
    d = _crop(prep.depth, m.rwin)
    ok = m.region & (d > 0)
    return prep.camera.rays(m.rwin)[ok].astype(np.float64) * d[ok][:, None]


# --------------------------------------------------------------------------- result
@dataclass
class Composition:
    """The selected scene and its cost.

    Attributes
    ----------
    scene : SceneModel (selected layouts and objects; object ids 0..n-1)
    selected_layouts : (L,) int64, indices into the input layouts
    selected_objects : (K,) int64, indices into the input candidates
    terms : dict name -> float, the four unweighted selection-cost terms
        (sums over working-resolution pixels) and ``total``
    stride : int, working-resolution subsampling used
    notes : list of str, what confining the objects to the room changed
    """

    scene: SceneModel
    selected_layouts: np.ndarray
    selected_objects: np.ndarray
    terms: dict = field(default_factory=dict)
    stride: int = 1
    notes: list = field(default_factory=list)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"selected_layouts": np.asarray(self.selected_layouts, np.int64),
                 "selected_objects": np.asarray(self.selected_objects, np.int64)},
                {"scene": self.scene.to_dict(), "terms": {k: float(v) for k, v in self.terms.items()},
                 "stride": int(self.stride), "notes": list(self.notes), "format": "scene3d.composition/1"})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "Composition":
        return cls(SceneModel.from_dict(attrs["scene"]), np.asarray(arrays["selected_layouts"], np.int64),
                   np.asarray(arrays["selected_objects"], np.int64), dict(attrs.get("terms", {})),
                   int(attrs.get("stride", 1)), list(attrs.get("notes", [])))


def _wall_hidden(st: _State, c: int, cfg: CompositionConfig) -> bool:
    """Whether the sensor leaves layout model ``c``'s position open: of the working pixels where
    it is the front-most selected model (and depth was observed), at most ``wall_seen`` observe
    it within ``noise_ratio``. (P_object cannot tell a wall placed at furniture fronts from a
    real wall: the SynthRooms-trained classifier gives real walls 0.6-0.8.)"""
    m = st.prep.models[c]
    if m.win is None:
        return True
    h, w = st.prep.depth.shape
    r0, r1, c0, c1 = m.win
    obs = st.prep.depth[r0:r1, c0:c1]
    f = m.front
    own = (st.O.reshape(h, w)[r0:r1, c0:c1] == c) & (f > 0) & (obs > 0)
    seen = own & (np.maximum(obs, f) <= cfg.noise_ratio * np.minimum(obs, f))
    return int(seen.sum()) <= cfg.wall_seen * int(own.sum())


def _see_through_share(o: SceneObject, prep: Prepared, cfg: CompositionConfig) -> float:
    """Share of an object's rendered working-resolution pixels with depth where it lies in front of
    the observed depth by more than ``cfg.see_through_ratio``."""
    F = ObjectCaster(o.vertices, o.faces).cast(o.object_to_camera, prep.camera).astype(np.float64)
    seen = (F > 0) & (prep.depth > 0)
    return float(np.mean(F[seen] * cfg.see_through_ratio < prep.depth[seen])) if seen.any() else 0.0


def _drop_seen_through(scene: SceneModel, obj_idx: np.ndarray, prep: Prepared, cfg: CompositionConfig,
                       notes: list[str]) -> tuple[SceneModel, np.ndarray]:
    """Drop the objects that confinement or wall contact moved in front of what the sensor saw
    (the search saw them before; e.g. a fit half under the floor, lifted onto it)."""
    keep = []
    for k, o in enumerate(scene.objects):
        share = _see_through_share(o, prep, cfg)
        if share > cfg.see_through:
            notes.append(f"object {k} ({o.category}) dropped: after confinement the sensor sees through "
                         f"{share:.0%} of it")
        else:
            keep.append(k)
    if len(keep) == len(scene.objects):
        return scene, obj_idx
    objs = [scene.objects[k] for k in keep]
    for j, o in enumerate(objs):
        o.id = j
    return SceneModel(scene.camera, scene.room_from_camera, scene.layouts, objs), np.asarray(obj_idx)[keep]


def compose(depth: np.ndarray, camera: Camera, p_object: np.ndarray, layouts: Sequence[LayoutSurface],
            candidates: Sequence[tuple[SceneObject, np.ndarray]], cfg: CompositionConfig = CompositionConfig(),
            *, room_from_camera: np.ndarray | None = None, mode: str = "auto",
            floor_y: float | None = None) -> Composition:
    """Select layout surfaces and object models minimising the selection cost.

    Parameters
    ----------
    depth : (H, W) float32, observed depth, metres, 0 = missing
    camera : Camera
    p_object : (H, W) float in [0, 1], per-pixel P_object
    layouts : list of LayoutSurface, the layout proposals (camera frame)
    candidates : list of (SceneObject, (H, W) bool region mask); objects
        fitted to the same region should share ``source_region``
    cfg : CompositionConfig
    room_from_camera : (3, 3), optional, stored in the returned scene
    mode : {"auto", "annotated"}; "annotated" selects exactly one object per
        ``source_region``
    floor_y : float, optional, the floor's height in the room frame (camera at 0,
        y up; with ``room_from_camera``): candidates whose top rises less than
        ``cfg.min_rise`` above it are not selected (auto mode). NaN / None: unknown.

    Returns
    -------
    Composition

    Notes
    -----
    ``selectionCost = Σ_j depth_term(d̂_j, I_j) + Σ_j |isObject_j - P_object_j|
    + Σ_j max(Σ_i y_i r_i(j) - 1, 0) + Σ_{i<k} y_i y_k overlap3d(i, k)``
    (paper eq. 3; see :func:`depth_term`). ``overlap3d`` sums, over pixels
    rendered by both objects, the length of the intersection of their
    [front, back] depth intervals divided by the thinner interval (floored at
    ``min_thickness``), so it is a per-pixel cost in [0, 1] like the others.
    Layout surfaces are selectable like objects (``y_i`` for layouts too), have
    no region and no volume. After the search, dropped layout proposals that
    close the room behind the objects for less than ``closure_weight`` per
    covered open pixel are added back (``_close_room``): the cost alone is
    blind to a surface hidden behind objects and would leave the room open. In phase 3, "models whose renderings overlap"
    are taken among models of the same kind as the added one (an object does
    not evict the wall behind it). Pixels where nothing is rendered cost 1 in
    the depth term and count as "not object".

    Finally, with ``cfg.confine``, the scene's objects are confined to the
    room (``Composition.notes`` lists the changes), each with the observed
    depth of its region as evidence (a surface never cuts what was observed
    of the object, see :meth:`SceneModel.confine_objects`); calling
    :meth:`SceneModel.confine_objects` again on the result changes nothing.

    Compositing puts objects in the room: a layout surface hides an object
    only where it is in front of it by more than the sensor noise (its depth
    times ``noise_ratio`` is still smaller than the object's). An object
    fitted to points on a wall lies partly "behind" the wall plane by noise;
    with a plain z-buffer the wall would hide half of it, so selecting the wall
    would raise the object term and the wall, whose depth the object already
    explains, would be dropped from the scene (and from the layout).
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.shape != camera.shape or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be {camera.shape} float metres, got {depth.shape} {depth.dtype}")
    P = np.asarray(p_object, np.float64)
    if P.shape != depth.shape or not np.isfinite(P).all() or P.min() < 0 or P.max() > 1:
        raise ValueError(f"p_object must be {depth.shape} floats in [0, 1], got {P.shape}")
    if mode not in ("auto", "annotated"):
        raise ValueError(f"mode must be 'auto' or 'annotated', got {mode!r}")
    objects = [c[0] for c in candidates]
    masks = [np.asarray(c[1], bool) for c in candidates]
    for i, m in enumerate(masks):
        if m.shape != depth.shape:
            raise ValueError(f"candidate {i}: region mask must be {depth.shape}, got {m.shape}")
    prep = prepare_candidates(depth, camera, P, layouts, objects, masks, cfg)
    if floor_y is not None and np.isfinite(floor_y) and room_from_camera is not None and cfg.min_rise >= 0:
        up = np.asarray(room_from_camera, np.float64)[1]
        for m in prep.models:
            if m.kind == 1:
                y = objects[m.index].camera_vertices() @ up
                lo, hi = float(y.min()), float(y.max())
                m.buried = hi < floor_y + cfg.min_rise or floor_y - lo > cfg.max_below_floor * max(hi - lo, 1e-9)
    st = _State(prep, cfg)
    st = _search_annotated(st, cfg) if mode == "annotated" else _search_auto(st, cfg)
    if cfg.closure_weight > 0:
        st = _close_room(st, cfg)
    sel = np.flatnonzero(st.sel)
    lay_idx = np.array([prep.models[i].index for i in sel if prep.models[i].kind == 0], np.int64)
    obj_idx = np.array([prep.models[i].index for i in sel if prep.models[i].kind == 1], np.int64)
    out_objects = []
    for k, i in enumerate(obj_idx):
        o = objects[i]
        out_objects.append(SceneObject(o.vertices, o.faces, o.object_to_camera, o.category, o.exemplar,
                                       id=k, score=o.score, source_region=o.source_region))
    R = np.eye(3) if room_from_camera is None else np.asarray(room_from_camera, np.float64)
    scene = SceneModel(camera, R, [layouts[i] for i in lay_idx], out_objects)
    # the depth constrains what the camera sees of an object, not its hidden back or bottom
    evidence = [_region_points(prep, prep.n_layouts + int(i)) for i in obj_idx]
    notes = []
    if cfg.confine:
        placed = [not _wall_hidden(st, int(c), cfg) for c in lay_idx]
        notes = scene.confine_objects(evidence=evidence, wall_min_factor=cfg.confine_wall_keep, placed=placed,
                                      touch=cfg.wall_touch)
    if cfg.snap_walls > 0:
        notes += scene.snap_to_walls(cfg.snap_walls, evidence=evidence)
    if mode == "auto" and cfg.see_through < 1 and scene.objects:
        scene, obj_idx = _drop_seen_through(scene, obj_idx, prep, cfg, notes)
    terms = dict(zip(TERM_NAMES, (float(x) for x in st.terms)))
    terms["total"] = float(st.terms.sum())
    return Composition(scene, lay_idx, obj_idx, terms, prep.stride, notes)
