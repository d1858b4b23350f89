"""Sidebar panels of the MPCM Bake add-on."""

import bpy

from .sidebar import VIEW3D_PT_mpcm, VIEW3D_PT_mpcm_bone, VIEW3D_PT_mpcm_results

classes = (VIEW3D_PT_mpcm, VIEW3D_PT_mpcm_bone, VIEW3D_PT_mpcm_results)

register, unregister = bpy.utils.register_classes_factory(classes)
