"""Layout classes and the settings of the layout proposals (paper §3.2).

:data:`FAMILIES` ties each layout class (label 1..5, the names of
:data:`scenelib.scene.LAYOUT_NAMES`) to the room axis its planes are
perpendicular to and the side of the camera they lie on;
:class:`LayoutConfig` holds every setting of the stage, the paper's values
where it gives one.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FAMILIES", "LayoutConfig"]


#: label -> (room axis, sign of the offset)
FAMILIES = {1: (1, -1), 2: (1, +1), 3: (0, -1), 4: (0, +1), 5: (2, -1)}


@dataclass(frozen=True)
class LayoutConfig:
    """Layout-proposal settings; defaults are the paper's values where it gives one.

    Parameters
    ----------
    sigma_p : float
        σp of the point-to-plane term; the distance is divided by the
        distance to the point (relative, unitless). Paper: 0.025.
    sigma_n : float
        σn of the normal-angle term, radians. Paper: 0.0799.
    behind_frac : float
        f6 counts points behind the plane by at least this fraction of the
        plane depth. Paper: 3 %.
    nms_dist : float
        Non-maximum suppression radius, metres. Paper: 0.15 m.
    score_threshold : float
        Planes with an SVM score above it are kept.
    cutout_frac : float
        Pixels at least this fraction of the plane depth behind the plane
        are evidence of an opening. Paper: 5 %.
    scan_step : float
        Offset step of the plane scan, metres.
    min_offset, max_offset : float
        Scanned |offset| range from the camera, metres.
    min_support : float
        Candidate planes need at least this f1 (fraction of valid points).
    extent_tol : float
        A crossing plane within this distance inside a plane's observed
        support still bounds it (metres).
    extent_margin : float
        Unbounded sides end this far beyond all observed points (metres).
    extent_rule : {"half_spaces", "any"}
        Which crossing planes may bound a side: ``"half_spaces"`` — the room
        is the intersection of the planes' inner half-spaces, so a plane
        facing +b (floor, left wall, front wall) bounds others only from
        below along b and one facing −b (ceiling, right wall) only from
        above; ``"any"`` — any perpendicular plane on either side.
    min_cutout_pixels : int
        Minimum connected component size (working pixels) of a cut-out.
    min_cutout_area : float
        Minimum cut-out rectangle area, m².
    match_dist : float
        Training: a candidate within this distance of a ground-truth plane of
        its class is a positive (metres).
    drop_rule : {"consistency", "open_fraction"}
        How kept planes that are no room boundary (object faces, planes that
        would hide the true wall) are removed after NMS and the threshold (not
        in the paper, whose scene composition chooses among proposals later;
        here the layout is also scored alone). ``"consistency"`` (default):
        drop planes, the one whose removal helps most first, while the whole
        layout's :func:`layout_consistency_cost` against the observed depth
        falls by more than ``consistency_min_gain``; ``"open_fraction"``: drop
        the plane through which the largest fraction of the observed pixels it
        covers are seen (≥ ``cutout_frac`` behind it) while that fraction
        exceeds ``max_open_fraction``.
    max_open_fraction : float
        Threshold of the ``"open_fraction"`` rule.
    consistency_tau : float
        Truncation of the relative depth disagreement in
        :func:`layout_consistency_cost` (and the cost of a seen-through or
        uncovered pixel).
    consistency_min_gain : float
        Smallest decrease of the cost for which a plane is dropped.
    close_room : bool
        Close the room on every side (not in the paper, whose later scene
        composition chooses among proposals; here the layout is scored
        alone): the farthest candidate of each class with f1 ≥
        ``close_min_support`` and f6 ≤ ``close_max_behind`` (nothing seen
        behind it, as for a room boundary) is added unless a kept plane of
        that class lies as far (beyond a kept plane it needs f1 ≥
        ``close_min_support_beyond``); a missing floor falls back to the prior's most
        likely floor height, or the lowest observed point (0.5th percentile) if that lies lower.
    fill_gaps : bool
        Guarantee closure where depth is observed (not in the paper; see
        :func:`fill_gaps`): every connected component (≥ ``fill_min_pixels``
        working pixels) of observed pixels that no surface covers — mostly
        what a cut-out reveals beyond the room box of the kept planes, e.g.
        an alcove — gets a backing surface of the room-axis family its
        normals agree with, at the median offset of its points, spanning the
        component's points (projected onto it along the viewing rays)
        ``fill_margin`` metres wider on every side. With
        ``fill_split_families`` the gap pixels facing one family (within 3 σn)
        first get one surface per connected set (an alcove seen through a
        cut-out shows a floor and two walls; sets are opened with a 3×3
        square and must be planar, so the thin lines of normals along depth
        jumps are not taken for surfaces), the rest as above. A room has one
        floor and one ceiling: a horizontal gap surface at the floor's
        (ceiling's) height within ``nms_dist`` widens that surface instead of
        adding one; one at another height is an object's top (a desk, a shelf)
        or underside and gets no layout surface.
    without_frame : {"assumed", "empty"}
        Without a Manhattan frame (the normals show no two orthogonal plane
        directions, e.g. a frame filled by one shelf front): ``"assumed"``
        scans the planes in the assumed frame pre-processing fell back to (the
        gravity prior's, else the level camera's) and says so in ``message``;
        ``"empty"`` proposes no layout.
    range_margin : float
        No surface lies entirely farther from the camera than the observed
        depth range (99.5th percentile of the point distances) plus this
        margin (metres); gap surfaces are clipped to the observed points'
        room-frame box widened by it.
    """

    sigma_p: float = 0.025
    sigma_n: float = 0.0799
    behind_frac: float = 0.03
    nms_dist: float = 0.15
    score_threshold: float = 0.0
    cutout_frac: float = 0.05
    scan_step: float = 0.01
    min_offset: float = 0.2
    max_offset: float = 12.0
    min_support: float = 0.002
    extent_tol: float = 0.25
    extent_margin: float = 0.3
    min_cutout_pixels: int = 6
    min_cutout_area: float = 0.03
    match_dist: float = 0.10
    max_open_fraction: float = 0.6
    drop_rule: str = "consistency"
    consistency_tau: float = 0.1
    consistency_min_gain: float = 1e-4
    extent_rule: str = "half_spaces"
    close_room: bool = True
    close_min_support: float = 0.004
    close_max_behind: float = 0.02
    close_min_support_beyond: float = 0.004
    fill_gaps: bool = True
    fill_min_pixels: int = 6
    fill_margin: float = 0.05
    fill_split_families: bool = True
    without_frame: str = "assumed"
    range_margin: float = 0.5
