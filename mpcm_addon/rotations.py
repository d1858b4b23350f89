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

from . import soa

TWO_PI = 2.0 * np.pi


def quat_from_euler(angles: np.ndarray, seq: str) -> np.ndarray:
    """Euler angles (radians, ``(..., 3)`` in the order of ``seq``) to quaternions.

    Intrinsic ``"ZXY"`` is ``qZ * qX * qY``; extrinsic ``"zxy"`` is ``qY * qX * qZ``.
    The three axis rotations are composed component-first (``soa``), where each product
    reads whole rows, and laid out component-last once at the end.
    """
    half = 0.5 * np.moveaxis(np.asarray(angles), -1, 0)  # (3, ...)
    sin, cos = np.sin(half), np.cos(half)
    parts = []
    for i, axis in enumerate(seq):
        part = np.zeros((4,) + half.shape[1:])
        part["xyz".index(axis.lower())] = sin[i]
        part[3] = cos[i]
        parts.append(part)
    if seq.islower():
        parts.reverse()
    return np.ascontiguousarray(np.moveaxis(soa.quat_multiply(soa.quat_multiply(parts[0], parts[1]), parts[2]), 0, -1))


def _quat_to_euler(quat: np.ndarray, seq: str) -> np.ndarray:
    """Principal Tait-Bryan angles of the rotations of unit quaternions ``(..., 4)``.

    For ``R = R_i(a) R_j(b) R_k(c)`` (intrinsic order i, j, k) with parity ``s``:
    ``b = asin(s R[i,k])``, ``a = atan2(-s R[j,k], R[k,k])``, ``c = atan2(-s R[i,j], R[i,i])``;
    at gimbal lock ``c = 0`` and ``a = atan2(s R[k,j], R[j,j])``. An extrinsic sequence
    is the reversed intrinsic one with the angles reversed. Only the matrix entries the
    angles read are computed (``soa.quat_matrix_entry``), never the whole matrix.
    """
    q = np.moveaxis(quat, -1, 0)

    def entry(row: int, col: int) -> np.ndarray:
        return soa.quat_matrix_entry(q, row, col)

    intrinsic = seq.upper() if seq.isupper() else seq.upper()[::-1]
    i, j, k = ("XYZ".index(c) for c in intrinsic)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_b = np.clip(s * entry(i, k), -1.0, 1.0)
    b = np.arcsin(sin_b)
    a = np.arctan2(-s * entry(j, k), entry(k, k))
    c = np.arctan2(-s * entry(i, j), entry(i, i))
    locked = np.abs(sin_b) > 1.0 - 1e-12
    if np.any(locked):
        a = np.where(locked, np.arctan2(s * entry(k, j), entry(j, j)), a)
        c = np.where(locked, 0.0, c)
    out = np.stack((a, b, c), axis=-1)
    return out if seq.isupper() else out[..., ::-1]


# The elementwise forms live in ``soa`` (component-first, what whole-take kinematics
# uses); these are the same arithmetic on component-last arrays, returned contiguous.

def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` to rotation matrices ``(..., 3, 3)``.

    Written out rather than via ``Rotation`` so FK on long takes needs no reshaping
    or normalisation passes (``soa.quat_to_matrix`` on the components).
    """
    return np.ascontiguousarray(np.moveaxis(soa.quat_to_matrix(np.moveaxis(quat, -1, 0)), (0, 1), (-2, -1)))


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    shape = matrix.shape[:-2]
    return Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_quat().reshape(shape + (4,))


def quat_continuous(quat: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` (time) so that neighbours never point apart."""
    q = np.moveaxis(quat, axis, 0).copy()
    if len(q) < 2:
        return np.moveaxis(q, 0, axis)
    dots = soa.sum_last(q[1:] * q[:-1])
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
    principal = _quat_to_euler(quat, seq)
    if near is None:
        return np.unwrap(principal, axis=0) if principal.ndim > 1 else principal
    other = principal + np.array([np.pi, 0.0, np.pi])
    other[..., 1] = np.pi - principal[..., 1]

    def wrapped(candidate: np.ndarray) -> np.ndarray:
        return candidate + TWO_PI * np.round((near - candidate) / TWO_PI)

    a, b = wrapped(principal), wrapped(other)
    use_b = soa.sum_last(np.abs(b - near)) < soa.sum_last(np.abs(a - near))
    return np.where(use_b[..., None], b, a)


def mean_quat(quat: np.ndarray) -> np.ndarray:
    """Chordal L2 mean of quaternions over the first axis, batched over the rest."""
    q = quat.reshape(len(quat), -1, 4).transpose(1, 0, 2)  # (K, T, 4)
    m = np.matmul(q.transpose(0, 2, 1), q).reshape(quat.shape[1:-1] + (4, 4))
    _, vecs = np.linalg.eigh(m)
    mean = vecs[..., :, -1]
    return mean * np.where(mean[..., 3:4] < 0.0, -1.0, 1.0)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of scalar-last quaternions (broadcasting)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_log(quat: np.ndarray) -> np.ndarray:
    """Principal rotation vectors ``(..., 3)`` of unit quaternions ``(..., 4)`` (``soa.quat_log``)."""
    return np.ascontiguousarray(np.moveaxis(soa.quat_log(np.moveaxis(quat, -1, 0)), 0, -1))


def quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` of rotation vectors ``(..., 3)`` (``soa.quat_exp``)."""
    return np.ascontiguousarray(np.moveaxis(soa.quat_exp(np.moveaxis(rotvec, -1, 0)), 0, -1))


