"""Blender <-> engine bridge: the one place Blender data becomes engine arrays and back.

``read_armature`` turns an armature's assigned action (slotted actions, Blender 4.4+)
into a :class:`~.mpcm_addon.skeleton.Skeleton` and :class:`~.mpcm_addon.skeleton.Motion`;
``write_action`` turns a bake result into a *new* action, leaving the source untouched;
``bake_object_iter`` chains the two around the engine's ``bake_iter`` (``bake_object``
runs it in one go).

Keys are read and written in bulk (``foreach_get`` / ``foreach_set``), never one
``keyframe_insert`` at a time, so a long take costs a few array copies per F-curve.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Generator

import bpy
import numpy as np
from bpy.types import Action, ActionChannelbag, ActionSlot, FCurve, Object
from bpy_extras import anim_utils
from mathutils import Vector

from .mpcm_addon import BakeResult, BakeSettings, DivergedError, SettingsError
from .mpcm_addon.bake import bake_iter
from .mpcm_addon.report import BLENDER_UNITS, bake_report
from .mpcm_addon.rotations import euler_nearest, quat_continuous, quat_exp, quat_from_euler
from .mpcm_addon.skeleton import Motion, Skeleton
from .operators.polls import not_bakeable_message
from . import residual_curve

__all__ = ("BridgeError", "SourceClip", "read_armature", "write_action", "bake_object", "bake_object_iter")

EULER_MODES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
# The F-curve property animated by each rotation mode, and its channel count.
ROTATION_PATHS = {mode: ("rotation_euler", 3) for mode in EULER_MODES}
ROTATION_PATHS["QUATERNION"] = ("rotation_quaternion", 4)
ROTATION_PATHS["AXIS_ANGLE"] = ("rotation_axis_angle", 4)

LOCATION_VARIES = 1e-9  # peak-to-peak below this counts as a constant location
SUFFIX = ".mpcm"

# Keyframe attributes copied verbatim, grouped by the buffer type foreach_* needs.
KEY_PAIRS = ("co", "handle_left", "handle_right")
KEY_ENUMS = ("interpolation", "handle_left_type", "handle_right_type", "easing", "type")
KEY_FLOATS = ("back", "amplitude", "period")
KEY_BOOLS = ("select_control_point", "select_left_handle", "select_right_handle")
FCURVE_ATTRS = ("extrapolation", "color_mode", "color", "select", "lock", "mute", "hide", "auto_smoothing")


class BridgeError(ValueError):
    """A problem the user can fix; the message is one line, fit for ``Operator.report``."""


@dataclass
class SourceClip:
    """An armature's action sampled on integer frames, plus what writing back needs."""

    obj: Object
    action: Action
    slot: ActionSlot
    skeleton: Skeleton
    motion: Motion
    rot_bones: np.ndarray  # (R,) bone indices whose rotation is animated
    loc_bones: np.ndarray  # (L,) bone indices whose location is animated
    frame_start: int
    rotation_modes: list[str]  # per bone, the pose bone's rotation_mode
    # Per rotation DOF bone: raw source channels (F, 3|4) in Blender's index order
    # (Euler x, y, z; quaternion w, x, y, z; axis-angle angle, x, y, z).
    source_rotations: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def frame_count(self) -> int:
        return self.motion.frame_count

    @property
    def bone_names(self) -> list[str]:
        return self.skeleton.names


def _graph_action(name: str) -> Action:
    action = bpy.data.actions.get(name)
    if action is None:
        raise BridgeError(f"the motion graph's action '{name}' no longer exists")
    return action


def read_other_action(obj: Object, action: Action, clip: SourceClip) -> Motion:
    """The motion of ``action`` on armature ``obj`` (``clip``'s bones), read without changing
    what is assigned: the action and slot are assigned for the read, then put back."""
    anim_data = obj.animation_data
    old_action, old_slot = anim_data.action, anim_data.action_slot
    try:
        anim_data.action = action
        if anim_data.action_slot is None:  # an action made for another object: take its first slot
            slots = [s for s in action.slots if s.target_id_type == 'OBJECT']
            if slots:
                anim_data.action_slot = slots[0]
        other = read_armature(obj)
    except BridgeError as ex:
        raise BridgeError(f"motion graph action '{action.name}': {ex}") from None
    finally:
        anim_data.action = old_action
        if old_slot is not None:
            anim_data.action_slot = old_slot
    if other.skeleton.names != clip.skeleton.names:
        raise BridgeError(f"motion graph action '{action.name}' animates other bones than '{obj.name}'")
    return other.motion


# -----------------------------------------------------------------------------
# Small helpers


def bone_path(name: str, prop: str) -> str:
    """F-curve data path of pose bone ``name``'s property ``prop``."""
    return f'pose.bones["{bpy.utils.escape_identifier(name)}"].{prop}'


def _euler_order(mode: str) -> list[int]:
    """Indices (into x, y, z) of the angles in the order SciPy's lower-case ``seq`` wants."""
    return ["XYZ".index(axis) for axis in mode]


def _linear_enum() -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def _scene_fps(obj: Object) -> float:
    scene = obj.users_scene[0] if obj.users_scene else bpy.context.scene
    return scene.render.fps / scene.render.fps_base


