"""World and body frames: NED/FRD (the model's) and ENU/FLU (rotorpy's, ROS's).

An ENU world (east, north, up; FLU body, thrust along +z_B) converts to the
model's NED world (north, east, down; FRD body, thrust along −z_B) with the
involutions M (swap x and y, negate z) for world vectors and F = diag(1, −1, −1)
for body vectors: R_NED/FRD = M R_ENU/FLU F.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

Frame = Literal["ned", "enu"]
FRAMES: tuple[Frame, ...] = ("ned", "enu")
_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(vec: npt.ArrayLike) -> np.ndarray:
    """World vector(s) ENU → NED: (e, n, u) ↦ (n, e, −u); rows for an (k, 3) array."""
    return np.asarray(vec, dtype=float) @ _ENU_NED.T


def ned_to_enu(vec: npt.ArrayLike) -> np.ndarray:
    """World vector(s) NED → ENU, the inverse (and same) map of :func:`enu_to_ned`."""
    return np.asarray(vec, dtype=float) @ _ENU_NED.T


def rotation_matrix(attitude: npt.ArrayLike) -> np.ndarray:
    """A body-to-world rotation matrix from a unit quaternion [w, x, y, z] or a 3×3 matrix.

    The quaternion is normalised; ValueError for any other shape, a zero or
    non-finite quaternion, or a matrix that is not a rotation (RᵀR ≠ I or det ≠ 1).
    """
    q = np.asarray(attitude, dtype=float)
    if not np.isfinite(q).all():
        raise ValueError("attitude has non-finite entries")
    if q.shape == (4,):
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise ValueError("attitude quaternion is zero")
        w, x, y, z = q / n
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    if q.shape == (3, 3):
        if not np.allclose(q.T @ q, np.eye(3), atol=1e-6) or np.linalg.det(q) < 0:
            raise ValueError("attitude matrix is not a rotation (needs RᵀR = I, det R = 1)")
        return q.copy()
    raise ValueError(
        f"attitude must be a quaternion [w, x, y, z] or a 3×3 matrix, got shape {q.shape}"
    )


def quaternion(R: npt.ArrayLike) -> np.ndarray:
    """The unit quaternion [w, x, y, z] (w ≥ 0) of a rotation matrix (Shepperd's method)."""
    M = rotation_matrix(R)
    t = np.trace(M)
    candidates = np.array([t, M[0, 0], M[1, 1], M[2, 2]])
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [s / 4, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + 2 * M[0, 0] - t)
        q = [(M[2, 1] - M[1, 2]) / s, s / 4, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + 2 * M[1, 1] - t)
        q = [(M[0, 2] - M[2, 0]) / s, (M[0, 1] + M[1, 0]) / s, s / 4, (M[1, 2] + M[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + 2 * M[2, 2] - t)
        q = [(M[1, 0] - M[0, 1]) / s, (M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, s / 4]
    out = np.asarray(q)
    return out if out[0] >= 0 else -out


def enu_to_ned_attitude(attitude: npt.ArrayLike) -> np.ndarray:
    """R_NED/FRD = M R_ENU/FLU F for a body(FLU)-to-ENU attitude (quaternion or matrix)."""
    return _ENU_NED @ rotation_matrix(attitude) @ _FLU_FRD


def ned_to_enu_attitude(attitude: npt.ArrayLike) -> np.ndarray:
    """R_ENU/FLU = M R_NED/FRD F, the inverse of :func:`enu_to_ned_attitude`."""
    return _ENU_NED @ rotation_matrix(attitude) @ _FLU_FRD
