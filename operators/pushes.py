"""Add and remove the user pushes of the MPCM bake (the list in the sidebar's Pushes panel),
and the extra actions of the motion graph (the Extend panel's list)."""

import bpy
from bpy.props import StringProperty
from bpy.types import Context, Operator

from .polls import ActiveArmatureMixin, active_pose_bone


class _ActivePushMixin:
    """Available when the scene's push list has an active item."""

    @classmethod
    def poll(cls, context: Context) -> bool:
        settings = context.scene.mpcm
        if not settings.pushes:
            cls.poll_message_set("There are no pushes")
            return False
        if not 0 <= settings.active_push_index < len(settings.pushes):
            cls.poll_message_set("No push is selected")
            return False
        return True


class MPCM_OT_push_add(ActiveArmatureMixin, Operator):
    """Add a push on the active bone, starting at the current frame"""

    bl_idname = "mpcm.push_add"
    bl_label = "Add Push"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context: Context) -> set[str]:
        settings = context.scene.mpcm
        push = settings.pushes.add()
        bone = active_pose_bone(context)
        if bone is not None and bone.id_data == context.active_object:
            push.bone = bone.name
        push.frame = context.scene.frame_current
        settings.active_push_index = len(settings.pushes) - 1
        return {'FINISHED'}


class MPCM_OT_push_remove(_ActivePushMixin, Operator):
    """Remove the selected push"""

    bl_idname = "mpcm.push_remove"
    bl_label = "Remove Push"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context: Context) -> set[str]:
        settings = context.scene.mpcm
        settings.pushes.remove(settings.active_push_index)
        settings.active_push_index = min(settings.active_push_index, len(settings.pushes) - 1)
        return {'FINISHED'}


class MPCM_OT_graph_action_add(ActiveArmatureMixin, Operator):
    """Add an action to the motion graph (the named one, else the assigned one, to pick another in the list)"""

    bl_idname = "mpcm.graph_action_add"
    bl_label = "Add Graph Action"
    bl_options = {'REGISTER', 'UNDO'}

    action: StringProperty(name="Action", description="Name of the action to add (empty: pick it in the list)")

    def execute(self, context: Context) -> set[str]:
        settings = context.scene.mpcm
        action = bpy.data.actions.get(self.action) if self.action else None
        if self.action and action is None:
            self.report({'ERROR'}, f"No action named '{self.action}'")
            return {'CANCELLED'}
        item = settings.graph_actions.add()
        item.action = action
        settings.active_graph_action_index = len(settings.graph_actions) - 1
        return {'FINISHED'}


class MPCM_OT_graph_action_remove(Operator):
    """Remove the selected action from the motion graph"""

    bl_idname = "mpcm.graph_action_remove"
    bl_label = "Remove Graph Action"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context: Context) -> bool:
        settings = context.scene.mpcm
        if not 0 <= settings.active_graph_action_index < len(settings.graph_actions):
            cls.poll_message_set("No graph action is selected")
            return False
        return True

    def execute(self, context: Context) -> set[str]:
        settings = context.scene.mpcm
        settings.graph_actions.remove(settings.active_graph_action_index)
        settings.active_graph_action_index = min(settings.active_graph_action_index, len(settings.graph_actions) - 1)
        return {'FINISHED'}
