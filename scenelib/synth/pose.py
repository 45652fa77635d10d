"""Hand-held Kinect camera poses for SynthRooms (world frame, y up)."""

from __future__ import annotations

import numpy as np

from .room import Room

__all__ = ["camera_rotation", "sample_pose", "sample_pitch_deg", "wall_label", "NYU_PITCH_SKEWNORM",
           "NYU_PITCH_RANGE_DEG", "ROLL_SD_DEG", "ROLL_MAX_DEG"]

#: Skew-normal fit ``(shape a, loc, scale)`` in degrees of the camera pitch
#: (elevation of the optical axis, negative = looking down) of NYU v2's 1449
#: real gravity-alignment rotations (``camera_rotations_NYU.txt``; maximum
#: likelihood, scipy.stats.skewnorm.fit). Fit percentiles 5/25/50/75/95 % =
#: −18.5/−11.9/−7.8/−4.1/+0.8°, data = −18.7/−11.9/−8.0/−4.1/+1.0°
#: (mean −8.2°, sd 5.9°).
NYU_PITCH_SKEWNORM = (-1.680, -2.681, 8.052)
#: Truncation of the pitch draw: the observed NYU extremes (−28.1°, +6.8°).
NYU_PITCH_RANGE_DEG = (-28.0, 7.0)
#: Hand-held roll: normal with this sd (degrees), truncated at ±ROLL_MAX_DEG.
#: NYU's rotations have |roll| < 0.4° for 90 % of images (the sensor is held
#: level); SynthRooms keeps a slightly looser hand-held roll.
ROLL_SD_DEG = 1.0
#: Half the horizontal field of view of NYU's Kinect (640 px, fx 518.9: 31.7°), rounded up.
_HALF_HFOV_DEG = 32.0
ROLL_MAX_DEG = 2.5


def _truncated(draw, lo: float, hi: float, rng: np.random.Generator) -> float:
    for _ in range(1000):
        x = float(draw(rng))
        if lo <= x <= hi:
            return x
    return float(np.clip(x, lo, hi))  # pragma: no cover - the bounds hold >99 % of the mass


def sample_pitch_deg(rng: np.random.Generator, *, skewnorm: tuple[float, float, float] = NYU_PITCH_SKEWNORM,
                     bounds: tuple[float, float] = NYU_PITCH_RANGE_DEG) -> float:
    """One camera pitch (degrees, negative looks down) from NYU's fitted distribution.

    A skew-normal ``(a, loc, scale)`` drawn as ``loc + scale·(δ|u0| + √(1−δ²) u1)``
    with ``δ = a/√(1+a²)`` and ``u0, u1`` standard normals, rejected outside
    ``bounds`` (degrees).
    """
    a, loc, scale = skewnorm
    delta = a / np.sqrt(1.0 + a * a)

    def draw(r: np.random.Generator) -> float:
        u0, u1 = r.standard_normal(2)
        return loc + scale * (delta * abs(u0) + np.sqrt(1.0 - delta * delta) * u1)

    return _truncated(draw, bounds[0], bounds[1], rng)


