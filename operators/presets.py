"""Body presets and contact picking: the operators of the sidebar's Bones panel."""

from bpy.props import EnumProperty
from bpy.types import Context, Operator

from .polls import ActiveArmatureMixin, selected_pose_bones_of
from ..presets import apply_preset, describe, preset_items


class MPCM_OT_apply_preset(ActiveArmatureMixin, Operator):
    """Set the bake settings, contact bones and weight overrides that suit this kind of body"""

    bl_idname = "mpcm.apply_preset"
    bl_label = "Apply Preset"
    bl_options = {'REGISTER', 'UNDO'}

    preset: EnumProperty(name="Preset", description="Kind of body", items=preset_items)

    def execute(self, context: Context) -> set[str]:
        applied = apply_preset(context.scene, context.active_object, self.preset)
        self.report({'INFO'}, describe(applied))
        return {'FINISHED'}


def selected_pose_bones(context: Context) -> list:
    """The active armature's selected pose bones (Pose Mode selection, else the bones' select flags)."""
    obj = context.active_object
    if obj is None or obj.type != 'ARMATURE' or obj.pose is None:
        return []
    chosen = getattr(context, "selected_pose_bones_from_active_object", None)
    if chosen is not None:
        return list(chosen)
    return selected_pose_bones_of(obj)  # outside Pose Mode: the bones' own selection


class MPCM_OT_contacts_mark_selected(ActiveArmatureMixin, Operator):
    """Make the selected bones the contact bones (set to Always); the other bones' modes are kept"""

    bl_idname = "mpcm.contacts_mark_selected"
    bl_label = "Mark Selected as Contacts"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context: Context) -> bool:
        if not super().poll(context):
            return False
        if not selected_pose_bones(context):
            cls.poll_message_set("Select the contact bones first (in Pose Mode)")
            return False
        return True

    def execute(self, context: Context) -> set[str]:
        bones = selected_pose_bones(context)
        for pb in bones:
            pb.mpcm_contact = 'always'
        self.report({'INFO'}, f"{len(bones)} contact bone{'s' if len(bones) != 1 else ''}: "
                              f"{', '.join(pb.name for pb in bones)}")
        return {'FINISHED'}


class MPCM_OT_contacts_clear(ActiveArmatureMixin, Operator):
    """Set every bone of the armature back to Auto: contacts are detected from the motion again"""

    bl_idname = "mpcm.contacts_clear"
    bl_label = "Clear Contacts"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context: Context) -> bool:
        if not super().poll(context):
            return False
        if all(pb.mpcm_contact == 'auto' for pb in context.active_object.pose.bones):
            cls.poll_message_set("No bone is set to Always or Never")
            return False
        return True

    def execute(self, context: Context) -> set[str]:
        changed = [pb for pb in context.active_object.pose.bones if pb.mpcm_contact != 'auto']
        for pb in changed:
            pb.mpcm_contact = 'auto'
        self.report({'INFO'}, f"{len(changed)} bone{'s' if len(changed) != 1 else ''} back to Auto")
        return {'FINISHED'}
