"""Room-frame error modulo the Manhattan symmetries (metric ``frame/err_deg``)."""

from __future__ import annotations

import itertools

import numpy as np

from .base import Counts, Ratio

__all__ = ["manhattan_symmetries", "frame_error_deg", "frame_counts"]


def manhattan_symmetries(kind: str = "manhattan") -> np.ndarray:
    """Rotations mapping the room axes onto themselves.

    Parameters
    ----------
    kind : {"manhattan", "vertical"}
        ``"manhattan"``: the 24 signed permutation matrices with det +1 (any
        axis may be relabelled as any other). ``"vertical"``: the 4 rotations
        about the room's y (up) axis, for comparing frames whose "up" must agree.

    Returns
    -------
    S : (24, 3, 3) or (4, 3, 3) float64
    """
    if kind not in ("manhattan", "vertical"):
        raise ValueError(f"kind must be 'manhattan' or 'vertical', got {kind!r}")
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            S = np.zeros((3, 3))
            S[range(3), perm] = signs
            if np.linalg.det(S) > 0 and (kind == "manhattan" or S[1, 1] == 1.0):
                out.append(S)
    return np.array(out)


def _check_rotation(name: str, R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f"{name} must be a finite (3, 3) rotation, got shape {R.shape}")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} must be orthonormal with det +1")
    return R


def frame_error_deg(room_from_camera_est: np.ndarray, room_from_camera_gt: np.ndarray, *,
                    symmetries: str = "manhattan") -> float:
    """Angle (degrees) between estimated and GT room frames, modulo symmetries.

    ``min_S angle(S · R_gt · R_estᵀ)`` over the room symmetries ``S``, where
    ``angle(R) = arccos((tr R − 1) / 2)``.

    Parameters
    ----------
    room_from_camera_est, room_from_camera_gt : (3, 3) float, ``R_room`` (camera → room)
    symmetries : {"manhattan", "vertical"}, see :func:`manhattan_symmetries`

    Returns
    -------
    err : float, degrees in [0, 180]
    """
    Re = _check_rotation("room_from_camera_est", room_from_camera_est)
    Rg = _check_rotation("room_from_camera_gt", room_from_camera_gt)
    D = Rg @ Re.T
    tr = np.einsum("sij,ji->s", manhattan_symmetries(symmetries), D)
    c = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c.max())))


def frame_counts(room_from_camera_est, room_from_camera_gt, *, symmetries: str = "manhattan") -> Counts:
    """``{"err_deg": Ratio(err, 1)}``: pooled = mean error over images."""
    return {"err_deg": Ratio(frame_error_deg(room_from_camera_est, room_from_camera_gt,
                                             symmetries=symmetries), 1)}
