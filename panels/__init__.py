"""Sidebar panels of the MPCM Bake add-on."""

import bpy

from .bones import MPCM_UL_bones, VIEW3D_PT_mpcm_bones
from .compare import VIEW3D_PT_mpcm_compare
from .live import VIEW3D_PT_mpcm_live
from .metrics import VIEW3D_PT_mpcm_metrics, VIEW3D_PT_mpcm_physics, VIEW3D_PT_mpcm_worst_frames
from .sidebar import (
    MPCM_UL_graph_actions,
    MPCM_UL_pushes,
    VIEW3D_PT_mpcm,
    VIEW3D_PT_mpcm_bone,
    VIEW3D_PT_mpcm_environment,
    VIEW3D_PT_mpcm_extend,
    VIEW3D_PT_mpcm_pushes,
    VIEW3D_PT_mpcm_results,
)

# Sub-panels appear in registration order.
classes = (
    MPCM_UL_graph_actions,
    MPCM_UL_pushes,
    VIEW3D_PT_mpcm,
    VIEW3D_PT_mpcm_environment,
    VIEW3D_PT_mpcm_extend,
    VIEW3D_PT_mpcm_pushes,
    VIEW3D_PT_mpcm_bone,
    VIEW3D_PT_mpcm_results,
    VIEW3D_PT_mpcm_compare,
    VIEW3D_PT_mpcm_live,
)
# Bones (presets, per-bone list), then Metrics with its Worst Frames and Physics (parents before children).
classes += (MPCM_UL_bones, VIEW3D_PT_mpcm_bones, VIEW3D_PT_mpcm_metrics, VIEW3D_PT_mpcm_worst_frames,
            VIEW3D_PT_mpcm_physics)

register, unregister = bpy.utils.register_classes_factory(classes)
