"""Obstacle geometry for the environmental constraints (paper IV-D-2): signed distances
and capsule contacts against closed triangle meshes.

Pure numpy + scipy. Every length is in the skeleton's own space (see ``constraints``);
the caller hands in vertices that are already in that space.

Design
------
A :class:`MeshObstacle` is built once per obstacle (about a second for 5,000
triangles) and queried every frame.

*Construction*

1. Cleaning: exact duplicate vertices are welded (STL soups, UV-split PLY), triangles
   repeating a vertex index are dropped; the mesh must be closed (every edge in exactly
   two triangles). It is re-oriented consistently (a flip-parity breadth-first tree
   over the triangle adjacency) with each connected part facing outward (positive
   signed volume), so inside-out meshes (e.g. after a mirroring transform) work.
   Zero-area triangles stay in the topology but not in the distance queries (their
   points lie on their neighbours' edges).
2. Sign: angle-weighted pseudo-normals (Baerentzen & Aanaes 2005) per triangle feature
   (face, 3 edges, 3 vertices). The sign of ``(p - closest) . pseudo-normal`` of the
   closest feature is exact for closed, consistently oriented meshes -- non-convex,
   thin or deep alike; no ray casting.
3. A lattice of spacing ``cell`` over the mesh bounds plus ``margin``. At each lattice
   point: the exact signed distance (the SDF grid), found with a scipy cKDTree over
   triangle "pieces" (centroids; large triangles split barycentrically into pieces of
   about a cell) and exact point-triangle distances, brute force for <= 64 triangles;
   and the point's voxel's *candidate list*: its ``max_candidates`` nearest triangles
   (10 by default, more for triangles smaller than a cell). Near the medial axis --
   where the closest points of neighbouring lattice points lie more than 3 cells apart,
   e.g. deep inside a box, around a sphere's centre -- a list of 64 gathers the nearest
   triangles of the lattice points two steps around, so all directions are covered.

*Queries*

* Grid (every point): trilinear interpolation of the SDF grid
  (``scipy.ndimage.map_coordinates``). Its guaranteed error is ``error_bound``
  (sqrt(3)/2 cell: the SDF is 1-Lipschitz); ``grid_tolerance`` is twice the largest
  error measured at the cell centres near the surface, usually far smaller.
* Exact (only points that need it): the closest point on the voxel's candidates (one
  batched matrix product of per-triangle affine tables gives plane distance, inside
  tests and clamped edge parameters), sign from the pseudo-normal -- the exact
  distance and gradient. :meth:`MeshObstacle.signed_distance` is exact within the
  lattice; :meth:`MeshObstacle.capsule_contacts` evaluates exactly only the axis
  samples within ``grid_tolerance`` of contact and of their capsule's least grid value,
  so a frame without contacts costs one interpolation.
* Beyond the lattice (farther than ``margin`` from the mesh bounds) a point is outside
  and its distance at least ``margin``; ``signed_distance`` reports the distance to the
  bounding box (a lower bound, exact for an axis-aligned box). Pass a ``margin`` larger
  than the largest capsule radius so that contact depths never depend on it.

Limits: candidate lists hold a fixed number of triangles, so where triangles are
much smaller than a cell *and* crowded into a thin part (a finely tessellated pole
thinner than two cells) the nearest triangle can be missed; pass a smaller ``cell``.
Deep inside a finely curved mesh, near its medial axis, the distance can be off by
up to ~0.1 % of the bounding-box diagonal (many triangles almost equally far). Every
connected part is taken as a solid of its own, so a hollow shell modelled as an outer
and an inner surface counts the cavity as solid.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import cKDTree

__all__ = ("MeshObstacle", "ObstacleSet")

_TARGET_POINTS = 64_000  # default lattice size (points) when ``cell`` is not given
_MARGIN_FRACTION = 0.1  # default margin as a fraction of the bounding-box diagonal
_CHUNK = 1 << 13  # pairs per chunk in the construction's distances (cache-sized)
_QUERY_CHUNK = 4096  # points per chunk in exact queries
_SQRT3_2 = float(np.sqrt(3.0) / 2.0)
_SEARCH_K = 32  # nearest triangle pieces searched per lattice point
_BRUTE_T = 64  # up to this many triangles the lattice distances are brute force
_UNC_TOL = 0.05  # ... search wider where the nearest may be this many cells nearer
_BAND = 4.0  # ... within this many cells of the surface
_PIECE = 1.0  # largest piece (centroid-to-vertex radius) in cells
_MEDIAL_SPREAD = 3.0  # feet of neighbours this many cells apart: near the medial axis


# -----------------------------------------------------------------------------
# Exact point-triangle distance (vectorised)
#
# Per triangle, with edge e running from vertex e to vertex e+1 (mod 3):
#   S (3 coords, 3 edges): edge start points; E: edge vectors; M: in-plane inward edge
#   normals (n x E); N: unit face normal; IL (3 edges): 1 / |E|^2.
# A point projects inside the triangle iff M_e . (p - S_e) >= 0 for all three edges;
# then the distance is the plane distance, else the nearest of the three segments.


def _tri_tables(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Packed per-triangle data: ``geo`` (3, 10, T) = S, E, M (3 edges each) and N; ``il`` (3, T)."""
    s = v[f]  # (T, 3 vertices, 3 coords)
    e = s[:, [1, 2, 0]] - s
    cr = np.cross(e[:, 0], -e[:, 2])
    n = cr / np.linalg.norm(cr, axis=1, keepdims=True)
    m = np.cross(n[:, None, :], e)
    geo = np.concatenate([s, e, m, n[:, None, :]], axis=1)  # (T, 10, 3)
    geo = np.ascontiguousarray(geo.transpose(2, 1, 0))  # (3, 10, T)
    il = 1.0 / np.maximum(np.einsum("tec,tec->te", e, e), 1e-300)
    return geo, np.ascontiguousarray(il.T)


