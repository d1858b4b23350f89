"""Rotation helpers shared by the DOF mapping, the BVH reader/writer and FK.

Quaternions are stored scalar-last ``(x, y, z, w)`` like ``scipy.spatial.transform``;
the Blender bridge converts to Blender's ``(w, x, y, z)`` at its edge.
Euler sequences use SciPy's notation: upper case is intrinsic (BVH channel order,
``"ZXY"`` means ``Rz @ Rx @ Ry``), lower case extrinsic (Blender's ``'XYZ'`` order is
SciPy's ``"xyz"``, angles in that same order).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

TWO_PI = 2.0 * np.pi


def quat_from_euler(angles: np.ndarray, seq: str) -> np.ndarray:
    """Euler angles (radians, ``(..., 3)`` in the order of ``seq``) to quaternions."""
    shape = angles.shape[:-1]
    flat = Rotation.from_euler(seq, angles.reshape(-1, 3)).as_quat()
    return flat.reshape(shape + (4,))


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` to rotation matrices ``(..., 3, 3)``."""
    shape = quat.shape[:-1]
    return Rotation.from_quat(quat.reshape(-1, 4)).as_matrix().reshape(shape + (3, 3))


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    shape = matrix.shape[:-2]
    return Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat().reshape(shape + (4,))


def quat_continuous(quat: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` (time) so that neighbours never point apart."""
    q = np.moveaxis(quat, axis, 0).copy()
    if len(q) < 2:
        return np.moveaxis(q, 0, axis)
    dots = np.einsum("t...i,t...i->t...", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def euler_nearest(quat: np.ndarray, seq: str, near: np.ndarray | None = None) -> np.ndarray:
    """Euler angles for ``quat`` picked among all equivalent triples.

    Each Tait-Bryan rotation has two angle triples, each repeatable by multiples of
    2 pi. With ``near`` (same shape as the result) the triple closest to it is
    returned, which keeps written curves faithful to a source; without it, the
    principal triple is returned and unwrapped along the first axis so that curves
    never jump by 360 degrees.
    """
    shape = quat.shape[:-1]
    principal = Rotation.from_quat(quat.reshape(-1, 4)).as_euler(seq).reshape(shape + (3,))
    if near is None:
        return np.unwrap(principal, axis=0) if principal.ndim > 1 else principal
    other = principal + np.array([np.pi, 0.0, np.pi])
    other[..., 1] = np.pi - principal[..., 1]

    def wrapped(candidate: np.ndarray) -> np.ndarray:
        return candidate + TWO_PI * np.round((near - candidate) / TWO_PI)

    a, b = wrapped(principal), wrapped(other)
    use_b = np.abs(b - near).sum(-1) < np.abs(a - near).sum(-1)
    return np.where(use_b[..., None], b, a)


def mean_quat(quat: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of quaternions over the first axis, batched over the rest."""
    m = np.einsum("t...i,t...j->...ij", quat, quat)
    _, vecs = np.linalg.eigh(m)
    mean = vecs[..., :, -1]
    return mean * np.where(mean[..., 3:4] < 0.0, -1.0, 1.0)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of scalar-last quaternions (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ),
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_to_continuous_rotvec(quat: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(T, ..., 3)`` of quaternions ``(T, ..., 4)``, continuous in time.

    A rotation vector is defined up to ``axis * 2 pi k``; the principal one jumps where
    the angle passes 180 degrees. Keeping the axis sign continuous and unwrapping the
    signed angle picks, frame by frame, the representative nearest the previous one,
    so the result may exceed pi in length (a hip turning 190 degrees stays at 190).
    """
    principal = Rotation.from_quat(quat.reshape(-1, 4)).as_rotvec().reshape(quat.shape[:-1] + (3,))
    angle = np.linalg.norm(principal, axis=-1)
    safe = np.where(angle > 1e-12, angle, 1.0)
    axis = principal / safe[..., None]
    if len(axis) > 1:
        dots = np.einsum("t...i,t...i->t...", axis[1:], axis[:-1])
        sign = np.ones(angle.shape)
        sign[1:] = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
        axis = axis * sign[..., None]
        angle = np.unwrap(angle * sign, axis=0)
    return axis * angle[..., None]


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_quat().reshape(rotvec.shape[:-1] + (4,))
