"""Procedural motion authoring for the sample scenes (numpy only, no bpy).

A :class:`Rig` is a BVH skeleton (metres, Y up, facing +Z, like the BVH files Blender
imports) plus a table of channel values that the scene modules fill in: joint angles
set directly, or legs placed by :func:`leg_ik` so feet land where the scene needs
them. :meth:`Rig.add_capture_defects` then adds what a real capture brings along
(tracker jitter, one dropped-marker pop), from a seeded generator so a scene is built
identically every time. Positions in Blender's axes are ``to_blender`` of BVH ones:
Blender's BVH importer maps BVH (x, y, z) to (x, -z, y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mpcm_addon.bvh import BvhFile, BvhJoint

ROT_CHANNELS = ["Zrotation", "Xrotation", "Yrotation"]
POS_CHANNELS = ["Xposition", "Yposition", "Zposition"]


@dataclass(frozen=True)
class BoneSpec:
    """One BVH joint: its parent's name (``None`` for the root), offset and end site."""

    name: str
    parent: str | None
    offset: tuple[float, float, float]
    end: tuple[float, float, float] | None = None


def to_blender(p) -> np.ndarray:
    """BVH axes (Y up, +Z forward) -> Blender axes (Z up), as Blender's BVH importer maps them."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack((p[..., 0], -p[..., 2], p[..., 1]), axis=-1)


def smoothstep(u) -> np.ndarray:
    """0 -> 1 with zero slope at both ends, for ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


class Rig:
    """A BVH skeleton and its channel values ``(frames, channels)``, degrees and metres."""

    def __init__(self, bones: list[BoneSpec], frames: int, fps: int) -> None:
        self.bones = bones
        self.names = [b.name for b in bones]
        self.parent_index = [-1 if b.parent is None else self.names.index(b.parent) for b in bones]
        if self._depth_first() != list(range(len(bones))):
            # A BVH file's motion columns follow its hierarchy depth first.
            raise ValueError("bones must be listed depth first, as a BVH hierarchy lists them")
        self.frames, self.fps = frames, fps
        self.t = np.arange(frames) / fps
        self.values = np.zeros((frames, 3 + 3 * len(bones)))
        self.values[:, :3] = bones[0].offset

    def _depth_first(self) -> list[int]:
        order, stack = [], [i for i, p in enumerate(self.parent_index) if p < 0][::-1]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend([c for c, p in enumerate(self.parent_index) if p == i][::-1])
        return order

    def offset(self, name: str) -> np.ndarray:
        return np.array(self.bones[self.names.index(name)].offset, dtype=np.float64)

    def _column(self, bone: str, axis: str) -> int:
        return 3 + 3 * self.names.index(bone) + "ZXY".index(axis)

    def rot(self, bone: str, axis: str, degrees) -> None:
        """Set ``bone``'s rotation about its ``axis`` (X, Y or Z) to ``degrees`` (per frame)."""
        self.values[:, self._column(bone, axis)] = degrees

    def root_position(self, position) -> None:
        """The root joint's position ``(frames, 3)`` in BVH axes."""
        self.values[:, :3] = position

    def add_capture_defects(self, seed: int, jitter_deg: float = 0.6, pop_frame: int | None = None,
                            pop_deg: float = 12.0, root_jitter: float = 0.003) -> None:
        """Tracker jitter on every channel and, at ``pop_frame``, one dropped-marker pop."""
        rng = np.random.default_rng(seed)
        self.values[:, :3] += rng.normal(0.0, root_jitter, size=(self.frames, 3))
        self.values[:, 3:] += rng.normal(0.0, jitter_deg, size=self.values[:, 3:].shape)
        if pop_frame is not None:
            self.values[pop_frame, 3:] += rng.normal(0.0, pop_deg, size=self.values.shape[1] - 3)

    def bvh(self) -> BvhFile:
        joints = []
        for i, bone in enumerate(self.bones):
            channels = (POS_CHANNELS if i == 0 else []) + ROT_CHANNELS
            end = None if bone.end is None else [f"{v:.4f}" for v in bone.end]
            joints.append(BvhJoint(bone.name, self.parent_index[i], [f"{v:.4f}" for v in bone.offset],
                                   channels, end))
        return BvhFile(joints, f"{1.0 / self.fps:.6f}", self.values.copy(), self.frames)

    def world_transforms(self) -> np.ndarray:
        """World transforms ``(frames, bones, 4, 4)`` of every joint, BVH axes."""
        bvh = self.bvh()
        motion = bvh.motion()
        return bvh.skeleton().world_transforms(motion.quats, motion.locs)

    def joint_positions(self) -> np.ndarray:
        """World positions ``(frames, bones, 3)`` of every joint, BVH axes."""
        return self.world_transforms()[..., :3, 3]

    def tip_positions(self, name: str) -> np.ndarray:
        """World positions ``(frames, 3)`` of ``name``'s end site, BVH axes."""
        i = self.names.index(name)
        world = self.world_transforms()[:, i]
        end = np.asarray(self.bones[i].end, dtype=np.float64)
        return world[:, :3, 3] + np.einsum("fij,j->fi", world[:, :3, :3], end)


