"""Bake settings stored on the scene, per-bone weight overrides, and the last bake's summary.

No ``from __future__ import annotations`` here: Blender reads property definitions
from class annotations and needs them as real objects, not strings.
"""

import json
from typing import TYPE_CHECKING

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty
from bpy.types import Object, PropertyGroup

if TYPE_CHECKING:
    from .mpcm_addon.bake import BakeSettings


class MPCM_PG_settings(PropertyGroup):
    """Settings of the MPCM bake (mirrors the engine's ``BakeSettings``)."""

    mode: EnumProperty(
        name="Mode",
        description="How the bundles follow the capture",
        items=(
            ('mpcm', "MPCM", "Predictive matching: the bundles anticipate the capture, so the result does not lag"),
            ('baseline', "Baseline", "The bundles chase the capture directly (smooth but delayed)"),
        ),
        default='mpcm',
    )
    solver: EnumProperty(
        name="Solver",
        description="How the matcher finds the desired state each frame",
        items=(
            ('exact', "Exact", "Closed-form least squares (fastest, exact)"),
            ('gd', "Gradient Descent", "Warm-started gradient descent, as in the paper"),
            ('cg', "Conjugate Gradient", "Warm-started conjugate gradient"),
        ),
        default='exact',
    )
    iterations: IntProperty(
        name="Iterations",
        description="Solver iterations per frame (gradient descent and conjugate gradient only)",
        default=10, min=1, soft_max=100,
    )
    weight: FloatProperty(
        name="Weight",
        description="Bundle mass for every DOF; heavier bundles give smoother motion",
        default=4.0, min=0.01, soft_max=50.0,
    )
    spring: FloatProperty(
        name="Spring",
        description="Spring constant pulling each DOF toward its mean pose",
        default=1.0, min=0.0, soft_max=20.0,
    )
    damping: FloatProperty(
        name="Damping",
        description="Damping of every bundle",
        default=0.3, min=0.0, soft_max=10.0,
    )
    speed: FloatProperty(
        name="Speed",
        description="Playback speed of the capture; the baked action is shorter or longer to match",
        default=1.0, min=0.5, max=2.0,
    )
    velocity_weight: FloatProperty(
        name="Velocity Weight",
        description="Matcher weight of velocity errors relative to position errors",
        default=1.0, min=0.0, soft_max=10.0,
    )
    last_report: StringProperty(
        name="Last Bake",
        description="Summary of the last bake (JSON), shown in the sidebar",
        default="",
        options={'HIDDEN'},
    )

    def last_summary(self) -> dict:
        """The last bake's summary, or an empty dict if there is none (or it is unreadable)."""
        try:
            summary = json.loads(self.last_report) if self.last_report else {}
        except ValueError:
            return {}
        return summary if isinstance(summary, dict) else {}


def bone_weights(obj: Object | None) -> dict[str, float]:
    """Per-bone weight overrides of armature ``obj`` (pose bones with ``mpcm_weight`` > 0)."""
    if obj is None or obj.type != 'ARMATURE' or obj.pose is None:
        return {}
    return {pb.name: float(pb.mpcm_weight) for pb in obj.pose.bones if pb.mpcm_weight > 0.0}


def to_settings(pg: MPCM_PG_settings, obj: Object | None = None) -> "BakeSettings":
    """Engine settings from the scene's property group, with ``obj``'s bone overrides."""
    # Imported here so registering the add-on does not load numpy and scipy.
    from .mpcm_addon.bake import BakeSettings

    return BakeSettings(
        mode=pg.mode,
        solver=pg.solver,
        iterations=int(pg.iterations),
        weight=float(pg.weight),
        spring=float(pg.spring),
        damping=float(pg.damping),
        speed=float(pg.speed),
        velocity_weight=float(pg.velocity_weight),
        bone_weights=bone_weights(obj),
    )


def register() -> None:
    bpy.utils.register_class(MPCM_PG_settings)
    bpy.types.Scene.mpcm = PointerProperty(type=MPCM_PG_settings, name="MPCM Bake")
    bpy.types.PoseBone.mpcm_weight = FloatProperty(
        name="MPCM Weight",
        description="Bundle weight of this bone in the MPCM bake (0 uses the global weight)",
        default=0.0, min=0.0, soft_max=50.0,
    )


def unregister() -> None:
    del bpy.types.PoseBone.mpcm_weight
    del bpy.types.Scene.mpcm
    bpy.utils.unregister_class(MPCM_PG_settings)
