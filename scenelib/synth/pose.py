"""Hand-held Kinect camera poses for SynthRooms (world frame, y up)."""

from __future__ import annotations

import numpy as np

from .room import Room

__all__ = ["camera_rotation", "sample_pose", "wall_label"]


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
                pitch_deg: tuple[float, float] = (-35.0, -5.0), roll_deg: float = 3.0,
                yaw_spread_deg: float = 40.0, view_range: tuple[float, float] = (1.3, 3.0)
                ) -> tuple[np.ndarray, np.ndarray, dict]:
    """A hand-held pose standing near a wall and looking into the room.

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
        # NYU is shot at close range: the wall straight ahead is within view_range
        steps = np.arange(0.05, 12.0, 0.05)
        track = q[None] + steps[:, None] * fwd
        inside = room.inside(track[:, 0], track[:, 1])
        dist = steps[np.argmin(inside)] if not inside.all() else steps[-1]
        if attempt < 150 and not (view_range[0] <= dist <= view_range[1]):
            continue
        hgt = rng.uniform(*height)
        # NYU pitches cluster around -15..-25 degrees: a triangular draw over the range
        pitch = np.deg2rad(rng.triangular(pitch_deg[0], 0.45 * pitch_deg[0] + 0.55 * pitch_deg[1], pitch_deg[1]))
        roll = np.deg2rad(rng.uniform(-roll_deg, roll_deg))
        R = camera_rotation(yaw, pitch, roll)
        info = {"yaw_deg": float(np.rad2deg(yaw)), "pitch_deg": float(np.rad2deg(pitch)),
                "roll_deg": float(np.rad2deg(roll)), "height": float(hgt), "wall": k,
                "view_distance": float(dist)}
        return R, np.array([q[0], hgt, q[1]]), info
    raise RuntimeError("no camera pose found inside the room")  # pragma: no cover
