"""Vector algebra on component-first arrays: a vector batch is ``(3, ...)``, a rotation
batch ``(3, 3, ...)``, a quaternion batch ``(4, ...)`` (scalar last: x, y, z, w).

Whole-take kinematics works on thousands of small vectors. Stored component-last
(``(..., 3)``), every product reads strided columns and ``einsum``/``matmul`` loop over
tiny matrices; stored component-first, each product is a few elementwise operations
on long contiguous rows, and gathers along the bone axis copy whole rows. Every
product (``_signed_sum``) accumulates in place, term by term in the written order: the
same bits as the plain expression, with one output and one scratch array instead of a
temporary per term.

The same holds for the component-last code that reduces short vectors (a step's
length, a sum of three absolute differences): ``sum_last``/``norm_last`` are NumPy's
``sum``/``norm`` over the last axis, bit for bit, as whole-batch additions.
"""

from __future__ import annotations

import numpy as np


def sum_last(x: np.ndarray) -> np.ndarray:
    """``x.sum(axis=-1)`` of a batch of short vectors (``(..., k)``, k < 8), bit for bit:
    left to right from +0, as NumPy's reduction sums so few, in whole-batch additions
    (a reduction over a length-3 axis is an order of magnitude slower)."""
    k = x.shape[-1]
    if not 2 <= k < 8:  # NumPy sums 8 and more pairwise
        return x.sum(axis=-1)
    out = x[..., 0] + x[..., 1]
    for i in range(2, k):
        out += x[..., i]
    out += 0.0  # NumPy's sum starts from +0: only an all -0 sum changes (to +0)
    return out


def norm_last(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=-1)`` of a batch of short vectors, bit for bit (:func:`sum_last`)."""
    return np.sqrt(sum_last(x * x))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` of ``(3, ...)`` batches (broadcasting)."""
    return _components(((a[1], b[2], 1), (a[2], b[1], -1)), ((a[2], b[0], 1), (a[0], b[2], -1)),
                       ((a[0], b[1], 1), (a[1], b[0], -1)))


# The products sum over the inner index as three whole-batch terms (a column times a
# row): a few large operations rather than one small one per matrix entry.

def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m @ v`` of a ``(3, 3, ...)`` rotation batch and a ``(3, ...)`` vector batch."""
    return _signed_sum(((m[:, 0], v[0], 1), (m[:, 1], v[1], 1), (m[:, 2], v[2], 1)))


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of ``(3, 3, ...)`` rotation batches (broadcasting)."""
    return _signed_sum(((a[:, 0, None], b[None, 0], 1), (a[:, 1, None], b[None, 1], 1),
                        (a[:, 2, None], b[None, 2], 1)))


def matvec_t(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``m.T @ v``: the vector in the rotation's own axes."""
    return _signed_sum(((m[0], v[0], 1), (m[1], v[1], 1), (m[2], v[2], 1)))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(4, ...)`` quaternion batches (broadcasting)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return _components(((aw, bx, 1), (ax, bw, 1), (ay, bz, 1), (az, by, -1)),
                       ((aw, by, 1), (ax, bz, -1), (ay, bw, 1), (az, bx, 1)),
                       ((aw, bz, 1), (ax, by, 1), (ay, bx, -1), (az, bw, 1)),
                       ((aw, bw, 1), (ax, bx, -1), (ay, by, -1), (az, bz, -1)))


def conjugate_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``conj(a) * b``: the turn from ``a`` to ``b`` in ``a``'s frame (unit quaternions)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return _components(((aw, bx, 1), (ax, bw, -1), (ay, bz, -1), (az, by, 1)),
                       ((aw, by, 1), (ax, bz, 1), (ay, bw, -1), (az, bx, -1)),
                       ((aw, bz, 1), (ax, by, -1), (ay, bx, 1), (az, bw, -1)),
                       ((aw, bw, 1), (ax, bx, 1), (ay, by, 1), (az, bz, 1)))


Terms = tuple[tuple[np.ndarray, np.ndarray, int], ...]  # (u, v, +-1): +- u v, the first always +


def _signed_sum(terms: Terms, out: np.ndarray | None = None, scratch: np.ndarray | None = None) -> np.ndarray:
    """The signed sum of the products in ``terms``, summed left to right as the written
    expression would be, accumulated in place in ``out`` (allocated if not given) with
    one ``scratch`` array: not a temporary per term. Every product broadcasts to the
    first one's shape."""
    (u, v, _), rest = terms[0], terms[1:]
    out = np.multiply(u, v, out=out)
    if scratch is None:
        scratch = np.empty_like(out)
    for u, v, sign in rest:
        np.multiply(u, v, out=scratch)
        (np.add if sign > 0 else np.subtract)(out, scratch, out=out)
    return out


def _components(*rows: Terms) -> np.ndarray:
    """A ``(len(rows), ...)`` batch whose row ``k`` is :func:`_signed_sum` of ``rows[k]``,
    written straight into the output (no stacking copy), all rows sharing one scratch."""
    u, v, _ = rows[0][0]
    shape = np.broadcast_shapes(np.shape(u), np.shape(v))
    out = np.empty((len(rows),) + shape, dtype=np.result_type(u, v))
    scratch = np.empty(shape, dtype=out.dtype)
    for k, terms in enumerate(rows):
        _signed_sum(terms, out[k, ...], scratch)  # out[k, ...]: a view, even of one quaternion's component
    return out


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
    # Each entry is computed into its place in the output (no stacking copies); the
    # arithmetic is that of ``1 - 2 (a + b)`` and ``2 (u -/+ v)``, operation for operation.
    m = np.empty((3, 3) + xx.shape, dtype=xx.dtype)
    for (row, col), (a, b) in (((0, 0), (yy, zz)), ((1, 1), (xx, zz)), ((2, 2), (xx, yy))):
        entry = np.add(a, b, out=m[row, col])
        entry *= -2.0
        entry += 1.0
    for (row, col), (u, v), minus in (((0, 1), (xy, wz), True), ((1, 0), (xy, wz), False),
                                      ((0, 2), (xz, wy), False), ((2, 0), (xz, wy), True),
                                      ((1, 2), (yz, wx), True), ((2, 1), (yz, wx), False)):
        entry = (np.subtract if minus else np.add)(u, v, out=m[row, col])
        entry *= 2.0
    return m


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