def _dist2(p: np.ndarray, g: np.ndarray, il: np.ndarray) -> np.ndarray:
    """Squared distances; ``p`` (3, *X) or broadcastable, ``g`` (3, 10, *X), ``il`` (3, *X)."""
    w = p[:, None] - g[:, 0:3]
    ed = g[:, 3:6]
    t = (w[0] * ed[0] + w[1] * ed[1] + w[2] * ed[2]) * il
    np.maximum(t, 0.0, out=t)
    np.minimum(t, 1.0, out=t)
    r = w - t * ed
    r *= r
    dd = r[0] + r[1] + r[2]
    de = np.minimum(np.minimum(dd[0], dd[1]), dd[2])
    mm = g[:, 6:9]
    side = w[0] * mm[0] + w[1] * mm[1] + w[2] * mm[2]
    inside = (side[0] >= 0.0) & (side[1] >= 0.0) & (side[2] >= 0.0)
    nn = g[:, 9]
    pl = w[0, 0] * nn[0] + w[1, 0] * nn[1] + w[2, 0] * nn[2]
    return np.where(inside, pl * pl, de)


def _closest(p: np.ndarray, g: np.ndarray, il: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For one triangle per point (``p`` (3, X), ``g`` (3, 10, X), ``il`` (3, X)):
    squared distance, closest point (3, X) and closest feature (X,) in 0..6
    (0 face, 1..3 edge 0..2, 4..6 vertex 0..2)."""
    x = p.shape[1]
    cols = np.arange(x)
    w = p[:, None] - g[:, 0:3]
    ed = g[:, 3:6]
    t = np.clip((w * ed).sum(0) * il, 0.0, 1.0)
    q_edge = g[:, 0:3] + t * ed  # (3, 3, X)
    r = p[:, None] - q_edge
    dd = (r * r).sum(0)
    k = np.argmin(dd, axis=0)
    side = (w * g[:, 6:9]).sum(0)
    inside = (side >= 0.0).all(0)
    pl = (w[:, 0] * g[:, 9]).sum(0)
    tk = t[k, cols]
    feat = np.where(tk <= 0.0, 4 + k, np.where(tk >= 1.0, 4 + (k + 1) % 3, 1 + k))
    feat = np.where(inside, 0, feat)
    q = np.where(inside, p - pl * g[:, 9], q_edge[:, k, cols])
    d2 = np.where(inside, pl * pl, dd[k, cols])
    return d2, q, feat


def _query_tables(v: np.ndarray, f: np.ndarray, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tables for the per-frame queries, in coordinates relative to ``center`` (keeps
    the expanded squared distances well conditioned).

    ``aff`` (T, 13, 5): linear functions of (x, y, z, 1, |p|^2) whose values are, per
    triangle: the plane distance (1), the three inside tests (3), the three edge
    parameters before clamping (3), ``|p - S_e|^2`` (3) and ``|E_e|^2`` (3) -- one
    batched matrix product gives everything a candidate's distance needs.
    ``gw`` (T, 7, 3): S (3), E (3) and the unit normal, to rebuild the closest point."""
    s = v[f] - center
    e = s[:, [1, 2, 0]] - s
    cr = np.cross(e[:, 0], -e[:, 2])
    n = cr / np.linalg.norm(cr, axis=1, keepdims=True)
    m = np.cross(n[:, None, :], e)
    el = np.einsum("tec,tec->te", e, e)
    il = 1.0 / np.maximum(el, 1e-300)
    aff = np.zeros((len(f), 13, 5))
    aff[:, 0, :3] = n
    aff[:, 0, 3] = -np.einsum("tc,tc->t", n, s[:, 0])
    aff[:, 1:4, :3] = m
    aff[:, 1:4, 3] = -np.einsum("tec,tec->te", m, s)
    aff[:, 4:7, :3] = e * il[:, :, None]
    aff[:, 4:7, 3] = -np.einsum("tec,tec->te", e, s) * il
    aff[:, 7:10, :3] = -2.0 * s
    aff[:, 7:10, 3] = np.einsum("tec,tec->te", s, s)
    aff[:, 7:10, 4] = 1.0
    aff[:, 10:13, 3] = el
    gw = np.concatenate([s, e, n[:, None, :]], axis=1)
    return aff, np.ascontiguousarray(gw)


# -----------------------------------------------------------------------------
# Mesh cleaning, orientation and pseudo-normals


def _edge_pairs(f: np.ndarray, n_vertices: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Half-edges paired by undirected edge: (E, 2) half-edge ids (3 * tri + corner) and,
    per half-edge, its undirected edge id. Raises ValueError unless every edge has
    exactly two triangles."""
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * np.int64(n_vertices) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    counts = np.diff(np.r_[starts, len(ks)])
    if np.any(counts != 2):
        bad = int(np.count_nonzero(counts != 2))
        raise ValueError(
            f"obstacle '{name}' is not a closed mesh: {bad} edge(s) are not shared by exactly two triangles"
        )
    pairs = order.reshape(-1, 2)
    edge_id = np.empty(len(key), dtype=np.int64)
    edge_id[order] = np.repeat(np.arange(len(pairs)), 2)
    return pairs, edge_id


def _orient(v: np.ndarray, f: np.ndarray, name: str) -> np.ndarray:
    """Consistently oriented copy of ``f`` with every connected part facing outward."""
    t_count = len(f)
    pairs, _ = _edge_pairs(f, len(v), name)
    a = f.ravel()
    f1, f2 = pairs[:, 0] // 3, pairs[:, 1] // 3
    # Two triangles are consistent when they traverse their shared edge in opposite
    # directions; parity 1 means one of them must flip.
    parity = (a[pairs[:, 0]] == a[pairs[:, 1]]).astype(np.int8)
    graph = coo_matrix((np.ones(len(pairs)), (f1, f2)), shape=(t_count, t_count)).tocsr()
    n_comp, labels = connected_components(graph, directed=False)
    pred = np.arange(t_count)
    roots = np.unique(labels, return_index=True)[1]
    for root in roots:  # one breadth-first tree per connected part (a handful)
        order, p = breadth_first_order(graph, int(root), directed=False, return_predecessors=True)
        pred[order[1:]] = p[order[1:]]
    # Parity of each tree edge (child, parent), looked up by sorted triangle pair.
    lo, hi = np.minimum(f1, f2), np.maximum(f1, f2)
    pk = lo * t_count + hi
    srt = np.argsort(pk)
    child = np.arange(t_count)
    ck = np.minimum(child, pred) * t_count + np.maximum(child, pred)
    pos = np.searchsorted(pk[srt], ck)
    pos = np.minimum(pos, len(pk) - 1)
    acc = np.where(pred == child, 0, parity[srt][pos]).astype(np.int8)
    anc = pred.copy()
    while True:  # pointer jumping: parity from each triangle to its part's root
        nxt = anc[anc]
        if np.array_equal(nxt, anc):
            break
        acc ^= acc[anc]
        anc = nxt
    f = f.copy()
    flip = acc.astype(bool)
    f[flip] = f[flip][:, [0, 2, 1]]
    pairs, _ = _edge_pairs(f, len(v), name)  # corners moved: pair the half-edges again
    a = f.ravel()
    if np.any(a[pairs[:, 0]] == a[pairs[:, 1]]):
        raise ValueError(f"obstacle '{name}' cannot be oriented consistently (non-orientable surface)")
    s = v[f]
    vol = np.einsum("tc,tc->t", s[:, 0], np.cross(s[:, 1], s[:, 2])) / 6.0
    comp_vol = np.bincount(labels, weights=vol, minlength=n_comp)
    inward = comp_vol[labels] < 0.0
    f[inward] = f[inward][:, [0, 2, 1]]
    return f


def _pseudo_normals(v: np.ndarray, f: np.ndarray, degenerate: np.ndarray) -> np.ndarray:
    """(T, 7, 3) unit pseudo-normals per feature: face, edges 0..2, vertices 0..2."""
    s = v[f]
    cr = np.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0])
    ln = np.linalg.norm(cr, axis=1, keepdims=True)
    n = np.where(degenerate[:, None], 0.0, cr / np.maximum(ln, 1e-300))
    # Edge pseudo-normals: sum of the two adjacent face normals.
    _, edge_id = _edge_pairs(f, len(v), "")
    n_rep = np.repeat(n, 3, axis=0)
    esum = np.stack([np.bincount(edge_id, weights=n_rep[:, c]) for c in range(3)], axis=1)
    en = esum[edge_id].reshape(-1, 3, 3)
    # Vertex pseudo-normals: face normals weighted by the incident angle.
    u = s[:, [1, 2, 0]] - s
    w = s[:, [2, 0, 1]] - s
    ang = np.arctan2(np.linalg.norm(np.cross(u, w), axis=2), np.einsum("tkc,tkc->tk", u, w))
    contrib = (ang[:, :, None] * n[:, None, :]).reshape(-1, 3)
    vid = f.ravel()
    vsum = np.stack([np.bincount(vid, weights=contrib[:, c], minlength=len(v)) for c in range(3)], axis=1)
    vn = vsum[f]
    pn = np.concatenate([n[:, None, :], en, vn], axis=1)
    ln = np.linalg.norm(pn, axis=2, keepdims=True)
    fallback = np.broadcast_to(n[:, None, :], pn.shape)
    return np.where(ln > 1e-12, pn / np.maximum(ln, 1e-300), fallback)


def _pieces(v: np.ndarray, f: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroids of barycentric sub-triangles no larger than ``size`` (centroid-to-vertex
    radius), their parent triangle, and the largest piece radius."""
    s = v[f]
    cen = s.mean(axis=1)
    rho = np.linalg.norm(s - cen[:, None], axis=2).max(axis=1)
    level = np.maximum(1, np.ceil(rho / size)).astype(np.int64)
    points, parents = [], []
    for n in np.unique(level):  # a loop over subdivision levels, not triangles
        sel = np.flatnonzero(level == n)
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        up = i + j <= n - 1
        dn = i + j <= n - 2
        bu = np.r_[i[up] + 1.0 / 3.0, i[dn] + 2.0 / 3.0] / n
        bv = np.r_[j[up] + 1.0 / 3.0, j[dn] + 2.0 / 3.0] / n
        a = s[sel, 0][:, None]
        points.append((a + bu[None, :, None] * (s[sel, 1] - s[sel, 0])[:, None]
                       + bv[None, :, None] * (s[sel, 2] - s[sel, 0])[:, None]).reshape(-1, 3))
        parents.append(np.repeat(sel, len(bu)))
    return np.concatenate(points), np.concatenate(parents), float((rho / level).max())


def _offsets(radius: int) -> np.ndarray:
    """Lattice offsets within ``radius`` (Chebyshev), origin excluded, nearest first."""
    r = np.arange(-radius, radius + 1)
    off = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    off = off[np.any(off != 0, axis=1)]
    return off[np.argsort((off * off).sum(axis=1), kind="stable")]


def _dedupe_rows(a: np.ndarray, k: int) -> np.ndarray:
    """Per row, the first ``k`` distinct non-negative entries of ``a`` in their order, -1 padded."""
    o = np.argsort(a, axis=1, kind="stable")
    s = np.take_along_axis(a, o, axis=1)
    later = np.zeros(a.shape, dtype=bool)
    later[:, 1:] = s[:, 1:] == s[:, :-1]
    dup = np.empty_like(later)
    np.put_along_axis(dup, o, later, axis=1)
    keep = ~dup & (a >= 0)
    pos = np.cumsum(keep, axis=1) - 1
    out = np.full((len(a), k), -1, dtype=a.dtype)
    rows, cols = np.nonzero(keep & (pos < k))
    out[rows, pos[rows, cols]] = a[rows, cols]
    return out


# -----------------------------------------------------------------------------


class MeshObstacle:
    """A closed (watertight), possibly non-convex triangle mesh as a solid obstacle.

    ``vertices`` (V, 3) and ``triangles`` (T, 3) are in the skeleton's space. ``cell`` is
    the lattice spacing (default: about 64,000 lattice points over the bounds plus
    margin); ``margin`` how far beyond the mesh bounds the lattice reaches (default 10 %
    of the bounding-box diagonal) -- queries farther out get a bounding-box lower bound
    (see the module docstring). ``max_candidates`` is the per-voxel candidate count
    (default 10, up to 32 for triangles smaller than a cell), ``wide_candidates`` that
    of voxels near the medial axis.

    Attributes: ``name``; ``vertices`` (V, 3) float64 (welded, input order kept);
    ``triangles`` (T, 3) int64 (re-oriented outward, index-degenerate ones dropped);
    ``bounds`` (2, 3); ``diagonal``; ``cell``; ``margin``; ``error_bound`` and
    ``grid_tolerance`` (the grid's guaranteed and measured errors).
    Raises ValueError for an empty, open or non-orientable mesh.
    """

    def __init__(
        self,
        vertices: np.ndarray,
        triangles: np.ndarray,
        name: str = "",
        cell: float | None = None,
        *,
        margin: float | None = None,
        max_candidates: int | None = None,
        wide_candidates: int = 64,
    ):
        self.name = str(name)
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        label = self.name or "mesh"
        if len(v) == 0 or len(f) == 0:
            raise ValueError(f"obstacle '{label}' has no triangles")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"obstacle '{label}' has non-finite vertex coordinates")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"obstacle '{label}' has triangle indices out of range")
        # Weld exact duplicates (e.g. STL soups) and drop triangles repeating a vertex.
        _, first, inv = np.unique(v, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        v = v[first[order]]  # input order kept (identical without duplicates)
        f = rank[inv.reshape(-1)][f]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
        if len(f) == 0:
            raise ValueError(f"obstacle '{label}' has no non-degenerate triangles")
        f = _orient(v, f, label)
        self.vertices = v
        self.triangles = f
        self.bounds = np.stack([v.min(axis=0), v.max(axis=0)])
        diag = float(np.linalg.norm(self.bounds[1] - self.bounds[0]))
        if diag <= 0.0:
            raise ValueError(f"obstacle '{label}' has zero extent")
        self.diagonal = diag

        s = v[f]
        cr = np.linalg.norm(np.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0]), axis=1)
        longest = np.max(np.linalg.norm(s[:, [1, 2, 0]] - s, axis=2), axis=1)
        degenerate = cr <= 1e-12 * longest * longest
        keep = np.flatnonzero(~degenerate)
        if len(keep) == 0:
            raise ValueError(f"obstacle '{label}' has only zero-area triangles")
        pn = _pseudo_normals(v, f, degenerate)
        fk = f[keep]
        self._geo, self._il = _tri_tables(v, fk)
        self._pn = np.ascontiguousarray(pn[keep])  # (Tk, 7, 3)
        self._fk = fk
        self._geo32 = self._il32 = None
        self._center = 0.5 * (self.bounds[0] + self.bounds[1])
        self._half = 0.5 * (self.bounds[1] - self.bounds[0])
        self._aff, self._gw = _query_tables(v, fk, self._center)

        # Lattice over bounds + margin.
        self.margin = float(margin) if margin is not None else _MARGIN_FRACTION * diag
        if self.margin < 0:
            raise ValueError("margin must be >= 0")
        lo = self.bounds[0] - self.margin
        ext = (self.bounds[1] - self.bounds[0]) + 2.0 * self.margin
        if cell is None:
            vol = float(np.prod(np.maximum(ext, diag * 1e-3)))
            cell = max((vol / _TARGET_POINTS) ** (1.0 / 3.0), diag / 400.0)
        cell = float(cell)
        if not cell > 0.0:
            raise ValueError("cell must be > 0")
        dims = np.maximum(np.ceil(ext / cell).astype(np.int64) + 1, 2)
        if int(np.prod(dims)) > 8_000_000:
            raise ValueError(f"obstacle '{label}': cell {cell:g} gives too many lattice points")
        self.cell = cell
        self._origin = lo - 0.5 * ((dims - 1) * cell - ext)
        self._dims = dims
        self._umax = (dims - 1).astype(np.float64)
        self._inv_cell = 1.0 / cell
        self._strides = np.array([dims[1] * dims[2], dims[2], 1], dtype=np.int64)
        if max_candidates is None:
            # About as many triangles as a voxel's neighbourhood holds: more for
            # triangles smaller than a cell.
            size2 = float(np.median(cr[keep]))  # 2 x area: a typical triangle's size squared
            max_candidates = int(np.clip(np.ceil(8.0 * cell * cell / size2), 10, 32))
        self._build(max(1, int(max_candidates)), max(1, int(wide_candidates)))

    # --- construction ----------------------------------------------------------------
    def _lattice_points(self) -> np.ndarray:
        axes = [self._origin[i] + self.cell * np.arange(self._dims[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    def _pair_dist2(self, pts: np.ndarray, rows: np.ndarray, tris: np.ndarray) -> np.ndarray:
        """Squared distances of the pairs (pts[rows], triangle tris), in float32 (the
        construction only ranks candidates with them), in cache-sized chunks."""
        if self._geo32 is None:
            self._geo32 = self._geo.astype(np.float32)
            self._il32 = self._il.astype(np.float32)
        pt = np.ascontiguousarray(pts.T, dtype=np.float32)
        out = np.empty(len(rows))
        for s in range(0, len(rows), _CHUNK):  # chunks of pairs, bounded memory
            r, t = rows[s:s + _CHUNK], tris[s:s + _CHUNK]
            out[s:s + _CHUNK] = _dist2(pt[:, r], self._geo32[:, :, t], self._il32[:, t])
        return out

    def _search(self, tree, parent, rho, pts, kq):
        """The ``kq`` nearest triangle pieces of ``pts``: their distinct parent triangles
        sorted by exact distance (-1 padded), the squared distances, and how much the
        true nearest distance may lie below the first (a triangle not found lies at
        least k-th piece distance - piece radius away)."""
        m = len(pts)
        cd, ci = tree.query(pts, k=kq, workers=-1)
        cd = cd.reshape(m, kq)
        par = np.sort(parent[ci.reshape(m, kq)], axis=1)
        first = np.ones(par.shape, dtype=bool)
        first[:, 1:] = par[:, 1:] != par[:, :-1]
        rr, cc = np.nonzero(first)
        d2 = np.full(par.shape, np.inf)
        d2[rr, cc] = self._pair_dist2(pts, rr, par[rr, cc])
        order = np.argsort(d2, axis=1)
        d2 = np.take_along_axis(d2, order, axis=1)
        par = np.where(np.isfinite(d2), np.take_along_axis(par, order, axis=1), -1)
        if kq >= len(parent):
            return par, d2, np.zeros(m)
        return par, d2, np.maximum(0.0, np.sqrt(d2[:, 0]) - (cd[:, -1] - rho))

    def _build(self, max_k: int, wide_k: int) -> None:
        pts = self._lattice_points()
        m = len(pts)
        tk = self._geo.shape[2]
        self._wide_slot = None
        self._wide = None
        if tk <= max_k:
            # Small mesh: every triangle is a candidate everywhere; exact brute force.
            rows = np.repeat(np.arange(m), tk)
            tris = np.tile(np.arange(tk), m)
            d2 = self._pair_dist2(pts, rows, tris).reshape(m, tk)
            best = np.argmin(d2, axis=1)
            lists = np.broadcast_to(np.arange(tk, dtype=np.int64), (m, tk))
            unc_pt = np.zeros(m)
            self.medial_fraction = 0.0
        else:
            if tk <= _BRUTE_T:
                # Few triangles: exact distances to all of them, sorted.
                rows = np.repeat(np.arange(m), tk)
                d2 = self._pair_dist2(pts, rows, np.tile(np.arange(tk), m)).reshape(m, tk)
                order = np.argsort(d2, axis=1)
                par = order[:, :_SEARCH_K]
                unc_pt = np.zeros(m)
            else:
                cent, parent, rho = _pieces(self.vertices, self._fk, _PIECE * self.cell)
                tree = cKDTree(cent)
                kq = min(_SEARCH_K, len(cent))
                par, d2, unc_pt = self._search(tree, parent, rho, pts, kq)
                # Near the surface, where contacts are decided, search wider where the
                # nearest triangle is not certified (small triangles crowding the search).
                for wide in (8 * kq,):
                    redo = np.flatnonzero((unc_pt > _UNC_TOL * self.cell)
                                          & (d2[:, 0] < (_BAND * self.cell) ** 2))
                    if len(redo) == 0 or kq >= len(cent):
                        break
                    p2, d22, u2 = self._search(tree, parent, rho, pts[redo], min(wide, len(cent)))
                    par[redo], d2[redo], unc_pt[redo] = p2[:, :kq], d22[:, :kq], u2
            best = par[:, 0]
            lists = par[:, :max_k].copy()
            if lists.shape[1] < max_k:
                lists = np.concatenate([lists, np.full((m, max_k - lists.shape[1]), -1)], axis=1)
            # Near the medial axis (the feet of neighbouring lattice points far apart) the
            # nearest triangles all lie on one side; there a wide list gathers the nearest
            # triangles of the lattice points around (directions all around).
            bt = best.astype(np.int64)
            _, foot, _ = _closest(pts.T, self._geo[:, :, bt], self._il[:, bt])
            foot = foot.T
            ijk = np.stack(np.unravel_index(np.arange(m), tuple(self._dims)), axis=1)
            off1 = _offsets(1)
            spread = np.zeros(m)
            for o in off1:  # 26 neighbour offsets
                nb = np.minimum(np.maximum(ijk + o, 0), self._dims - 1) @ self._strides
                np.maximum(spread, np.linalg.norm(foot[nb] - foot, axis=1), out=spread)
            medial = np.flatnonzero(spread > _MEDIAL_SPREAD * self.cell)
            self.medial_fraction = len(medial) / m
            if len(medial):
                off2 = _offsets(2)
                nb = (np.minimum(np.maximum(ijk[medial, None, :] + off2[None], 0), self._dims - 1)
                      @ self._strides)
                head = min(8, max_k)
                merged = np.concatenate([par[medial, :head], best[nb], par[medial, head:]], axis=1)
                self._wide = np.ascontiguousarray(_dedupe_rows(merged, wide_k), dtype=np.int32)
                self._wide = np.where(self._wide < 0, self._wide[:, :1], self._wide)
                self._wide_slot = np.full(m, -1, dtype=np.int32)
                self._wide_slot[medial] = np.arange(len(medial), dtype=np.int32)
            lists = np.where(lists < 0, lists[:, :1], lists)
        self._lists = np.ascontiguousarray(lists, dtype=np.int32)
        # Exact signed values at the lattice points (sign from the pseudo-normals).
        bt = np.asarray(best, dtype=np.int64)
        d2, q, feat = _closest(pts.T, self._geo[:, :, bt], self._il[:, bt])
        sign = np.where(((pts.T - q) * self._pn[bt, feat].T).sum(0) < 0.0, -1.0, 1.0)
        dist = np.sqrt(d2)
        # Grid values are the lower end of each lattice value's interval: outside, the
        # true distance may be up to ``unc`` below the nearest triangle found.
        self._grid = np.where(sign > 0.0, np.maximum(dist - unc_pt, 0.0), -dist)
        # |trilinear - exact| <= sqrt(3)/2 cell for a 1-Lipschitz function, plus the
        # largest uncertainty of a lattice value near the surface (deep inside, where
        # many triangles are about as far, lattice values can be a little too deep).
        self._e_low = _SQRT3_2 * self.cell
        band = np.abs(self._grid) <= 4.0 * self.cell
        self.error_bound = self._e_low + (float(np.max(unc_pt[band])) if band.any() else 0.0)
        self._grid3 = self._grid.reshape(tuple(self._dims))
        self._buffers: dict[tuple[int, int], tuple] = {}
        self._lat0 = -self._origin * self._inv_cell  # lattice coordinates of the origin
        self._center_u_cell = self._center - self._origin  # u * cell - this = p - centre
        self._big = 1e6 * (self.diagonal + self.margin)
        self._tiny = 1e-12 * self.diagonal
        # Per triangle and edge k: S_k, E_k and the face normal; per triangle, edge k,
        # (t > 0), (t >= 1) and "inside": the pseudo-normal of the closest feature (start
        # vertex, edge, end vertex, or the face when inside).
        gw, pn = self._gw, self._pn
        self._zse = np.ascontiguousarray(np.concatenate(
            [gw[:, 0:3], gw[:, 3:6], np.repeat(gw[:, None, 6], 3, axis=1)], axis=2))
        zpn = np.empty((len(gw), 3, 2, 2, 2, 3))
        for e in range(3):
            zpn[:, e, :, :, 1] = pn[:, None, None, 0]
            for s1, s2, feat in ((0, 0, 4 + e), (1, 0, 1 + e), (1, 1, 4 + (e + 1) % 3), (0, 1, 1 + e)):
                zpn[:, e, s1, s2, 0] = pn[:, feat]
        self._zpn = zpn
        self.grid_tolerance = min(self._interpolation_error(), self.error_bound)

    def _interpolation_error(self) -> float:
        """Twice the largest trilinear error at the centres of the cells near the surface
        (where the error of a smooth SDF peaks) -- a measured, not a guaranteed, bound."""
        g = self._grid3
        n0, n1, n2 = g.shape
        lo = np.minimum.reduce([np.abs(g[i:n0 - 1 + i, j:n1 - 1 + j, k:n2 - 1 + k])
                                for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        cells = np.argwhere(lo <= 2.0 * self.cell)
        if len(cells) == 0:
            return self._e_low
        if len(cells) > 20_000:  # a subset is plenty
            cells = cells[np.random.default_rng(0).choice(len(cells), 20_000, replace=False)]
        u = cells + 0.5
        p = self._origin + u * self.cell
        exact = self._exact_chunked(p - self._center, u)[0]
        interp = map_coordinates(self._grid3, u.T, order=1, prefilter=False)
        return 2.0 * float(np.max(np.abs(interp - exact))) + 1e-9 * self.diagonal

    # --- queries --------------------------------------------------------------------
    @property
    def triangle_count(self) -> int:
        return len(self.triangles)

    def _outside(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the mesh bounding box (P,) and "outside the lattice" mask (P,)."""
        o = np.maximum(np.maximum(self.bounds[0] - p, p - self.bounds[1]), 0.0)
        u = (p - self._origin) * self._inv_cell
        out = ((u < 0.0) | (u > self._umax)).any(axis=1)
        return np.sqrt(np.einsum("ij,ij->i", o, o)), out

    def _rank(self, ph: np.ndarray, cand: np.ndarray):
        """The nearest of each point's candidate triangles (n, K): the triangle (n,) and,
        for it, the 13 affine values (n, 13), clamped edge parameters (n, 3), edge
        squared distances (n, 3) and the inside test (n,)."""
        n, k = cand.shape
        L = np.matmul(self._aff[cand].reshape(n, 13 * k, 5), ph).reshape(n * k, 13)
        tr = L[:, 4:7]
        t = np.minimum(np.maximum(tr, 0.0), 1.0)
        de = L[:, 7:10] + L[:, 10:13] * (t * (t - 2.0 * tr))
        ins = np.minimum(np.minimum(L[:, 1], L[:, 2]), L[:, 3]) >= 0.0
        pl = L[:, 0]
        d2 = np.where(ins, pl * pl, np.minimum(np.minimum(de[:, 0], de[:, 1]), de[:, 2]))
        w = np.argmin(d2.reshape(n, k), axis=1) + np.arange(0, n * k, k)
        return cand.reshape(-1)[w], L[w], t[w], de[w], ins[w]

    def _exact(self, pc: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact signed distance and outward unit normal of points ``pc`` (relative to
        the bounds centre) with lattice coordinates ``u`` (within the lattice, or
        clamped to it: then the boundary voxel's candidates give a true distance to the
        mesh, an upper bound)."""
        n = len(pc)
        vox = (u + 0.5).astype(np.intp) @ self._strides
        ph = np.empty((n, 5, 1))  # (x, y, z, 1, |p|^2)
        ph[:, :3, 0] = pc
        ph[:, 3:, 0] = 1.0
        np.einsum("ij,ij->i", pc, pc, out=ph[:, 4, 0])
        tri, L, t, de, ins = self._rank(ph, self._lists[vox])
        if self._wide_slot is not None:
            slot = self._wide_slot[vox]
            if slot.max() >= 0:  # voxels near the medial axis: the wide candidate lists
                w = np.flatnonzero(slot >= 0)
                tri[w], L[w], t[w], de[w], ins[w] = self._rank(ph[w], self._wide[slot[w]])
        k = np.argmin(de, axis=1)
        tk = t[np.arange(n), k]
        # Closest feature: the face, or on edge k its start vertex (t = 0), the edge or
        # its end vertex (t = 1). The table row holds S_k, E_k, the face normal and the
        # feature's pseudo-normal.
        z = self._zse[tri, k]
        pn = self._zpn[tri, k, (tk > 0.0).view(np.int8), (tk >= 1.0).view(np.int8), ins.view(np.int8)]
        diff = np.where(ins[:, None], L[:, 0:1] * z[:, 6:9], pc - z[:, 0:3] - tk[:, None] * z[:, 3:6])
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        sign = np.copysign(1.0, np.einsum("ij,ij->i", diff, pn))
        normal = diff * (sign / np.maximum(dist, self._tiny))[:, None]
        if dist.min() <= self._tiny:  # on the surface: the pseudo-normal
            on = dist <= self._tiny
            normal[on] = pn[on]
        return sign * dist, normal

    def _exact_chunked(self, pc: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_exact` in chunks of points, bounding the memory of large batches."""
        if len(pc) <= _QUERY_CHUNK:
            return self._exact(pc, u)
        parts = [self._exact(pc[i:i + _QUERY_CHUNK], u[i:i + _QUERY_CHUNK])
                 for i in range(0, len(pc), _QUERY_CHUNK)]  # a loop over chunks, not points
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _box_normal(self, p: np.ndarray, lb: np.ndarray) -> np.ndarray:
        q = np.minimum(np.maximum(p, self.bounds[0]), self.bounds[1])
        return (p - q) / np.maximum(lb, 1e-300)[:, None]

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P,) signed distance (negative inside) and (P, 3) unit outward normal -- the
        direction that moves a point out of / away from the mesh (the SDF gradient).

        Exact within ``margin`` of the mesh bounds (the lattice); farther out the
        distance to the bounding box (a lower bound) and its normal."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        lb, outside = self._outside(p)
        sdf = lb.copy()
        nrm = self._box_normal(p, lb)
        ii = np.flatnonzero(~outside)
        if len(ii):
            q = p[ii]
            sdf[ii], nrm[ii] = self._exact_chunked(q - self._center, (q - self._origin) * self._inv_cell)
        return sdf, nrm

    def capsule_contacts(
        self, a: np.ndarray, b: np.ndarray, radius: np.ndarray, samples: int = 5
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contacts of capsules with axis ``a[i] -> b[i]`` (C, 3) and ``radius[i]``.

        The axis is sampled at ``samples`` evenly spaced points (both ends included);
        the deepest sample (least signed distance) defines the contact:
        depth = max(0, radius - sdf) (C,), push-out unit normal (C, 3) -- the SDF
        gradient there, zero where depth is 0 -- and the deepest axis point (C, 3)
        (without contact: the sample the grid finds nearest the obstacle).

        Every sample gets the trilinear grid value (``margin`` beyond the lattice, a
        lower bound); only samples within ``grid_tolerance`` of contact and of their
        capsule's least grid value are evaluated exactly, so depths and normals are
        exact while frames without contacts cost one interpolation. (The tolerance is
        measured, not guaranteed: a contact shallower than the grid's error in excess of
        it could be missed for a frame.) Samples beyond the lattice that still count (a
        radius larger than ``margin``) are screened with the bounding box and evaluated
        with the nearest voxel's candidates (a true distance, an upper bound)."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        rad = np.asarray(radius, dtype=np.float64)
        c = len(a)
        s = int(samples)
        if c == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        key = (c, s)
        buf = self._buffers.get(key)
        if buf is None:  # per shape: the sample weights (in cells) and row offsets
            t = np.linspace(0.0, 1.0, s) if s > 1 else np.array([0.5])
            buf = self._buffers[key] = (np.stack([1.0 - t, t], axis=1) * self._inv_cell,
                                        np.arange(0, c * s, s))
        w, offs = buf
        if rad.ndim == 0:
            rad = np.full(c, float(rad))
        ab = np.empty((c, 2, 3))
        ab[:, 0] = a
        ab[:, 1] = b
        # Samples in lattice coordinates, (C * S, 3).
        u = (w @ ab).reshape(-1, 3) + self._lat0
        val = map_coordinates(self._grid3, u.T, order=1, mode="constant", cval=self.margin,
                              prefilter=False).reshape(c, s)
        # Samples that can be in contact and be their capsule's deepest, by the grid
        # tolerance: within it of the radius and of the capsule's least grid value.
        e = self.grid_tolerance
        cand = val < (rad + e)[:, None]
        flat = np.zeros(0, dtype=np.intp)  # the samples evaluated exactly
        if cand.any():
            cand &= val <= np.minimum.reduce(val, axis=1)[:, None] + e
            flat = np.flatnonzero(cand)
            pc = u[flat] * self.cell - self._center_u_cell
            # Beyond the lattice the grid only knows "at least margin": there the
            # distance to the bounding box decides (radii larger than the margin).
            uf = u[flat]
            out = val.reshape(-1)[flat] >= self.margin
            if out.any():
                o = np.maximum(np.abs(pc) - self._half, 0.0)
                keep = ~out | (np.einsum("ij,ij->i", o, o) < (rad[flat // s] + e) ** 2)
                flat, pc = flat[keep], pc[keep]
                uf = np.minimum(np.maximum(uf[keep], 0.0), self._umax)
        if len(flat):
            sd, nr = self._exact_chunked(pc, uf)
            # Exact values where evaluated, elsewhere the grid value far above them: one
            # argmin picks a capsule's deepest exact sample, else its least grid value.
            ex = val.reshape(-1) + self._big
            ex[flat] = sd
            jj = np.argmin(ex.reshape(c, s), axis=1) + offs
            depth = np.maximum(rad - ex[jj], 0.0)
            full = np.zeros((c * s, 3))
            full[flat] = nr
            normal = full[jj] * (depth > 0.0)[:, None]
        else:
            jj = np.argmin(val, axis=1) + offs
            depth = np.zeros(c)
            normal = np.zeros((c, 3))
        return depth, normal, u[jj] * self.cell + self._origin


class ObstacleSet:
    """Several obstacles queried together; each query answers for the nearest obstacle
    (least signed distance) or, for capsules, the deepest contact."""

    def __init__(self, obstacles: list[MeshObstacle]):
        self.obstacles = list(obstacles)
        self.triangle_count = int(sum(o.triangle_count for o in self.obstacles))
        if self.obstacles:
            self.bounds = np.stack([
                np.min([o.bounds[0] for o in self.obstacles], axis=0),
                np.max([o.bounds[1] for o in self.obstacles], axis=0),
            ])
        else:
            self.bounds = np.zeros((2, 3))

    def __len__(self) -> int:
        return len(self.obstacles)

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P,) least signed distance over the obstacles and (P, 3) its outward normal;
        +inf and zero normals without obstacles."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        sdf = np.full(len(p), np.inf)
        nrm = np.zeros((len(p), 3))
        for ob in self.obstacles:  # a loop over a handful of obstacles
            d, n = ob.signed_distance(p)
            closer = d < sdf
            sdf[closer] = d[closer]
            nrm[closer] = n[closer]
        return sdf, nrm

    def capsule_contacts(
        self, a: np.ndarray, b: np.ndarray, radius: np.ndarray, samples: int = 5
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per capsule, the deepest contact over all obstacles (see
        :meth:`MeshObstacle.capsule_contacts`). Obstacles whose bounds no capsule comes
        near are skipped with a bounding-box test."""
        if len(self.obstacles) == 1:
            return self.obstacles[0].capsule_contacts(a, b, radius, samples)
        a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
        c = len(a)
        rad = np.broadcast_to(np.asarray(radius, dtype=np.float64), (c,))
        depth = np.zeros(c)
        normal = np.zeros((c, 3))
        point = 0.5 * (a + b)
        lo = np.minimum(a, b) - rad[:, None]
        hi = np.maximum(a, b) + rad[:, None]
        for ob in self.obstacles:  # a loop over a handful of obstacles
            if not ((lo <= ob.bounds[1]) & (hi >= ob.bounds[0])).all(axis=1).any():
                continue
            d, n, pt = ob.capsule_contacts(a, b, rad, samples)
            deeper = d > depth
            depth[deeper] = d[deeper]
            normal[deeper] = n[deeper]
            point[deeper] = pt[deeper]
        return depth, normal, point
