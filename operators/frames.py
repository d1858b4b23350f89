"""Jump the timeline to a frame (the worst frames listed in the sidebar's Metrics panel)."""

from bpy.props import IntProperty
from bpy.types import Context, Operator


class MPCM_OT_jump_to_frame(Operator):
    """Jump the timeline to this frame"""

    bl_idname = "mpcm.jump_to_frame"
    bl_label = "Jump to Frame"
    # Like Blender's own frame changes: one undo step for a run of jumps.
    bl_options = {'REGISTER', 'UNDO', 'UNDO_GROUPED'}
    bl_undo_group = "Frame Change"

    frame: IntProperty(name="Frame", description="Scene frame to show")

    @classmethod
    def poll(cls, context: Context) -> bool:
        if context.scene is None:
            cls.poll_message_set("No scene")
            return False
        return True

    def execute(self, context: Context) -> set[str]:
        context.scene.frame_set(self.frame)  # frame_set, not frame_current: the pose updates too
        return {'FINISHED'}