def _ordered_bones(obj: Object) -> list[bpy.types.Bone]:
    """Armature bones, parents before children (depth first, Blender's order kept)."""
    out: list[bpy.types.Bone] = []
    stack = [bone for bone in reversed(obj.data.bones) if bone.parent is None]
    while stack:
        bone = stack.pop()
        out.append(bone)
        stack.extend(reversed(bone.children))
    return out


def _skeleton(bones: list[bpy.types.Bone]) -> Skeleton:
    index = {bone.name: i for i, bone in enumerate(bones)}
    count = len(bones)
    parents = np.full(count, -1, dtype=np.int64)
    rest_rotation = np.empty((count, 3, 3))
    rest_offset = np.empty((count, 3))
    tips = np.full((count, 3), np.nan)
    for i, bone in enumerate(bones):
        rest = bone.matrix_local
        if bone.parent is not None:
            parents[i] = index[bone.parent.name]
            rest = bone.parent.matrix_local.inverted() @ rest
        rest = np.array(rest)
        rest_rotation[i] = rest[:3, :3]
        rest_offset[i] = rest[:3, 3]
        if not bone.children:
            tips[i] = (0.0, bone.length, 0.0)
    return Skeleton([b.name for b in bones], parents, rest_rotation, rest_offset, tips, up_axis=2)


def _sample(fcurve: FCurve, frames: np.ndarray) -> np.ndarray:
    """Values of ``fcurve`` on ``frames`` (integers), in bulk when keys sit on every frame."""
    keys = fcurve.keyframe_points
    if len(keys) == len(frames) and not len(fcurve.modifiers):
        co = np.empty(2 * len(keys), dtype=np.float32)
        keys.foreach_get("co", co)
        # One key per frame: key values are exactly what evaluation would return.
        if np.array_equal(co[0::2], frames.astype(np.float32)):
            return co[1::2].astype(np.float64)
    return np.array([fcurve.evaluate(float(f)) for f in frames], dtype=np.float64)


def _channels(curves: dict[tuple[str, int], FCurve], path: str, static, frames: np.ndarray) -> np.ndarray:
    """``(F, len(static))`` samples of ``path``; channels without a curve hold ``static``."""
    out = np.empty((len(frames), len(static)))
    for i, value in enumerate(static):
        fcurve = curves.get((path, i))
        out[:, i] = _sample(fcurve, frames) if fcurve is not None else value
    return out


def _unit(v: np.ndarray, fallback) -> np.ndarray:
    """``v`` normalised along its last axis; ``fallback`` where ``v`` is (nearly) zero."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > 1e-12, v / np.where(norm > 1e-12, norm, 1.0), fallback)


def _to_quats(mode: str, values: np.ndarray) -> np.ndarray:
    """Blender rotation channels ``(..., 3|4)`` of ``mode`` to scalar-last quaternions."""
    if mode == "QUATERNION":
        # Blender normalises before use; a zero quaternion acts as the identity.
        return _unit(values, [1.0, 0.0, 0.0, 0.0])[..., [1, 2, 3, 0]]
    if mode == "AXIS_ANGLE":
        return quat_exp(_unit(values[..., 1:], 0.0) * values[..., :1])
    return quat_from_euler(values[..., _euler_order(mode)], mode.lower())


def _ensure_channelbag(action: Action, slot: ActionSlot) -> ActionChannelbag:
    """The channelbag of ``slot`` in the action's first keyframe strip, created if missing."""
    ensure = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)  # Blender 5.0+
    if ensure is not None:
        return ensure(action, slot)
    # Blender 4.5's anim_utils has no public helper: the same layer -> strip -> channelbag steps.
    layer = action.layers[0] if action.layers else action.layers.new("Layer")
    strip = layer.strips[0] if layer.strips else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def _fcurve_lookup(channelbag: ActionChannelbag) -> dict[tuple[str, int], FCurve]:
    # Muted curves do not animate anything, so they are read as absent.
    return {(fc.data_path, fc.array_index): fc for fc in channelbag.fcurves if not fc.mute}


# -----------------------------------------------------------------------------
# Reading


def action_frames(action: Action) -> tuple[int, int]:
    """First and last integer frame of ``action`` that a bake samples (and writes from)."""
    first, last = (int(round(f)) for f in action.frame_range)
    return first, last


