"""The MPCM tab of the 3D View sidebar: settings, the bake button, the last bake's metrics."""

from bpy.types import Context, Panel, UILayout

TRACKS = (("result", "Result"), ("baseline", "Baseline"), ("reference", "Reference"))


class _MPCMPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "MPCM"


def _metrics_source(context: Context) -> tuple[str, dict]:
    """Metrics to show: the active object's baked action if it is one, else the last bake."""
    obj = context.active_object
    action = obj.animation_data.action if obj and obj.animation_data else None
    if action is not None and "mpcm" in action:
        meta = action["mpcm"].to_dict()
        return action.name, meta.get("metrics", {})
    summary = context.scene.mpcm.last_summary()
    return summary.get("action", ""), summary.get("metrics", {})


def _draw_metrics(layout: UILayout, metrics: dict) -> None:
    grid = layout.grid_flow(row_major=True, columns=3, even_columns=True, align=True)
    for text in ("", "Discontinuity", "Delay (frames)"):
        grid.label(text=text)
    for key, label in TRACKS:
        values = metrics.get(key)
        if not values:
            continue
        grid.label(text=label)
        grid.label(text=f"{values.get('discontinuity', float('nan')):.4f}")
        grid.label(text=f"{values.get('delay_frames', float('nan')):.2f}")


class VIEW3D_PT_mpcm(_MPCMPanel, Panel):
    bl_label = "MPCM Bake"

    def draw(self, context: Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        settings = context.scene.mpcm

        layout.prop(settings, "mode")
        col = layout.column()
        col.active = settings.mode == 'mpcm'  # the baseline has no matcher
        col.prop(settings, "solver")
        sub = col.column()
        sub.active = settings.solver != 'exact'
        sub.prop(settings, "iterations")
        col.prop(settings, "velocity_weight")

        col = layout.column(align=True)
        col.prop(settings, "weight")
        col.prop(settings, "spring")
        col.prop(settings, "damping")
        layout.prop(settings, "speed")

        layout.separator()
        layout.operator("mpcm.bake", icon='ACTION')


class VIEW3D_PT_mpcm_bone(_MPCMPanel, Panel):
    bl_label = "Active Bone"
    bl_parent_id = "VIEW3D_PT_mpcm"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context: Context) -> bool:
        return context.active_pose_bone is not None

    def draw(self, context: Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        bone = context.active_pose_bone
        layout.prop(bone, "mpcm_weight", text="Weight")
        if bone.mpcm_weight == 0.0:
            layout.label(text="Uses the global weight", icon='INFO')


class VIEW3D_PT_mpcm_results(_MPCMPanel, Panel):
    bl_label = "Last Bake"
    bl_parent_id = "VIEW3D_PT_mpcm"

    def draw(self, context: Context) -> None:
        layout = self.layout
        name, metrics = _metrics_source(context)
        if not metrics:
            layout.label(text="Nothing baked yet")
            return
        layout.label(text=name, icon='ACTION')
        _draw_metrics(layout, metrics)
        summary = context.scene.mpcm.last_summary()
        if summary.get("action") == name and "frames" in summary:
            layout.label(text=f"{summary['frames']} frames, {summary['dofs']} DOFs, {summary['seconds']:.2f} s")
