"""Operators of the MPCM Bake add-on."""

import bpy

from .bake import MPCM_OT_bake
from .compare import classes as compare_classes
from .live import MPCM_OT_live_reanchor
from .pushes import MPCM_OT_push_add, MPCM_OT_push_remove

classes = (MPCM_OT_bake, MPCM_OT_push_add, MPCM_OT_push_remove, *compare_classes, MPCM_OT_live_reanchor)

register, unregister = bpy.utils.register_classes_factory(classes)
