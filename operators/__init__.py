"""Operators of the MPCM Bake add-on."""

import bpy

from .bake import MPCM_OT_bake

classes = (MPCM_OT_bake,)

register, unregister = bpy.utils.register_classes_factory(classes)