def leg_ik(hip: np.ndarray, ankle: np.ndarray, upper: float, lower: float,
           knee_forward: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Sagittal two-bone IK: X rotations (degrees) of the upper bone and of the joint between.

    ``hip`` and ``ankle`` are ``(frames, 3)`` in the upper bone's parent frame (BVH axes,
    the leg hanging along -Y, +Z forward); only their Y and Z matter. Out-of-reach
    targets get a straight leg pointing at them. ``knee_forward`` bends like a human
    knee (the shin swings back); ``False`` bends like an elbow of a quadruped's foreleg.
    """
    d = np.asarray(ankle, dtype=np.float64) - np.asarray(hip, dtype=np.float64)
    dy, dz = d[..., 1], d[..., 2]
    reach = np.clip(np.hypot(dy, dz), abs(upper - lower) + 1e-6, (upper + lower) * 0.9999)
    # A rotation a about X turns the hanging bone (0, -L, 0) to L * (-sin a, -cos a) in (z, y).
    direction = np.arctan2(-dz, -dy)
    inner = np.arccos(np.clip((upper**2 + reach**2 - lower**2) / (2.0 * upper * reach), -1.0, 1.0))
    bend = np.pi - np.arccos(np.clip((upper**2 + lower**2 - reach**2) / (2.0 * upper * lower), -1.0, 1.0))
    if knee_forward:
        return np.degrees(direction - inner), np.degrees(bend)
    return np.degrees(direction + inner), -np.degrees(bend)


def step_track(t: np.ndarray, plants: list[tuple[float, float, float]], lift: float,
               lifts: dict[int, float] | None = None, slide: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A foot's forward position and height over time from its planted spans.

    ``plants`` lists ``(start, end, z)``: the foot is down at forward position ``z`` from
    time ``start`` to ``end``; between spans it swings with a smooth forward motion and
    a sine arc of height ``lift`` (``lifts[k]`` for the swing after span ``k``). ``slide``
    drifts the planted foot forward by that much over each span: a capture's foot skate.
    """
    z = np.empty_like(t)
    h = np.zeros_like(t)
    lifts = lifts or {}
    for k, (start, end, pos) in enumerate(plants):
        down = (t >= start) & (t <= end)
        z[down] = pos + slide * ((t[down] - start) / max(end - start, 1e-9) - 0.5)
        if k + 1 < len(plants):
            nxt_start, _, nxt_pos = plants[k + 1]
            swing = (t > end) & (t < nxt_start)
            u = (t[swing] - end) / (nxt_start - end)
            z0, z1 = pos + 0.5 * slide, nxt_pos - 0.5 * slide
            z[swing] = z0 + (z1 - z0) * smoothstep(u)
            h[swing] = lifts.get(k, lift) * np.sin(np.pi * u)
    z[t < plants[0][0]] = plants[0][2] - 0.5 * slide
    z[t > plants[-1][1]] = plants[-1][2] + 0.5 * slide
    return z, h


def keyed(t: np.ndarray, keys: list[tuple[float, object]]) -> np.ndarray:
    """Values at times ``t`` eased (smoothstep) from key to key; ``keys`` = ``[(time, value), ...]``.

    Values may be numbers or vectors; before the first key and after the last they hold.
    """
    times = np.array([k[0] for k in keys], dtype=np.float64)
    values = np.array([np.asarray(k[1], dtype=np.float64) for k in keys])
    index = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(keys) - 2)
    span = times[index + 1] - times[index]
    u = smoothstep((t - times[index]) / np.where(span > 0, span, 1.0))
    u = u.reshape(u.shape + (1,) * (values.ndim - 1))
    return values[index] + (values[index + 1] - values[index]) * u


def frame_ranges(t: np.ndarray, plants: list[tuple[float, float, float]], first_frame: int = 1) -> str:
    """The frames (scene numbers from ``first_frame``) inside the planted spans, as "a-b, c-d"."""
    down = np.zeros(len(t), dtype=bool)
    for start, end, _ in plants:
        down |= (t >= start) & (t <= end)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], down.astype(np.int8), [0]))))
    return ", ".join(f"{a + first_frame}-{b - 1 + first_frame}" for a, b in zip(edges[::2], edges[1::2]))
