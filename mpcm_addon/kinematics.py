"""Single-pose forward kinematics and Jacobians in DOF space, for the per-frame loop.

Everything is vectorised over bones (FK by pointer jumping) and over DOFs: the
Jacobian of K points with respect to all n DOFs is one ``(K, 3, n)`` array.

DOF directions: a location DOF moves its bone along a fixed axis of the parent frame;
a twist DOF turns the bone about its twist axis; a swing DOF turns it about the swing
basis vector mapped through the left Jacobian of SO(3), which makes the Jacobian
exact, so one damped IK step per frame converges.
"""

from __future__ import annotations

import numpy as np

from .dofs import DofLayout
from .rotations import quat_to_matrix
from .skeleton import Motion, Skeleton
from .soa import sum_last


_LEVI = np.zeros((3, 3, 3))  # Levi-Civita symbol: skew(v)[i, j] = LEVI[i, j, k] v[k]
_LEVI[0, 2, 1] = _LEVI[1, 0, 2] = _LEVI[2, 1, 0] = 1.0
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = -1.0
_SKEW = np.ascontiguousarray(_LEVI.reshape(9, 3).T)  # (3, 9): v @ _SKEW is skew(v) flattened (one matmul)


_NO_POINTS = (np.zeros((0, 3)), np.zeros(0, dtype=np.int64))