def camera_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation ``R_wc`` (columns: right, down, forward).

    Parameters
    ----------
    yaw : radians, heading of the optical axis about world y; yaw 0 looks along +z
    pitch : radians, elevation of the optical axis (negative looks down)
    roll : radians, rotation about the optical axis

    Returns
    -------
    R_wc : (3, 3) float64 with det +1; ``p_world = R_wc @ p_cam + c``. It is
        also ``room_from_camera`` (the room frame is the world's axes).
    """
    cp, sp = np.cos(pitch), np.sin(pitch)
    f = np.array([cp * np.sin(yaw), sp, cp * np.cos(yaw)])
    up = np.array([-sp * np.sin(yaw), cp, -sp * np.cos(yaw)])
    down = -up
    right = np.cross(down, f)
    c, s = np.cos(roll), np.sin(roll)
    r2 = c * right + s * down
    d2 = -s * right + c * down
    return np.column_stack([r2, d2, f])


def wall_label(normal_world: np.ndarray, yaw: float) -> int:
    """Layout label of a wall from its inward normal in the camera's yaw frame.

    The rule: with ``h`` the camera's horizontal viewing direction and ``r``
    its horizontal right, a wall whose inward normal points back at the
    camera within 45° (n·h < −cos 45°) is the *front wall* (5); otherwise a
    normal pointing to the camera's right (n·r > 0) marks a *left wall* (3),
    and one pointing left a *right wall* (4). Walls behind the camera get left
    or right by the same sign test.
    """
    n = np.asarray(normal_world, float)
    h = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
    r = np.array([-np.cos(yaw), 0.0, np.sin(yaw)])
    if n @ h < -np.cos(np.pi / 4):
        return 5
    return 3 if n @ r > 0 else 4


def sample_pose(room: Room, rng: np.random.Generator, *, height: tuple[float, float] = (1.0, 1.8),
                pitch_deg: tuple[float, float] = NYU_PITCH_RANGE_DEG, roll_deg: float = ROLL_MAX_DEG,
                yaw_spread_deg: float = 40.0, view_range: tuple[float, float] = (1.3, 3.0),
                near_wall: float = 0.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """A hand-held pose standing near a wall and looking into the room.

    Camera height is uniform in ``height`` (m). The pitch follows NYU v2's
    real camera rotations (:data:`NYU_PITCH_SKEWNORM`, truncated to
    ``pitch_deg``): median 8° down, 5–95 % between 18.7° down and 1° up.
    A uniform −35°…−5° pitch was tried first and rejected: with that range
    (median −18.5°) and the Kinect's ±24.8° vertical field of view no image
    ever showed the ceiling (0 of 30), whereas NYU's rotations say cameras are
    held nearly level and a share of NYU images do show the ceiling. The
    roll is hand-held: normal with sd :data:`ROLL_SD_DEG`, truncated at
    ``±roll_deg`` (NYU's own |roll| is < 0.4° for 90 % of images).

    Parameters
    ----------
    room : Room
    rng : np.random.Generator (or seed)
    height : (lo, hi) metres, camera height above the floor
    pitch_deg : (lo, hi) degrees, truncation of the pitch distribution
    roll_deg : degrees, bound of |roll|
    yaw_spread_deg : degrees, spread of the heading about the wall's normal
    view_range : (lo, hi) metres, distance to the wall straight ahead
    near_wall : metres; if > 0, no wall (a box-out, a corner of an L) comes closer than
        this within the horizontal field of view (``±half_fov_deg`` about the heading):
        nobody photographs a wall from a hand's breadth

    Returns
    -------
    R_wc : (3, 3) camera-to-world rotation
    centre : (3,) world position of the camera
    info : dict with yaw, pitch, roll (degrees), height and the wall index
    """
    rng = np.random.default_rng(rng)
    lengths = np.array([w.length for w in room.walls])
    p = np.where(lengths > 1.5, lengths, 0.0)
    p = p / p.sum() if p.sum() > 0 else lengths / lengths.sum()
    for attempt in range(200):
        k = int(rng.choice(len(room.walls), p=p))
        w = room.walls[k]
        s = rng.uniform(0.2, 0.8) * w.length
        off = rng.uniform(0.35, 2.5)
        q = w.p0 + s * w.direction + off * w.normal
        if not room.inside(q[0], q[1], margin=0.3):
            continue
        base = np.arctan2(w.normal[0], w.normal[1])
        yaw = base + np.deg2rad(rng.uniform(-yaw_spread_deg, yaw_spread_deg))
        fwd = np.array([np.sin(yaw), np.cos(yaw)])
        # looking into the room: the floor 1.8 m ahead and the ray up to it are inside
        ahead = q[None] + np.linspace(0.3, 1.8, 6)[:, None] * fwd
        if not room.inside(ahead[:, 0], ahead[:, 1], margin=0.05).all():
            continue
        if near_wall > 0 and attempt < 180:
            a = yaw + np.radians(np.linspace(-_HALF_HFOV_DEG, _HALF_HFOV_DEG, 9))
            r = np.linspace(0.1, near_wall, 5)
            fan = q[None, None] + r[None, :, None] * np.stack([np.sin(a), np.cos(a)], -1)[:, None]
            if not room.inside(fan[..., 0].ravel(), fan[..., 1].ravel()).all():
                continue
        # NYU is shot at close range: the wall straight ahead is within view_range
        steps = np.arange(0.05, 12.0, 0.05)
        track = q[None] + steps[:, None] * fwd
        inside = room.inside(track[:, 0], track[:, 1])
        dist = steps[np.argmin(inside)] if not inside.all() else steps[-1]
        if attempt < 150 and not (view_range[0] <= dist <= view_range[1]):
            continue
        hgt = rng.uniform(*height)
        # pitch fitted to NYU's real rotations (median 8 deg down), small hand-held roll
        pitch = np.deg2rad(sample_pitch_deg(rng, bounds=tuple(pitch_deg)))
        roll = np.deg2rad(_truncated(lambda r: r.normal(0.0, ROLL_SD_DEG), -roll_deg, roll_deg, rng))
        R = camera_rotation(yaw, pitch, roll)
        info = {"yaw_deg": float(np.rad2deg(yaw)), "pitch_deg": float(np.rad2deg(pitch)),
                "roll_deg": float(np.rad2deg(roll)), "height": float(hgt), "wall": k,
                "view_distance": float(dist)}
        return R, np.array([q[0], hgt, q[1]]), info
    raise RuntimeError("no camera pose found inside the room")  # pragma: no cover