def read_armature(obj: Object) -> SourceClip:
    """Sample the action assigned to armature ``obj`` on every integer frame of its range.

    Raises :class:`BridgeError` when there is nothing bakeable: no action or slot, no
    bone curves, fewer than two frames, or values that are not finite.
    """
    if obj is None or obj.type != 'ARMATURE':
        raise BridgeError("the active object must be an armature")
    if (message := not_bakeable_message(obj)) is not None:
        raise BridgeError(message)  # checked first: the bake could not be kept
    anim_data = obj.animation_data
    action = anim_data.action if anim_data else None
    if action is None:
        raise BridgeError(f"armature '{obj.name}' has no action assigned")
    if anim_data.use_tweak_mode:
        raise BridgeError(f"armature '{obj.name}' is in NLA tweak mode; exit it before baking")
    if obj.pose is None:
        raise BridgeError(f"armature '{obj.name}' has no pose yet; update the scene first")
    slot = anim_data.action_slot
    if slot is None:
        raise BridgeError(f"action '{action.name}' is assigned to '{obj.name}' without a slot")
    channelbag = anim_utils.action_get_channelbag_for_slot(action, slot)
    if channelbag is None or not any(fc.data_path.startswith("pose.bones[") for fc in channelbag.fcurves):
        raise BridgeError(f"action '{action.name}' has no bone animation for armature '{obj.name}'")

    first, last = action_frames(action)
    frames = np.arange(first, last + 1)
    if len(frames) < 2:
        raise BridgeError(f"action '{action.name}' spans {len(frames)} frame; at least 2 are needed")

    bones = _ordered_bones(obj)
    skeleton = _skeleton(bones)
    curves = _fcurve_lookup(channelbag)
    count, frame_count = len(bones), len(frames)
    quats = np.empty((frame_count, count, 4))
    locs = np.empty((frame_count, count, 3))
    modes: list[str] = []
    rot_bones: list[int] = []
    loc_bones: list[int] = []
    source_rotations: dict[int, np.ndarray] = {}

    for i, bone in enumerate(bones):
        pose_bone = obj.pose.bones[bone.name]
        mode = pose_bone.rotation_mode
        modes.append(mode)
        prop, width = ROTATION_PATHS[mode]
        rot_path = bone_path(bone.name, prop)
        values = _channels(curves, rot_path, tuple(getattr(pose_bone, prop)), frames)
        loc_path = bone_path(bone.name, "location")
        location = _channels(curves, loc_path, tuple(pose_bone.location), frames)
        if not (np.all(np.isfinite(values)) and np.all(np.isfinite(location))):
            raise BridgeError(f"bone '{bone.name}' has non-finite animation values in '{action.name}'")
        quats[:, i] = _to_quats(mode, values)
        locs[:, i] = location
        if any((rot_path, k) in curves for k in range(width)):
            rot_bones.append(i)
            source_rotations[i] = values
        has_loc = any((loc_path, k) in curves for k in range(3))
        # Roots carry the body's travel even when still; other bones only if they move.
        if has_loc and (bone.parent is None or np.ptp(location, axis=0).max() > LOCATION_VARIES):
            loc_bones.append(i)

    if not rot_bones and not loc_bones:
        raise BridgeError(f"action '{action.name}' animates no bone rotation or location")
    return SourceClip(
        obj=obj,
        action=action,
        slot=slot,
        skeleton=skeleton,
        motion=Motion(quats, locs, _scene_fps(obj)),
        rot_bones=np.array(rot_bones, dtype=np.int64),
        loc_bones=np.array(loc_bones, dtype=np.int64),
        frame_start=first,
        rotation_modes=modes,
        source_rotations=source_rotations,
    )


# -----------------------------------------------------------------------------
# Result -> Blender channel values


def _nearest_source_frames(clip: SourceClip, stamps: np.ndarray, result: BakeResult) -> np.ndarray:
    frames = result.source_frames
    if frames is not None and len(frames) == len(stamps):  # a motion graph bake maps frames itself
        return np.clip(np.asarray(frames, dtype=np.int64), 0, clip.frame_count - 1)
    return np.clip(np.rint(stamps).astype(np.int64), 0, clip.frame_count - 1)


def _rotation_channels(
    clip: SourceClip, quats: np.ndarray, nearest: np.ndarray, continuous: frozenset = frozenset()
) -> dict[int, np.ndarray]:
    """Per rotation DOF bone, ``(T, 3|4)`` channel values in the bone's own mode.

    ``quats`` ``(T, B, 4)`` holds every bone, ``nearest`` the source frame of each output
    frame. Values are chosen close to the source at that frame, so writing the unchanged
    motion gives back the source curves, and are made continuous in time. Euler bones in
    ``continuous`` (a motion graph's turned root) follow the motion alone.
    """
    out: dict[int, np.ndarray] = {}
    for mode in sorted({clip.rotation_modes[b] for b in clip.rot_bones}):
        bones = [b for b in clip.rot_bones if clip.rotation_modes[b] == mode]
        q = quats[:, bones]  # (T, n, 4) scalar-last
        near = np.stack([clip.source_rotations[b][nearest] for b in bones], axis=1)
        if mode == "QUATERNION":
            wxyz = quat_continuous(q[..., [3, 0, 1, 2]], axis=0)
            # Match the source's sign at the first frame; continuity carries it on.
            flip = np.where(np.einsum("ni,ni->n", wxyz[0], near[0]) < 0.0, -1.0, 1.0)
            values = wxyz * flip[None, :, None]
        elif mode == "AXIS_ANGLE":
            values = _axis_angle(quat_continuous(q[..., [3, 0, 1, 2]], axis=0), near)
        else:
            order = _euler_order(mode)
            angles = euler_nearest(q, mode.lower(), near=near[..., order])
            free = [k for k, b in enumerate(bones) if b in continuous]
            if free:
                angles[:, free] = euler_nearest(q[:, free], mode.lower())
            values = np.empty_like(angles)
            values[..., order] = angles
            values = np.unwrap(values, axis=0)
        for k, b in enumerate(bones):
            out[b] = values[:, k]
    return out


