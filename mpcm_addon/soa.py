"""Vector algebra on component-first arrays: a vector batch is ``(3, ...)``, a rotation
batch ``(3, 3, ...)``, a quaternion batch ``(4, ...)`` (scalar last: x, y, z, w).

Whole-take kinematics works on thousands of small vectors. Stored component-last
(``(..., 3)``), every product reads strided columns and ``einsum``/``matmul`` loop over
tiny matrices; stored component-first, each product is a few elementwise operations
on long contiguous rows, and gathers along the bone axis copy whole rows.
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` of ``(3, ...)`` batches (broadcasting)."""
    return np.stack((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]))


# The products sum over the inner index as three whole-batch terms (a column times a
# row): a few large operations rather than one small one per matrix entry.

def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m @ v`` of a ``(3, 3, ...)`` rotation batch and a ``(3, ...)`` vector batch."""
    return m[:, 0] * v[0] + m[:, 1] * v[1] + m[:, 2] * v[2]


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of ``(3, 3, ...)`` rotation batches (broadcasting)."""
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def matvec_t(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m.T @ v``: the vector in the rotation's own axes."""
    return m[0] * v[0] + m[1] * v[1] + m[2] * v[2]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(4, ...)`` quaternion batches (broadcasting)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.stack((aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz))


def conjugate_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``conj(a) * b``: the turn from ``a`` to ``b`` in ``a``'s frame (unit quaternions)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.stack((aw * bx - ax * bw - ay * bz + az * by, aw * by + ax * bz - ay * bw - az * bx,
                     aw * bz - ax * by + ay * bx - az * bw, aw * bw + ax * bx + ay * by + az * bz))


def quat_log(q: np.ndarray) -> np.ndarray:
    """Principal rotation vectors ``(3, ...)`` of unit quaternions ``(4, ...)``."""
    sign = np.where(q[3] < 0.0, -1.0, 1.0)
    vec = q[:3] * sign
    norm = np.sqrt(vec[0] * vec[0] + vec[1] * vec[1] + vec[2] * vec[2])
    angle = 2.0 * np.arctan2(norm, q[3] * sign)
    # angle / norm -> 2 as the rotation vanishes; the series keeps it exact near zero.
    small = norm <= 1e-8
    scale = np.where(small, 2.0 + norm * norm / 3.0, angle / np.where(small, 1.0, norm))
    return vec * scale


def quat_exp(v: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(4, ...)`` of rotation vectors ``(3, ...)``."""
    angle = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    half = 0.5 * angle
    # sin(half) / angle -> 1/2 as the rotation vanishes.
    small = angle <= 1e-8
    scale = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate((v * scale, np.cos(half)[None]))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(3, 3, ...)`` of unit quaternions ``(4, ...)``."""
    x, y, z, w = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return np.stack((
        np.stack((1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy))),
        np.stack((2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx))),
        np.stack((2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy))),
    ))


def quat_matrix_entry(q: np.ndarray, row: int, col: int) -> np.ndarray:
    """Entry ``(row, col)`` of :func:`quat_to_matrix` (the same arithmetic), alone: for
    readers of a few entries, such as Euler angles."""
    if row == col:  # 1 - 2 (the other two components squared)
        a, b = (q[n] for n in range(3) if n != row)
        return 1.0 - 2.0 * (a * a + b * b)
    # Off the diagonal: 2 (u v -/+ w t), u v the pair (in axis order), t the third axis.
    low, high = min(row, col), max(row, col)
    third = 3 - low - high
    uv, wt = q[low] * q[high], q[3] * q[third]
    minus = (row, col) in ((0, 1), (2, 0), (1, 2))
    return 2.0 * (uv - wt) if minus else 2.0 * (uv + wt)
