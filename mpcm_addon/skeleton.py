"""Skeleton description and vectorised forward kinematics.

A bone's pose in its parent's frame is ``rest ∘ basis``: the rest transform
(``rest_rotation``, ``rest_offset``) followed by the animated basis (rotation
quaternion and location). This is Blender's ``matrix_basis`` convention; a BVH joint
is the special case of identity rest rotation and its OFFSET as rest offset.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import soa

FK_CHUNK = 4096  # frames per FK chunk: bounds memory on very long takes


@dataclass
class Skeleton:
    names: list[str]
    parents: np.ndarray  # (B,) parent index, -1 for roots; parents come first
    rest_rotation: np.ndarray  # (B, 3, 3) rest rotation in the parent's frame
    rest_offset: np.ndarray  # (B, 3) rest translation in the parent's frame
    tips: np.ndarray  # (B, 3) end point in the bone's own frame, NaN where none
    up_axis: int = 2  # index of the vertical world axis (2: Blender Z, 1: BVH Y)
    depth: np.ndarray = field(init=False, repr=False)  # (B,) tree depth of each bone
    ancestor: np.ndarray = field(init=False, repr=False)  # (B, B) a is c or an ancestor of c
    children: np.ndarray = field(init=False, repr=False)  # (B,) how many children each bone has
    has_tip: np.ndarray = field(init=False, repr=False)  # (B,) bool: the bone has an end point
    # (P,) the bone of each of :meth:`points`: every bone's head, then the tips of the bones with one
    point_owners: np.ndarray = field(init=False, repr=False)
    _levels: list[np.ndarray] = field(default_factory=list, repr=False)
    _size: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        if np.any(self.parents >= np.arange(len(self.parents))):
            raise ValueError("skeleton bones must be ordered parents first")
        count = len(self.parents)
        depth = np.zeros(count, dtype=np.int64)
        # ancestor[a, c]: bone a is bone c or one of its ancestors (parents come first).
        ancestor = np.eye(count, dtype=bool)
        for i, p in enumerate(self.parents):
            depth[i] = 0 if p < 0 else depth[p] + 1
            if p >= 0:
                ancestor[:, i] |= ancestor[:, p]
        self.depth = depth
        self.ancestor = ancestor
        self.children = np.bincount(self.parents[self.parents >= 0], minlength=count)
        self.has_tip = ~np.isnan(np.asarray(self.tips, dtype=np.float64)[:, 0])
        self.point_owners = np.concatenate((np.arange(count), np.flatnonzero(self.has_tip)))
        self._levels = [np.flatnonzero(depth == d) for d in range(depth.max(initial=0) + 1)]

    @property
    def bone_count(self) -> int:
        return len(self.names)

    @property
    def point_count(self) -> int:
        """How many points :meth:`points` gives per frame: bone heads, then tips."""
        return len(self.point_owners)

    @property
    def levels(self) -> list[np.ndarray]:
        """Bone indices by tree depth, the roots' level first: a loop over them visits
        every parent before its children."""
        return self._levels

    def index(self, name: str) -> int:
        return self.names.index(name)

    def chain(self, bone: int, levels: int, below_branch: bool = False) -> list[int]:
        """``bone`` and its ancestors, ``levels`` bones at most and never a root: the
        joints an IK step on ``bone`` may turn. With ``below_branch`` the chain also stops
        below a bone with several children (a leg's stops below the pelvis)."""
        out, b = [], int(bone)
        while b >= 0 and len(out) < levels and self.parents[b] >= 0 and not (below_branch and out and
                                                                             self.children[b] > 1):
            out.append(b)
            b = int(self.parents[b])
        return out

    def in_chain(self, bone: int, levels: int, below_branch: bool = False) -> np.ndarray:
        """``(B,)`` bool: the bones of :meth:`chain` (index it by a layout's ``bone_of_dof``
        for the chain's DOFs: a lookup, where ``np.isin`` sorts)."""
        out = np.zeros(self.bone_count, dtype=bool)
        out[self.chain(bone, levels, below_branch)] = True
        return out

    def world_frames(self, quats: np.ndarray, locs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotations ``(3, 3, B, F)`` and head positions ``(3, B, F)`` of every bone,
        component-first (``soa``) for whole-take kinematics.

        Bones at one depth are computed together, so the Python loop runs over tree
        depth (about 10 for a human), never over bones; a level gathers its parents'
        rows (contiguous in this layout) and composes them elementwise.
        """
        q = np.ascontiguousarray(np.asarray(quats, dtype=np.float64).transpose(2, 1, 0))  # (4, B, F)
        loc = np.ascontiguousarray(np.asarray(locs, dtype=np.float64).transpose(2, 1, 0))  # (3, B, F)
        return self.world_frames_soa(q, loc)

    def world_frames_soa(self, q: np.ndarray, loc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`world_frames` of component-first poses: rotations ``(4, B, F)`` and
        locations ``(3, B, F)`` (what ``TrackPoses.chunk_soa`` decodes DOFs into, with no
        transposing copy either way).

        A level's local frames are computed with its world frames, not all bones' first:
        the temporaries are one level wide (a few bones), so they stay in cache and a
        take's FK allocates little beyond its two outputs.
        """
        rest = self.rest_rotation.transpose(1, 2, 0)[..., None]  # (3, 3, B, 1)
        offset = self.rest_offset.T[..., None]  # (3, B, 1)
        rot = np.empty((3, 3) + q.shape[1:])
        pos = np.empty((3,) + q.shape[1:])
        for depth, level in enumerate(self._levels):
            level_rest = rest[:, :, level]
            local_rot = soa.matmul(level_rest, soa.quat_to_matrix(q[:, level]))
            local_pos = offset[:, level] + soa.matvec(level_rest, loc[:, level])
            if depth == 0:
                rot[:, :, level], pos[:, level] = local_rot, local_pos
                continue
            par = self.parents[level]
            parent_rot = rot[:, :, par]
            pos[:, level] = pos[:, par] + soa.matvec(parent_rot, local_pos)
            rot[:, :, level] = soa.matmul(parent_rot, local_rot)
        return rot, pos

    def world_transforms(self, quats: np.ndarray, locs: np.ndarray) -> np.ndarray:
        """World transforms ``(F, B, 4, 4)`` of every bone (rotation and head position):
        :meth:`world_frames` laid out as 4x4 matrices."""
        rot, pos = self.world_frames(quats, locs)
        world = np.empty((len(quats), self.bone_count, 4, 4))
        world[..., :3, :3] = rot.transpose(3, 2, 0, 1)
        world[..., :3, 3] = pos.transpose(2, 1, 0)
        world[..., 3, :3] = 0.0
        world[..., 3, 3] = 1.0
        return world

    def world_transforms_chunked(self, quats: np.ndarray, locs: np.ndarray) -> np.ndarray:
        """:meth:`world_transforms` of a whole take, computed ``FK_CHUNK`` frames at a time
        so the temporaries stay bounded."""
        parts = [self.world_transforms(quats[s:s + FK_CHUNK], locs[s:s + FK_CHUNK])
                 for s in range(0, len(quats), FK_CHUNK)]
        return np.concatenate(parts) if parts else np.zeros((0, len(self.parents), 4, 4))

    def points(self, quats: np.ndarray, locs: np.ndarray) -> np.ndarray:
        """World positions ``(F, P, 3)`` of every bone head and every bone tip."""
        out = np.empty((len(quats), self.point_count, 3))  # filled chunk by chunk: held once
        for start in range(0, len(quats), FK_CHUNK):
            rot, pos = self.world_frames(quats[start:start + FK_CHUNK], locs[start:start + FK_CHUNK])
            self.points_of_frames(rot, pos, out[start:start + pos.shape[-1]])
        return out

    def points_of_frames(self, rot: np.ndarray, pos: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Heads and tips ``(F, P, 3)`` (as :meth:`points`) of world frames ``rot``, ``pos``
        (:meth:`world_frames`), into ``out`` if given."""
        has_tip, heads = self.has_tip, self.bone_count
        if out is None:
            out = np.empty((pos.shape[-1], self.point_count, 3))
        out[:, :heads] = pos.transpose(2, 1, 0)
        tips = pos[:, has_tip] + soa.matvec(rot[:, :, has_tip], self.tips[has_tip].T[..., None])
        out[:, heads:] = tips.transpose(2, 1, 0)
        return out

    def bone_points(self, quats: np.ndarray, locs: np.ndarray, bones: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """World positions ``(F, K, 3)`` of points ``offsets`` ``(K, 3)`` fixed in the frames
        of ``bones`` ``(K,)`` (a foot's sole point, a bone's head at zero), from
        :meth:`world_frames` without assembling 4x4 matrices."""
        bones = np.asarray(bones, dtype=np.int64)
        rot, pos = self.world_frames(quats, locs)
        found = pos[:, bones] + soa.matvec(rot[:, :, bones], np.asarray(offsets, dtype=np.float64).T[..., None])
        return found.transpose(2, 1, 0)

    def points_of(self, poses, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`points` of ``poses`` (a :class:`Motion`, or anything with its
        ``frame_count`` and ``chunk(start, stop)``), ``FK_CHUNK`` frames at a time, into
        ``out`` ``(F, P, 3)`` if given: a long take's points are never held twice."""
        frames = poses.frame_count
        if out is None:
            out = np.empty((frames, self.point_count, 3))
        soa_chunk = getattr(poses, "chunk_soa", None)  # decoded component-first: no transposes
        for start in range(0, frames, FK_CHUNK):
            if soa_chunk is None:
                part = self.points(*poses.chunk(start, start + FK_CHUNK))
            else:
                part = self.points_of_frames(*self.world_frames_soa(*soa_chunk(start, start + FK_CHUNK)))
            out[start:start + len(part)] = part
        return out

    def size(self) -> float:
        """Body size: the largest extent of the rest pose (height for a standing rig)."""
        if self._size is None:
            self._size = self._rest_extent()
        return self._size

    def _rest_extent(self) -> float:
        one = np.zeros((1, self.bone_count, 4))
        one[..., 3] = 1.0
        pts = self.points(one, np.zeros((1, self.bone_count, 3)))[0]
        extent = float(np.max(pts.max(axis=0) - pts.min(axis=0)))
        return extent if extent > 0.0 else 1.0


@dataclass
class Motion:
    """Per-frame basis transforms of every bone: rotations and locations."""

    quats: np.ndarray  # (F, B, 4) scalar-last, relative to the rest pose
    locs: np.ndarray  # (F, B, 3) in the bone's rest frame
    fps: float

    @property
    def frame_count(self) -> int:
        return len(self.quats)

    def chunk(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """Rotations and locations of frames ``start:stop`` (as :class:`dofs.TrackPoses` gives them)."""
        return self.quats[start:stop], self.locs[start:stop]