class PoseKinematics:
    def __init__(self, skeleton: Skeleton, layout: DofLayout, template: Motion, ignored=()) -> None:
        """``ignored``: bones that are not body parts (``body.helper_bones``); the ground
        test (:meth:`below`) leaves their heads and tips out."""
        self.skeleton = skeleton
        self.body = ~np.isin(np.arange(skeleton.bone_count), np.asarray(ignored, dtype=np.int64))
        self.layout = layout
        self.quats = template.quats[0].copy()  # channels the DOFs do not cover are constant
        self.locs = template.locs[0].copy()
        self.ancestor = skeleton.ancestor
        self.depth = skeleton.depth
        self.dof_bone = layout.bone_of_dof
        self.split = 3 * len(layout.rot_bones)
        self.has_tip = skeleton.has_tip
        self._prepare_frame()

    # --- the fast single-pose path used every frame -----------------------------------
    def _prepare_frame(self) -> None:
        """Precompute everything about a pose that the DOFs do not change."""
        sk, lay = self.skeleton, self.layout
        rb, lb = lay.rot_bones, lay.loc_bones
        count = sk.bone_count
        local_rot = np.matmul(sk.rest_rotation, quat_to_matrix(self.quats))
        self._pre = np.matmul(sk.rest_rotation[rb], quat_to_matrix(lay.ref_quat))  # rest @ ref
        base = np.zeros((count, 4, 4))
        base[:, :3, :3] = local_rot
        base[:, :3, 3] = sk.rest_offset + np.einsum("bij,bj->bi", sk.rest_rotation, self.locs)
        base[:, 3, 3] = 1.0
        axis = lay.basis[:, 2]
        skew = np.einsum("ijk,rk->rij", _LEVI, axis)
        # rest @ ref @ twist = pre + sin(phi) pre K + (1 - cos(phi)) pre K^2: one matmul fewer per frame.
        self._pre_k, self._pre_k2 = self._pre @ skew, self._pre @ (skew @ skew)
        self._u, self._w, self._a = lay.basis[:, 0], lay.basis[:, 1], axis
        # Pointer jumping: after step k every bone's transform spans 2^k parent links.
        # The FK runs on the bones sorted by depth: the bones a step updates (those at
        # least 2^k deep) are then a suffix, a slice rather than a gather and a scatter.
        depth_max = int(self.depth.max(initial=0))
        order = np.argsort(self.depth, kind="stable")
        slot = np.empty(count, dtype=np.int64)
        slot[order] = np.arange(count)  # where bone b sits in the sorted order
        self._fk_slot, self._fk_rb, self._fk_lb = slot, slot[rb], slot[lb]
        anc = np.where(sk.parents[order] >= 0, slot[np.maximum(sk.parents[order], 0)], -1)
        self._jumps = []
        for _ in range(int(np.ceil(np.log2(depth_max + 1))) if depth_max else 0):
            idx = np.flatnonzero(anc >= 0)
            start = int(idx[0]) if len(idx) else count
            assert np.array_equal(idx, np.arange(start, count))  # a suffix, by the sort
            self._jumps.append((start, anc[idx]))
            anc = np.where(anc >= 0, anc[np.maximum(anc, 0)], -1)
        self._base_sorted = base[order]
        self._parent_safe = np.maximum(sk.parents, 0)
        self._is_root = sk.parents < 0
        self._parent_rb, self._rb_is_root = self._parent_safe[rb], self._is_root[rb]
        self._parent_lb, self._lb_is_root = self._parent_safe[lb], self._is_root[lb]
        self._tip_bones = np.flatnonzero(self.has_tip & self.body)
        self._body_heads = np.flatnonzero(self.body)
        self._point_bones = np.concatenate((self._body_heads, self._tip_bones))  # owner of each body point
        self._tip_h = np.concatenate((sk.tips[self._tip_bones], np.ones((len(self._tip_bones), 1))), axis=1)
        self._rb3 = np.repeat(rb, 3)  # the pivot of each rotation DOF: its bone's head
        self._perp = np.array([[0.0, 1.0], [-1.0, 0.0]])  # (su, sw) @ perp = (-sw, su)
        self._eye = np.eye(3)
        self._uw = np.stack((lay.basis[:, 0], lay.basis[:, 1]), axis=1)  # (R, 2, 3)
        self._rest_rot_lb = sk.rest_rotation[lb]
        self._rest_off_lb = sk.rest_offset[lb]
        self._nan_pivots = np.full((3 * len(lb), 3), np.nan)
        self._anc_dof = np.ascontiguousarray(self.ancestor[self.dof_bone])  # (n, B): DOF moves bone
        # Falloff weights per bone, before overrides: row c is the weight of each DOF for a force on c.
        da = self.depth[self.dof_bone][None, :] + 1.0
        self._falloff_rows = np.minimum(da / (self.depth[:, None] + 1.0), 1.0)
        self._falloff_cache: tuple[object, np.ndarray] | None = None
        self._lin: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def frame(self, x: np.ndarray, directions: bool = True):
        """World transforms ``(B, 4, 4)`` and DOF axes and pivots ``(n, 3)`` for DOFs ``x``
        (``None`` without ``directions``; :meth:`directions` can add them later).

        One pass, a few dozen array operations whatever the skeleton: local rotations
        as matrices (Rodrigues for twist and swing), FK by pointer jumping (log2 of
        the tree depth steps), and the DOF directions from the same matrices.
        """
        lay = self.layout
        lb = lay.loc_bones
        coords = x[: self.split].reshape(-1, 3)
        phi = coords[:, 2, None, None]
        eye = self._eye
        pre_twist = self._pre + np.sin(phi) * self._pre_k + (1.0 - np.cos(phi)) * self._pre_k2  # rest @ ref @ twist
        swing_vec = coords[:, 0:1] * self._u + coords[:, 1:2] * self._w
        theta = np.sqrt((swing_vec * swing_vec).sum(axis=1))
        k = swing_vec / np.where(theta > 1e-12, theta, 1.0)[:, None]
        skew = (k @ _SKEW).reshape(-1, 3, 3)
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        ct, st = cos_t[:, None, None], sin_t[:, None, None]
        swing = ct * eye + st * skew + (1.0 - ct) * (k[:, :, None] * k[:, None, :])
        local = self._base_sorted.copy()  # in FK order
        local[self._fk_rb, :3, :3] = pre_twist @ swing
        if len(lb):
            loc = x[self.split:].reshape(-1, 3) + lay.ref_loc
            local[self._fk_lb, :3, 3] = self._rest_off_lb + np.einsum("bij,bj->bi", self._rest_rot_lb, loc)
        for start, anc in self._jumps:
            local[start:] = local[anc] @ local[start:]
        world = local[self._fk_slot]  # back to bone order
        self._pieces = (pre_twist, swing_vec, coords, theta, cos_t, sin_t)
        if not directions:
            return world, None, None
        return (world,) + self.directions(world)

    def directions(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """DOF axes and pivots ``(n, 3)`` in world space for the pose of the last :meth:`frame`."""
        pre_twist, swing_vec, coords, theta, cos_t, sin_t = self._pieces
        parent_rb = world[self._parent_rb, :3, :3]  # parents' rotations (identity above a root)
        parent_rb[self._rb_is_root] = self._eye
        # Swing coordinates turn the bone about J(s) u and J(s) w, J the left Jacobian of
        # SO(3). With s = su u + sw w (u x w = a): J u = (1 - b t^2) u - c sw a + b su s and
        # J w = (1 - b t^2) w + c su a + b sw s, c = (1 - cos t)/t^2, b = (t - sin t)/t^3.
        # The twist leaves its own axis a fixed, so all three axes are one matmul away.
        t = theta[:, None]
        small = t < 1e-6
        ts = np.where(small, 1.0, t)
        ts2 = ts * ts
        c = np.where(small, 0.5, (1.0 - cos_t[:, None]) / ts2)
        b = np.where(small, 1.0 / 6.0, (ts - sin_t[:, None]) / (ts2 * ts))
        s2 = coords[:, 0:2]  # (su, sw)
        local = np.empty((len(t), 3, 3))  # rows: J u, J w, a in the bone's pre-swing frame
        local[:, :2] = ((1.0 - b * t * t)[:, :, None] * self._uw
                        + (c * (s2 @ self._perp))[:, :, None] * self._a[:, None, :]
                        + (b * s2)[:, :, None] * swing_vec[:, None, :])
        local[:, 2] = self._a
        rot_axes = (local @ (parent_rb @ pre_twist).transpose(0, 2, 1)).reshape(-1, 3)
        parent_lb = world[self._parent_lb, :3, :3]
        parent_lb[self._lb_is_root] = self._eye
        loc_axes = (parent_lb @ self._rest_rot_lb).transpose(0, 2, 1).reshape(-1, 3)
        axes = np.concatenate((rot_axes, loc_axes))
        pivots = np.concatenate((world[self._rb3, :3, 3], self._nan_pivots))
        return axes, pivots

    def _linear_parts(self, axes: np.ndarray, pivots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Jacobian as an affine map of the point: column n of a point p's Jacobian is
        ``skew(axis_n) p - c_n`` (``c_n = axis_n x pivot_n`` for a rotation, ``-axis_n`` for a
        location), so K points need one ``(3n, 3) @ (3, K)`` product. Returns the
        ``(3n, 3)`` stacked skews (zero for locations) and ``c`` ``(3, n)``."""
        split = self.split
        skew = np.zeros((len(axes), 9))
        np.matmul(axes[:split], _SKEW, out=skew[:split])
        c = np.empty((3, len(axes)))
        c[:, :split] = (skew[:split].reshape(-1, 3, 3) @ pivots[:split, :, None])[..., 0].T  # axis x pivot
        c[:, split:] = -axes[split:].T
        return skew.reshape(-1, 3), c

    def below(self, world: np.ndarray, up: int, height: float, skip: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """The body's heads and tips lower than ``height`` along ``up`` in the pose ``world``:
        ``(points (k, 3), owner bones (k,))``, leaving out the bones where ``skip`` ``(B,)`` is True.
        Heights first (one product per point): usually nothing is low."""
        heights = np.concatenate((world[self._body_heads, up, 3],
                                  (world[self._tip_bones, up, :] * self._tip_h).sum(axis=1)))
        low = heights < height
        if skip is not None:
            low &= ~skip[self._point_bones]
        if not low.any():
            return _NO_POINTS
        tips = (world[self._tip_bones, :3, :] @ self._tip_h[:, :, None])[..., 0]
        return np.concatenate((world[self._body_heads, :3, 3], tips))[low], self._point_bones[low]

    @property
    def point_bones(self) -> np.ndarray:
        """``(P,)`` the owner bone of each body point of :meth:`below` and :meth:`heights_many`."""
        return self._point_bones

    def world_many(self, x: np.ndarray) -> np.ndarray:
        """World transforms ``(F, B, 4, 4)`` for DOF values of many frames ``(F, n)``
        (:meth:`frame`'s poses, batched; the caller keeps ``F`` to a chunk)."""
        quats = np.repeat(self.quats[None], len(x), axis=0)
        locs = np.repeat(self.locs[None], len(x), axis=0)
        quats[:, self.layout.rot_bones], locs[:, self.layout.loc_bones] = self.layout.decode_pose(x)
        return self.skeleton.world_transforms(quats, locs)

    def heights_many(self, world: np.ndarray, up: int) -> np.ndarray:
        """Heights along ``up`` ``(F, P)`` of the body points of :meth:`below` (heads of the
        body bones, then their tips) for world transforms ``(F, B, 4, 4)``."""
        tips = sum_last(world[:, self._tip_bones, up, :] * self._tip_h)
        return np.concatenate((world[:, self._body_heads, up, 3], tips), axis=1)

    def points_many(self, world: np.ndarray) -> np.ndarray:
        """Heads of all bones then tips of tipped bones ``(F, P, 3)`` (the metrics' points,
        as :meth:`Skeleton.points`) for world transforms of many frames ``(F, B, 4, 4)``."""
        tipped = world[:, self.has_tip]
        tips = tipped[..., :3, 3] + np.einsum("fbij,bj->fbi", tipped[..., :3, :3], self.skeleton.tips[self.has_tip])
        return np.concatenate((world[..., :3, 3], tips), axis=1)

    # --- Jacobians -----------------------------------------------------------------
    def jacobian(self, points: np.ndarray, bones: np.ndarray, axes: np.ndarray, pivots: np.ndarray) -> np.ndarray:
        """``(K, 3, n)`` derivative of world ``points`` (K, 3) fixed to ``bones`` (K,)."""
        lin = self._lin
        if lin is None or lin[0] is not axes or lin[1] is not pivots:  # once per pose (directions)
            lin = self._lin = (axes, pivots) + self._linear_parts(axes, pivots)
        skew, c = lin[2], lin[3]
        moves = self._anc_dof[:, bones].T  # (K, n): DOF moves the point's bone
        n = len(axes)
        cols = (skew @ points.T).reshape(n, 3, -1).transpose(2, 1, 0)  # (K, 3, n)
        return (cols - c) * moves[:, None, :]

    def dofs_moving(self, bones: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the DOFs that move any of ``bones`` (theirs and their ancestors')."""
        return self._anc_dof[:, bones].any(axis=1)

    def falloff(self, bones: np.ndarray, overrides: np.ndarray | None = None) -> np.ndarray:
        """``(K, n)`` Jacobian-transpose weights: a joint nearer the root is less affected.

        The weight of a DOF of bone ``a`` for a force on bone ``c`` is
        ``(depth(a) + 1) / (depth(c) + 1)`` (1 for the pushed bone itself, small for the
        hips), times the per-bone multiplier in ``overrides`` (B,). The weighted rows are
        cached per ``overrides`` array (by identity: do not change it in place).
        """
        if overrides is None:
            return self._falloff_rows[bones]
        cache = self._falloff_cache
        if cache is None or cache[0] is not overrides:  # the same multipliers every frame
            cache = self._falloff_cache = (overrides, self._falloff_rows * overrides[self.dof_bone][None, :])
        return cache[1][bones]
