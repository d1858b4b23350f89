"""Closed triangle meshes for obstacles in sample scenes, tests and benchmarks (numpy only)."""

from __future__ import annotations

import numpy as np

BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [2, 3, 7], [2, 7, 6], [1, 2, 6], [1, 6, 5], [0, 4, 7], [0, 7, 3]], dtype=np.int64)


def box_mesh(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box from corner ``lo`` to ``hi``: 8 vertices, 12 outward-wound triangles."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=np.float64)
    return v, BOX_FACES.copy()


def icosphere(subdivisions: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Sphere of ``20 * 4**subdivisions`` triangles (4 subdivisions: 5,120)."""
    t = (1.0 + 5 ** 0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
         (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    for _ in range(subdivisions):
        cache: dict[tuple[int, int], int] = {}

        def mid(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        faces = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = faces
    return np.array(verts) * radius, np.array(f, dtype=np.int64)


def cylinder_mesh(centre=(0.0, 0.0, 0.0), axis: int = 0, radius: float = 0.1, length: float = 1.0,
                  sides: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Closed cylinder along coordinate ``axis`` (0, 1, 2): ``2 * sides + 2`` vertices, outward triangles."""
    a = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.stack((np.cos(a), np.sin(a)), axis=1) * radius
    # (u, v, w) with w along the axis, then rotated so w lands on ``axis`` (right-handed).
    lo = np.column_stack((ring, np.full(sides, -length / 2)))
    hi = np.column_stack((ring, np.full(sides, length / 2)))
    v = np.vstack((lo, hi, [[0.0, 0.0, -length / 2], [0.0, 0.0, length / 2]]))
    v = np.roll(v, axis + 1, axis=1) + np.asarray(centre, dtype=np.float64)
    i = np.arange(sides)
    j = (i + 1) % sides
    bottom, top = 2 * sides, 2 * sides + 1
    f = np.concatenate((
        np.column_stack((i, j, sides + j)), np.column_stack((i, sides + j, sides + i)),  # side
        np.column_stack((np.full(sides, bottom), j, i)), np.column_stack((np.full(sides, top), sides + i, sides + j)),
    ))
    return v, f.astype(np.int64)


def torus_mesh(major: float = 1.0, minor: float = 0.3, around: int = 48,
               tube: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Closed torus about the z axis, outward triangles: ``2 * around * tube`` of them
    (``around=320, tube=160``: 102,400, a production-size prop for the benchmarks)."""
    u, w = np.meshgrid(np.arange(around) * 2 * np.pi / around, np.arange(tube) * 2 * np.pi / tube, indexing="ij")
    ring = major + minor * np.cos(w)
    v = np.stack([ring * np.cos(u), ring * np.sin(u), minor * np.sin(w)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(around), np.arange(tube), indexing="ij")
    a, b = i * tube + j, ((i + 1) % around) * tube + j
    c, d = ((i + 1) % around) * tube + (j + 1) % tube, i * tube + (j + 1) % tube
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f.astype(np.int64)