def _axis_angle(wxyz: np.ndarray, near: np.ndarray) -> np.ndarray:
    """``(angle, x, y, z)`` of quaternions ``wxyz``, axis signs following ``near``."""
    vec = wxyz[..., 1:]
    angle = 2.0 * np.arctan2(np.linalg.norm(vec, axis=-1), wxyz[..., 0])
    ref = _unit(near[..., 1:], [0.0, 1.0, 0.0])
    # No rotation: any axis will do, keep the source's so curves stay flat.
    axis = _unit(vec, ref)
    sign = np.where(np.einsum("...i,...i->...", axis, ref) < 0.0, -1.0, 1.0)
    return np.concatenate(((angle * sign)[..., None], axis * sign[..., None]), axis=-1)


# -----------------------------------------------------------------------------
# Writing


def _write_keys(fcurve: FCurve, frames: np.ndarray, values: np.ndarray, linear: int) -> None:
    """Fill an empty F-curve with linear keys, in bulk."""
    keys = fcurve.keyframe_points
    keys.add(len(frames))
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    keys.foreach_set("co", co)
    keys.foreach_set("interpolation", np.full(len(frames), linear, dtype=np.int32))
    fcurve.update()  # well-formed handles, should someone switch to Bezier later


def _copy_fcurve(src: FCurve, dst: FCurve, retime: Callable[[np.ndarray], np.ndarray] | None) -> None:
    """Copy keys, handles and settings of ``src`` into the empty ``dst``, in bulk.

    ``retime`` maps source frames to output frames when the bake changed the timing
    (a speed other than 1, a speed curve, a push that held the time stamp), so unbaked
    curves stay in step with the baked ones.
    """
    # F-curve settings first: their RNA updates recompute automatic handles.
    for name in FCURVE_ATTRS:
        setattr(dst, name, getattr(src, name))
    count = len(src.keyframe_points)
    dst.keyframe_points.add(count)
    for name in KEY_PAIRS:
        buf = np.empty(2 * count, dtype=np.float32)
        src.keyframe_points.foreach_get(name, buf)
        if retime is not None:
            buf[0::2] = retime(buf[0::2])
        dst.keyframe_points.foreach_set(name, buf)
    for names, dtype in ((KEY_ENUMS, np.int32), (KEY_FLOATS, np.float32), (KEY_BOOLS, bool)):
        for name in names:
            buf = np.empty(count, dtype=dtype)
            src.keyframe_points.foreach_get(name, buf)
            dst.keyframe_points.foreach_set(name, buf)
    for modifier in src.modifiers:
        _copy_modifier(modifier, dst.modifiers.new(type=modifier.type))
    # No update(): it would recompute automatic handles and the copy must stay exact.


def _copy_modifier(src: bpy.types.FModifier, dst: bpy.types.FModifier) -> None:
    """Copy the plain (non-collection) settings of an F-curve modifier."""
    for prop in src.bl_rna.properties:
        if prop.is_readonly or prop.type in {'POINTER', 'COLLECTION'} or prop.identifier == "rna_type":
            continue
        try:
            setattr(dst, prop.identifier, getattr(src, prop.identifier))
        except (AttributeError, TypeError, ValueError):
            pass  # settings some modifier types refuse (e.g. array sizes); keep the default