def dominant_axis(quat: np.ndarray) -> np.ndarray:
    """Per-bone axis of largest rotation spread, ``(..., 3)`` from ``(T, ..., 4)``.

    The top eigenvector of the scatter of principal rotation vectors: the vertical
    for a turning hip, the long axis for a twisting forearm.
    """
    v = quat_log(quat).reshape(len(quat), -1, 3).transpose(1, 0, 2)  # (K, T, 3)
    scatter = np.matmul(v.transpose(0, 2, 1), v).reshape(quat.shape[1:-1] + (3, 3)) + np.eye(3) * 1e-12
    return np.linalg.eigh(scatter)[1][..., :, -1]


def orthonormal_basis(axis: np.ndarray) -> np.ndarray:
    """Rows ``(u, w, axis)`` of a right-handed basis around each unit ``axis``."""
    helper = np.where(np.abs(axis[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return np.stack((u, np.cross(axis, u), axis), axis=-2)


def quat_to_swing_twist(
    quat: np.ndarray, basis: np.ndarray, carry: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Continuous 3-DOF coordinates ``(T, ..., 3)`` of rotations ``(T, ..., 4)``.

    ``q = twist(phi about a) * swing(s)`` with ``s`` perpendicular to ``a`` (the last
    row of ``basis``). The coordinates are ``(s . u, s . w, phi)``: a rotation vector in
    the basis for small rotations, while the twist angle is unwrapped in time so any
    number of turns about ``a`` stays continuous; only a swing of 180 degrees (the
    bone's axis flipped against its reference) is singular.

    Long takes are converted in chunks: ``carry`` is the (quaternion, twist angle) of
    the frame before ``quat[0]``, and the second return value is that of the last frame.
    """
    # Component-first inside (``soa``): each step reads whole contiguous rows.
    q = np.moveaxis(quat, -1, 0).copy()  # (4, T, ...), a copy: the sign flips below are in place
    if carry is not None:
        q = np.concatenate((np.moveaxis(carry[0], -1, 0)[:, None], q), axis=1)
    if q.shape[1] > 1:  # continuous in time: neighbours never point apart (quat_continuous)
        dots = q[0, 1:] * q[0, :-1] + q[1, 1:] * q[1, :-1] + q[2, 1:] * q[2, :-1] + q[3, 1:] * q[3, :-1]
        q[:, 1:] *= np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
    u, w, axis = _basis_rows(basis, q.ndim - 1)
    phi = 2.0 * np.arctan2(q[0] * axis[0] + q[1] * axis[1] + q[2] * axis[2], q[3])
    if carry is not None:
        phi[0] = carry[1]
    if len(phi) > 1:
        phi = np.unwrap(phi, axis=0, period=4.0 * np.pi)
    if carry is not None:
        q, phi = q[:, 1:], phi[1:]
    half = 0.5 * phi
    s = soa.quat_log(soa.conjugate_multiply(np.concatenate((axis * np.sin(half), np.cos(half)[None])), q))
    su = s[0] * u[0] + s[1] * u[1] + s[2] * u[2]
    sw = s[0] * w[0] + s[1] * w[1] + s[2] * w[2]
    return np.stack((su, sw, phi), axis=-1), (np.moveaxis(q[:, -1], 0, -1).copy(), phi[-1].copy())


def _basis_rows(basis: np.ndarray, ndim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``u``, ``w`` and twist axis of ``basis`` ``(..., 3, 3)``, each component-first
    ``(3, 1, ..., bones)`` to broadcast against one coordinate of ``ndim`` axes."""
    shape = (3,) + (1,) * (ndim - (basis.ndim - 2)) + basis.shape[:-2]
    return tuple(np.moveaxis(basis[..., k, :], -1, 0).reshape(shape) for k in range(3))


def swing_twist_to_quat(coords: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quat_to_swing_twist`: rotations ``(..., 4)`` of coordinates ``(..., 3)``."""
    c = np.moveaxis(coords, -1, 0)  # (3, ...)
    return np.ascontiguousarray(np.moveaxis(swing_twist_components(c, *_basis_rows(basis, c.ndim - 1)), 0, -1))


def swing_twist_components(coords: np.ndarray, u: np.ndarray, w: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """:func:`swing_twist_to_quat` component-first (``soa``): rotations ``(4, ...)`` of
    coordinates ``(3, ...)``, with the basis rows ``u``, ``w`` and the twist ``axis`` each
    ``(3, ...)``, broadcasting against one coordinate."""
    swing = soa.quat_exp(coords[0] * u + coords[1] * w)
    half = 0.5 * coords[2]
    return soa.quat_multiply(np.concatenate((axis * np.sin(half), np.cos(half)[None])), swing)
