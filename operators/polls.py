"""Poll mixins shared by the MPCM operators: one place says why an operator is unavailable."""

import bpy
from bpy.types import Context, Object


class ActiveArmatureMixin:
    """Available when the active object is an armature."""

    @classmethod
    def poll(cls, context: Context) -> bool:
        obj = context.active_object
        if obj is None:
            cls.poll_message_set("No active object; select an armature")
            return False
        if obj.type != 'ARMATURE':
            cls.poll_message_set(f"Active object '{obj.name}' is not an armature")
            return False
        return True


def not_bakeable_message(obj: Object) -> str | None:
    """Why a new action could not be kept on ``obj``, or None if it can.

    A linked object is re-read from its library on every load: an action assigned to it
    here is neither saved with it nor used by anything saved, so the next save drops it.
    A library override (editable) keeps its own animation, so that is what to bake.
    """
    if obj.library is not None:
        return (f"'{obj.name}' is linked from {bpy.path.basename(obj.library.filepath)}: make a library "
                "override (Object > Library Override > Make) to bake it")
    if obj.override_library is not None and not obj.is_editable:
        return (f"'{obj.name}' is a library override that is not editable: make it editable "
                "(Object > Library Override > Make) to bake it")
    return None


class ArmatureWithActionMixin(ActiveArmatureMixin):
    """Available for an armature with an action assigned that a bake can keep, outside Edit Mode."""

    @classmethod
    def poll(cls, context: Context) -> bool:
        if not super().poll(context):
            return False
        obj = context.active_object
        if (message := not_bakeable_message(obj)) is not None:
            cls.poll_message_set(message)
            return False
        if obj.mode == 'EDIT':
            cls.poll_message_set("Leave Edit Mode first")
            return False
        anim_data = obj.animation_data
        if anim_data is None or anim_data.action is None:
            cls.poll_message_set(f"Armature '{obj.name}' has no action assigned")
            return False
        if anim_data.use_tweak_mode:
            cls.poll_message_set("Exit NLA tweak mode first")
            return False
        return True


def active_pose_bone(context: Context):
    """The pose bone the user works on, or None.

    Blender's ``context.active_pose_bone`` exists only in Pose Mode (or Weight Paint on
    the deforming armature); outside it the active armature still has an active bone
    (the Properties editor and the MPCM bone list show and pick it), which is used then.
    Edit Mode has no pose bones to set.
    """
    bone = getattr(context, "active_pose_bone", None)
    if bone is not None:
        return bone
    obj = context.active_object
    if obj is None or obj.type != 'ARMATURE' or obj.pose is None or obj.mode == 'EDIT':
        return None
    active = obj.data.bones.active
    return obj.pose.bones.get(active.name) if active is not None else None


# Where bone selection lives: on the pose bone from Blender 5.0, on the bone in 4.5.
SELECT_ON_POSE_BONE = "select" in bpy.types.PoseBone.bl_rna.properties


def selected_pose_bones_of(obj: Object) -> list:
    """Selected pose bones of ``obj`` (see ``SELECT_ON_POSE_BONE``)."""
    return [pb for pb in obj.pose.bones if (pb.select if SELECT_ON_POSE_BONE else pb.bone.select)]