def _idprop(value: Any) -> Any:
    """``value`` as something ``ID[...] = value`` stores: dicts, lists, str, int, float."""
    if isinstance(value, dict):
        return {str(k): _idprop(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_idprop(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bool):
        return int(value)
    if value is None:
        return -1  # ID properties have no None (e.g. a push that never recovered)
    return value


def _check_result(clip: SourceClip, result: BakeResult) -> None:
    quats, locs = result.motion.quats, result.motion.locs
    if quats.ndim != 3 or quats.shape[1:] != (clip.skeleton.bone_count, 4) or locs.shape[:2] != quats.shape[:2]:
        raise BridgeError("bake result does not match the armature's bones")
    if len(quats) < 1:
        raise BridgeError("bake result has no frames")
    if not (np.all(np.isfinite(quats[:, clip.rot_bones])) and np.all(np.isfinite(locs[:, clip.loc_bones]))):
        raise BridgeError("bake produced non-finite values; nothing was written")


def write_action(clip: SourceClip, result: BakeResult, metadata: dict) -> Action:
    """Write ``result`` into a new action ``<source>.mpcm`` and assign it to ``clip.obj``.

    Rotation and location DOF bones get freshly baked linear keys in their own
    rotation mode; every other F-curve of the source channelbag is copied verbatim.
    ``metadata`` is stored as ``action["mpcm"]``. On any failure the half-built action
    is removed and the source stays assigned. On success the source action gets a
    fake user so it survives losing its last user.
    """
    _check_result(clip, result)
    frame_total = len(result.motion.quats)
    stamps = np.asarray(result.time_stamps, dtype=np.float64)
    if len(stamps) != frame_total:
        raise BridgeError("bake result time stamps do not match its frames")
    frames = clip.frame_start + np.arange(frame_total)
    # Source frames advance by the speed per output frame; other curves follow (a motion
    # graph bake rearranges the frames, so its other curves are copied as they are).
    graph = result.motion_graph
    retime = None
    if not graph and not np.array_equal(stamps, np.arange(frame_total)):
        # Source frame -> output frame through the time stamps (first output frame
        # showing each stamp, where a push held the time stamp still).
        shown, first = np.unique(stamps, return_index=True)

        out = first.astype(np.float64)

        def retime(src_frames: np.ndarray) -> np.ndarray:
            x = src_frames - clip.frame_start
            y = np.interp(x, shown, out)
            if len(shown) > 1:  # keys outside the bake keep the speed at its ends
                y = np.where(x < shown[0], out[0] + (x - shown[0]) * (out[1] - out[0]) / (shown[1] - shown[0]), y)
                y = np.where(x > shown[-1], out[-1] + (x - shown[-1]) * (out[-1] - out[-2]) / (shown[-1] - shown[-2]), y)
            return clip.frame_start + y
    turned = frozenset([clip.bone_names.index(graph["root_bone"])] if graph else [])

    source = clip.action
    anim_data = clip.obj.animation_data
    channelbag_src = anim_utils.action_get_channelbag_for_slot(source, clip.slot)
    if channelbag_src is None:
        raise BridgeError(f"action '{source.name}' lost its animation for '{clip.obj.name}'")
    rotations = _rotation_channels(clip, result.motion.quats, _nearest_source_frames(clip, stamps, result), turned)

    # The properties baked from the result: path -> (bone, (T, width) channel values).
    baked: dict[str, tuple[str, np.ndarray]] = {}
    for b in clip.rot_bones:
        name = clip.bone_names[b]
        baked[bone_path(name, ROTATION_PATHS[clip.rotation_modes[b]][0])] = (name, rotations[b])
    for b in clip.loc_bones:
        name = clip.bone_names[b]
        baked[bone_path(name, "location")] = (name, result.motion.locs[:, b])

    action = bpy.data.actions.new(source.name + SUFFIX)
    try:
        slot = action.slots.new(id_type='OBJECT', name=clip.obj.name)
        channelbag = _ensure_channelbag(action, slot)
        groups: dict[str, bpy.types.ActionGroup] = {}
        linear = _linear_enum()

        def new_fcurve(path: str, index: int, group: str | None) -> FCurve:
            fcurve = channelbag.fcurves.new(path, index=index)
            if group:
                if group not in groups:
                    groups[group] = channelbag.groups.new(group)
                fcurve.group = groups[group]
            return fcurve

        def write_baked(path: str, group: str | None = None) -> None:
            bone, values = baked.pop(path)
            for index in range(values.shape[1]):
                _write_keys(new_fcurve(path, index, group or bone), frames, values[:, index], linear)

        # Source order and groups are kept; a baked property is written whole where it
        # first appears.
        for src in channelbag_src.fcurves:
            group = src.group.name if src.group else None
            if src.data_path in baked:
                write_baked(src.data_path, group)
            elif not channelbag.fcurves.find(src.data_path, index=src.array_index):
                dst = new_fcurve(src.data_path, src.array_index, group)
                _copy_fcurve(src, dst, retime)
        for path in list(baked):
            write_baked(path)
        residual_curve.write(channelbag, clip.obj, frames, result.residual.get("result"))
        if source.use_frame_range:
            action.use_frame_range = True
            action.frame_start, action.frame_end = float(frames[0]), float(frames[-1])
            action.use_cyclic = source.use_cyclic
        action["mpcm"] = _idprop(metadata)

        old_slot = anim_data.action_slot
        try:
            anim_data.action = action
            # Blender may already have picked the slot by name; re-assigning the slot in
            # use is redundant (and crashes 5.0.1 for an armature whose pose is unbuilt).
            if anim_data.action_slot != slot:
                anim_data.action_slot = slot
        except Exception:
            if anim_data.action != source:
                anim_data.action = source
                anim_data.action_slot = old_slot
            raise
    except BaseException:
        bpy.data.actions.remove(action)
        raise
    source.use_fake_user = True
    return action


# -----------------------------------------------------------------------------
# The whole bake


def _metadata(clip: SourceClip, result: BakeResult, settings: BakeSettings) -> dict:
    """The baked action's ``mpcm`` property: the bake's one report (``mpcm_addon.report``)
    in the action's frames, plus the source it was baked from and the ground's world height."""
    meta = bake_report(result, name=clip.obj.name, units=BLENDER_UNITS, frame_start=clip.frame_start,
                       fps=clip.motion.fps, source_frames=clip.frame_count)
    meta.update(source_action=clip.action.name,
                source=clip.action,  # the action itself: the pair survives renaming the source
                source_slot=clip.slot.identifier)
    ground = meta["capture"].get("ground", {})
    if "height" in ground:
        matrix = np.array(clip.obj.matrix_world)
        ground["height_world"] = float((matrix @ np.array([0.0, 0.0, ground["height"], 1.0]))[2])
    return meta


# -----------------------------------------------------------------------------
# Motion graph inputs: the keyframed speed and the path curve


def sample_speed(scene: bpy.types.Scene, first: int, count: int) -> list[float] | None:
    """The scene's MPCM speed at ``count`` frames from ``first``, if it is keyframed; else ``None``.

    Frame ``first + t`` is output frame ``t`` of the baked action, so a key at a scene
    frame sets the speed where the baked action shows that frame.
    """
    from .properties import speed_fcurve

    fcurve = speed_fcurve(scene)
    if fcurve is None:
        return None
    values = _sample(fcurve, np.arange(first, first + count))
    return [float(v) for v in np.clip(values, 0.5, 2.0)]


def curve_path(curve: Object, armature: Object) -> list[tuple[float, float, float]]:
    """The evaluated points of ``curve`` (its first spline, as Blender draws it) in ``armature``'s space.

    Raises :class:`BridgeError` when the curve has fewer than two points.
    """
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = curve.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = np.empty(3 * len(mesh.vertices))
        mesh.vertices.foreach_get("co", co)
        edges = np.empty(2 * len(mesh.edges), dtype=np.int64)
        mesh.edges.foreach_get("vertices", edges)
    finally:
        evaluated.to_mesh_clear()
    points = co.reshape(-1, 3)
    if len(edges):  # the first spline: vertices joined by edges from the first one on
        pairs = edges.reshape(-1, 2)
        breaks = np.flatnonzero(pairs[1:, 0] != pairs[:-1, 1])
        last = pairs[: breaks[0] + 1] if len(breaks) else pairs
        points = points[np.concatenate((last[:, 0], last[-1:, 1]))]
    if len(points) < 2:
        raise BridgeError(f"curve '{curve.name}' has fewer than two points to walk along")
    local = _transform(np.array(armature.matrix_world.inverted() @ curve.matrix_world), points)
    return [tuple(float(v) for v in p) for p in local]


def _check_unchanged(clip: SourceClip) -> None:
    """Raise :class:`BridgeError` unless ``clip``'s armature still shows the action it was read from.

    A modal bake lets the UI run between slices; writing into an armature whose action
    was swapped, or that was deleted or undone meanwhile, would be wrong or crash.
    """
    try:
        anim_data = clip.obj.animation_data
        same = anim_data is not None and anim_data.action == clip.action and anim_data.action_slot == clip.slot
        name = clip.obj.name
    except ReferenceError:  # the object (or the whole main database, on undo) was replaced
        raise BridgeError("the armature was removed or undone while baking; nothing was written") from None
    if not same:
        raise BridgeError(f"armature '{name}' changed its action while baking; nothing was written")


def bake_object_iter(
    obj: Object,
    settings: BakeSettings,
    obstacles: list[Object] | tuple[Object, ...] = (),
) -> Generator[float, None, tuple[Action, BakeResult]]:
    """Bake the action assigned to armature ``obj``; yields the fraction done, returns ``(action, result)``.

    A generator in the style of ``bpy_extras.anim_utils``' bakes: nothing runs until the
    first ``next()``. The new action is written only after the engine has finished
    (after the last yield, ``1.0``), so closing the generator early, or any exception,
    leaves the blend-file exactly as it was. ``obstacles`` are mesh objects the body
    must not pass through. Every user-fixable problem raises :class:`BridgeError`.
    """
    clip = read_armature(obj)
    graph_clips = [(name, read_other_action(obj, _graph_action(name), clip)) for name in settings.graph_clips]
    if graph_clips:
        settings = replace(settings, clip_name=clip.action.name)
    meshes = obstacles_from_objects(list(obstacles), obj) if obstacles else None
    try:
        result = yield from bake_iter(clip.skeleton, clip.motion, clip.rot_bones, clip.loc_bones, settings,
                                      obstacles=meshes, graph_clips=graph_clips)
    except DivergedError as ex:  # frames as the baked action numbers them
        raise BridgeError(ex.message(clip.frame_start)) from ex
    except SettingsError as ex:
        raise BridgeError(str(ex)) from ex
    yield 1.0
    _check_unchanged(clip)
    return write_action(clip, result, _metadata(clip, result, settings)), result


def bake_object(
    obj: Object,
    settings: BakeSettings,
    progress: Callable[[float], None] | None = None,
    obstacles: list[Object] | tuple[Object, ...] = (),
) -> tuple[Action, BakeResult]:
    """Bake the action assigned to armature ``obj`` into a new assigned action, in one go.

    Drives :func:`bake_object_iter` to the end; ``progress`` is called with each
    fraction done (0..1, the last one 1.0).
    """
    gen = bake_object_iter(obj, settings, obstacles)
    while True:
        try:
            fraction = next(gen)
        except StopIteration as stop:
            return stop.value
        if progress is not None:
            progress(fraction)


# -----------------------------------------------------------------------------
# Obstacles: Blender mesh objects and mesh files -> engine MeshObstacle
#
# The engine's obstacles are closed triangle meshes in the skeleton's space: the
# armature's local space for Blender objects, the BVH file's own coordinates for the
# command line with a BVH input.

OBSTACLE_IMPORTERS = {".obj": "obj_import", ".ply": "ply_import", ".stl": "stl_import"}
# IDs an importer may create (materials from .mtl files, images they reference, ...);
# whatever appears in these during an import is removed afterwards.
_IMPORT_ID_KINDS = ("objects", "meshes", "materials", "images", "textures", "node_groups",
                    "collections", "curves", "lights", "cameras", "worlds")


def _mesh_arrays(mesh: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertex positions (V, 3) and triangle indices (T, 3) of ``mesh``, in bulk."""
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    mesh.calc_loop_triangles()
    tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", tris)
    return co.reshape(-1, 3).astype(np.float64), tris.reshape(-1, 3).astype(np.int64)


def _transform(matrix: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ matrix[:3, :3].T + matrix[:3, 3]


def _obstacle(v: np.ndarray, f: np.ndarray, name: str, what: str, **grid):
    """A MeshObstacle; the engine's checks (closed, finite, not empty) become one BridgeError line."""
    from .mpcm_addon.obstacles import MeshObstacle

    try:
        return MeshObstacle(v, f, name, **grid)
    except ValueError as ex:
        raise BridgeError(f"{what}: {' '.join(str(ex).split())}") from ex


def obstacles_from_objects(objects, armature_obj: Object | None, *, cell: float | None = None,
                           margin: float | None = None) -> list:
    """Engine obstacles (``MeshObstacle``, one per mesh object) in ``armature_obj``'s space.

    ``objects`` is any iterable of objects (e.g. ``collection.all_objects``, which
    includes child collections) or a collection itself; non-mesh objects are skipped,
    an object listed twice counts once. Each mesh is taken as evaluated (modifiers
    applied), triangulated, moved by its world matrix and then into the armature's
    space (``armature.matrix_world.inverted()``; world space when ``armature_obj`` is
    None). ``cell`` and ``margin`` go to ``MeshObstacle``. An empty or open mesh raises
    :class:`BridgeError`."""
    if isinstance(objects, bpy.types.Collection):
        objects = objects.all_objects
    to_arm = np.eye(4)
    if armature_obj is not None:
        to_arm = np.array(armature_obj.matrix_world.inverted(), dtype=np.float64)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    grid = {"cell": cell, "margin": margin}
    result, seen = [], set()
    for obj in objects:
        if obj is None or obj.type != 'MESH' or obj.name_full in seen:
            continue
        seen.add(obj.name_full)
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            v, f = _mesh_arrays(mesh)
            matrix = to_arm @ np.array(evaluated.matrix_world, dtype=np.float64)
        finally:
            evaluated.to_mesh_clear()
        if len(f) == 0:
            raise BridgeError(f"obstacle mesh '{obj.name}' is empty (no faces after modifiers)")
        result.append(_obstacle(_transform(matrix, v), f, obj.name, f"mesh '{obj.name}'", **grid))
    return result


def _bvh_from_world() -> np.ndarray:
    """Blender world -> BVH file coordinates: the inverse of the BVH importer's default
    axis conversion (forward -Z, up Y). The importer bakes that conversion into the
    armature (its object matrix ends up identity), so BVH coordinates x sit at M x."""
    from bpy_extras.io_utils import axis_conversion

    m = np.array(axis_conversion(from_forward='-Z', from_up='Y').to_4x4(), dtype=np.float64)
    return np.round(np.linalg.inv(m))  # a signed permutation: exact


def _snap(matrix: np.ndarray) -> np.ndarray:
    """Importers store their axis conversion in float32; snap entries within 1e-6 of
    0 or +-1 (the signed permutations they are) so file coordinates come back exactly."""
    r = np.round(matrix)
    near = (np.abs(matrix - r) < 1e-6) & (np.abs(r) <= 1.0)
    return np.where(near, r, matrix)


def obstacles_from_files(paths, *, cell: float | None = None, margin: float | None = None) -> list:
    """Engine obstacles (``MeshObstacle``, one per file) from .obj/.ply/.stl files, in
    the coordinates of a BVH file exported by the same tool.

    Each file goes through Blender's own importer at its default settings
    (``wm.obj_import``: forward -Z, up Y; ``wm.ply_import``/``wm.stl_import``: forward Y,
    up Z; scale 1) into a temporary scene; the result is taken back from Blender's world
    with the inverse of the BVH importer's default axis conversion, so an OBJ written Y
    up keeps its coordinates, and mesh and capture line up wherever Blender would put
    both. Every object a file holds joins one obstacle named after the file. The
    imported objects, their data and the scene are removed again. A bad extension, a
    missing or unreadable file, an importer failure, or an empty or open mesh raises
    :class:`BridgeError` naming the file."""
    import os

    to_bvh = _bvh_from_world()
    grid = {"cell": cell, "margin": margin}
    result = []
    for path in paths:
        path = os.fspath(path)
        name = os.path.basename(path)
        ext = os.path.splitext(path)[1].lower()
        if ext not in OBSTACLE_IMPORTERS:
            raise BridgeError(f"obstacle file '{path}' is not a .obj, .ply or .stl file")
        if not os.path.isfile(path):
            raise BridgeError(f"obstacle file not found: '{path}'")
        if not os.access(path, os.R_OK):
            raise BridgeError(f"obstacle file '{path}' is not readable")
        v, f = _import_mesh_file(path, OBSTACLE_IMPORTERS[ext])
        if len(f) == 0:
            raise BridgeError(f"obstacle file '{path}' holds no mesh faces")
        result.append(_obstacle(_transform(to_bvh, v), f, os.path.splitext(name)[0], f"file '{path}'", **grid))
    return result


def _import_mesh_file(path: str, operator: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (world space, after the importer's own transforms) and triangles of all
    the mesh objects ``path`` imports to; leaves ``bpy.data`` as it found it."""
    before = {kind: {id_.session_uid for id_ in getattr(bpy.data, kind)} for kind in _IMPORT_ID_KINDS}
    scene = bpy.data.scenes.new("MPCM obstacle import")
    try:
        try:
            with bpy.context.temp_override(scene=scene, view_layer=scene.view_layers[0]):
                status = getattr(bpy.ops.wm, operator)(filepath=path)
        except (RuntimeError, TypeError) as ex:
            message = " ".join(str(ex).split()) or type(ex).__name__
            raise BridgeError(f"cannot import obstacle file '{path}': {message}") from None
        if 'FINISHED' not in status:
            raise BridgeError(f"cannot import obstacle file '{path}': the importer cancelled")
        verts, tris, base = [], [], 0
        for obj in scene.objects:
            if obj.type != 'MESH':
                continue
            v, f = _mesh_arrays(obj.data)
            verts.append(_transform(_snap(np.array(obj.matrix_world, dtype=np.float64)), v))
            tris.append(f + base)
            base += len(v)
    finally:
        new = [id_ for kind in _IMPORT_ID_KINDS for id_ in getattr(bpy.data, kind)
               if id_.session_uid not in before[kind]]
        if new:
            bpy.data.batch_remove(new)
        bpy.data.scenes.remove(scene)
    if not tris:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(verts), np.concatenate(tris)


# -----------------------------------------------------------------------------
# Live preview: one pose per frame into the pose bones (see live.py)


def pose_rotation_values(mode: str, quats: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Channel values ``(k, 3|4)`` of rotation ``mode`` for scalar-last ``quats`` ``(k, 4)``.

    Of the equivalent values the ones nearest ``near`` ``(k, 3|4)`` (the source's at
    that frame) are chosen, so an unchanged pose writes back the source's own numbers.
    """
    wxyz = quats[:, [3, 0, 1, 2]]
    if mode == "QUATERNION":
        flip = np.einsum("ki,ki->k", wxyz, near) < 0.0
        wxyz[flip] *= -1.0
        return wxyz
    if mode == "AXIS_ANGLE":
        return _axis_angle(wxyz, near)
    order = _euler_order(mode)
    values = np.empty((len(quats), 3))
    values[:, order] = euler_nearest(quats, mode.lower(), near=near[:, order])
    return values


def armature_vector(obj: Object, world) -> np.ndarray:
    """World-space vector ``world`` (a force, 3 numbers) in armature ``obj``'s space, the engine's.

    Only ``obj``'s rotation and scale apply, not its translation.
    """
    return np.array(obj.matrix_world.to_3x3().inverted_safe() @ Vector(world), dtype=np.float64)


class PoseWriter:
    """Writes live poses (``mpcm_addon.live.LivePose``) into ``clip.obj``'s pose bones.

    One ``foreach_set`` per channel (location and each rotation property in use) over
    all pose bones: buffers are refreshed with every bone's current values, and the
    rows of the animated bones are overwritten each frame. Each bone is written in its
    own rotation mode. Everything that depends only on the armature (bone order,
    rotation mode groups, the source values that pick equivalent rotations) is worked
    out once, so a frame has no Python loop over bones.
    """

    def __init__(self, clip: SourceClip) -> None:
        bones = clip.obj.pose.bones
        order = {pb.name: i for i, pb in enumerate(bones)}
        row = np.array([order[name] for name in clip.bone_names], dtype=np.int64)  # skeleton -> pose bone
        modes = np.array(clip.rotation_modes)
        self.bone_count = len(bones)
        self._buffers: dict[str, np.ndarray] = {}
        # Per rotation mode: (mode, channel buffer, rows into the pose's rotations, pose bone rows,
        # source values (F, k, width) that choose among equivalent rotations).
        self._groups: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for mode in sorted(set(modes[clip.rot_bones])):
            picks = np.flatnonzero(modes[clip.rot_bones] == mode)
            prop = ROTATION_PATHS[mode][0]
            near = np.stack([clip.source_rotations[int(b)] for b in clip.rot_bones[picks]], axis=1)
            self._groups.append((mode, self._buffer(bones, prop), picks, row[clip.rot_bones[picks]], near))
        self._locations = (self._buffer(bones, "location"), row[clip.loc_bones]) if len(clip.loc_bones) else None

    def _buffer(self, bones, prop: str) -> np.ndarray:
        """``(B, width)`` float32 values of every pose bone's ``prop`` (shared per property)."""
        if prop not in self._buffers:
            width = dict(ROTATION_PATHS.values()).get(prop, 3)  # location: 3
            flat = np.empty(width * len(bones), dtype=np.float32)
            bones.foreach_get(prop, flat)
            self._buffers[prop] = flat.reshape(-1, width)
        return self._buffers[prop]

    def write(self, obj: Object, pose) -> None:
        """Set ``obj``'s pose to ``pose`` and tag it so the depsgraph shows it.

        Raises :class:`BridgeError` when the armature's bones changed since this writer was made.
        """
        bones = obj.pose.bones
        if len(bones) != self.bone_count:
            raise BridgeError(f"armature '{obj.name}' changed its bones")
        # Whole channels are written back: the rows of bones not driven here must hold
        # their current values (the user may have moved them), not those of the start.
        for prop, buffer in self._buffers.items():
            bones.foreach_get(prop, buffer.reshape(-1))
        for mode, buffer, picks, rows, near in self._groups:
            frame = min(pose.source_frame, len(near) - 1)
            buffer[rows] = pose_rotation_values(mode, pose.quats[picks], near[frame])
        if self._locations is not None:
            buffer, rows = self._locations
            buffer[rows] = pose.locs
        for prop, buffer in self._buffers.items():
            bones.foreach_set(prop, buffer.reshape(-1))
        # foreach_set runs no RNA updates. A data tag re-evaluates the pose from these
        # values; a plain tag would also re-run the action and undo them.
        obj.update_tag(refresh={'DATA'})
