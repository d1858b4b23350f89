"""Bake settings stored on the scene, per-bone overrides, and the last bake's summary:
the property groups and their registration (``scene_settings`` turns them into the
engine's settings).

No ``from __future__ import annotations`` here: Blender reads property definitions
from class annotations and needs them as real objects, not strings.

Environmental constraints are entered the way Blender shows the scene: heights and
forces in world units and axes (Z up), frames as scene frame numbers.
"""

import json

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)
from bpy.types import Action, Collection, Object, PropertyGroup

from .live_preview import MPCM_PG_live
from .scene_settings import OBSTACLE_COLLECTION, RANGE_EXAMPLE

GRAPH_THRESHOLD = 0.04  # body sizes; the engine's motion_graph.DEFAULT_THRESHOLD (not imported: no numpy here)

CONTACT_MODES = (
    ('auto', "Auto",
     "A contact if its name looks like a foot or toe, unless some bone is set to Always"),
    ('always', "Always a Contact",
     "A contact bone; once any bone is set to Always, only those bones are contacts"),
    ('never', "Never", "Never a contact, even when its name looks like a foot"),
)


class MPCM_PG_push(PropertyGroup):
    """A push on one bone: a force applied for a few frames of the baked action."""

    bone: StringProperty(
        name="Bone",
        description="Pose bone that is pushed (its chain takes the force)",
        default="",
    )
    frame: IntProperty(
        name="Frame",
        description="Scene frame of the baked action where the push starts",
        default=1,
    )
    frames: IntProperty(
        name="Duration",
        description="How many frames the push lasts",
        default=6, min=1, soft_max=60,
    )
    force: FloatVectorProperty(
        name="Force",
        description="Push force along the world axes, in bundle weight × scene units / s²",
        subtype='XYZ', size=3, default=(0.0, 0.0, 0.0),
    )


class MPCM_PG_graph_action(PropertyGroup):
    """An extra action of the same armature whose frames join the motion graph."""

    action: PointerProperty(
        type=Action,
        name="Action",
        description="Another capture of the same armature (the same bones) for the motion graph",
    )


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
        description="Playback speed of the capture (keyframe it to change it over time); the baked action is "
                    "as long as it plays",
        default=1.0, min=0.5, max=2.0,
        options={'ANIMATABLE'},
    )
    extend: IntProperty(
        name="Length",
        description="Frames of motion a motion graph makes from the capture (0: bake the capture as it is)",
        default=0, min=0, soft_max=10000,
    )
    turn: FloatProperty(
        name="Turn Rate",
        description="Degrees per second the heading turns (positive: to the left, counter-clockwise seen from above)",
        default=0.0, soft_min=-180.0, soft_max=180.0,
    )
    seed: IntProperty(
        name="Seed",
        description="Seed of the walk through the motion graph: each seed gives another arrangement",
        default=0, min=0,
    )
    graph_threshold: FloatProperty(
        name="Threshold",
        description=(
            "Largest pose difference a transition may have, in body heights (higher: more transitions)"
        ),
        default=GRAPH_THRESHOLD, min=1e-4, soft_max=0.2, precision=3, step=0.1,
    )
    graph_actions: CollectionProperty(
        type=MPCM_PG_graph_action, name="Graph Actions",
        description="More actions of the same armature whose frames join the motion graph (a library)",
    )
    active_graph_action_index: IntProperty(name="Active Graph Action", default=0, options={'HIDDEN'})
    path_curve: PointerProperty(
        type=Object,
        name="Path",
        description="Curve object to walk along (optional); the walk starts at its first point",
        poll=lambda _self, obj: obj.type == 'CURVE',
    )
    smoothing: FloatProperty(
        name="Smoothing",
        description="How strongly to smooth, without lag: 0 is the capture, cleaned; 1 is strong",
        default=0.0, min=0.0, max=1.0, subtype='FACTOR',
    )
    # Off in the sidebar: a click's check (the capture and the result) costs about as much
    # as the rest of the click. The command line checks by default (--no-physics), where a
    # batch report wants it.
    physics: BoolProperty(
        name="Physics Check",
        description="Also measure where the motion needs forces no ground can give (Metrics > Physics); "
                    "about doubles a bake's time",
        default=False,
    )
    velocity_weight: FloatProperty(
        name="Velocity Weight",
        description="Matcher weight of velocity errors relative to position errors",
        default=1.0, min=0.0, soft_max=10.0,
    )
    ground: EnumProperty(
        name="Ground",
        description="Where the ground is; the feet are kept from sinking below it",
        items=(
            ('auto', "Auto", "The capture's own floor: the lowest its body reaches (never lifts a capture that "
                             "stands on it; none for a skeleton without contact bones, such as a hand)"),
            ('height', "Height", "A level ground at the given height"),
            ('off', "Off", "No ground"),
        ),
        default='auto',
    )
    ground_height: FloatProperty(
        name="Height",
        description="Height of the ground along world Z, in scene length units",
        default=0.0, subtype='DISTANCE',
    )
    footskate: BoolProperty(
        name="Clear Footskate",
        description=(
            "Hold contact bones in place while they are planted, so the feet do not slide; "
            "the root then follows the planted feet"
        ),
        default=False,
    )
    obstacle_collection: PointerProperty(
        type=Collection,
        name="Obstacles",
        description=(
            f"Collection of meshes the body must not pass through "
            f"(unset: the collection named \"{OBSTACLE_COLLECTION}\", if there is one)"
        ),
    )
    pushes: CollectionProperty(type=MPCM_PG_push, name="Pushes")
    active_push_index: IntProperty(name="Active Push", default=0, options={'HIDDEN'})
    bone_index: IntProperty(
        name="Bone", description="Row of the bone list; the bone picked becomes the active bone",
        default=0, options={'HIDDEN'}, update=lambda self, context: _activate_listed_bone(self, context),
    )
    worst_track: EnumProperty(
        name="Frames Of",
        description="Whose worst frames and physics flagged ranges the Metrics panels list",
        items=(
            ('result', "Result", "Worst frames of the baked result"),
            ('baseline', "Baseline", "Worst frames of the baseline (bundles without matchers)"),
            ('reference', "Input", "Worst frames of the input capture, e.g. its pops"),
        ),
        default='result',
    )
    recovery_threshold: FloatProperty(
        name="Recovery Threshold",
        description="A pushed point back within this distance of the capture, in body heights, has "
                    "recovered; the clock waits until then",
        default=0.02, min=1e-4, soft_max=0.2, precision=3, step=0.1,
    )
    live: PointerProperty(type=MPCM_PG_live, name="Live Preview")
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


def _activate_listed_bone(settings: "MPCM_PG_settings", context: bpy.types.Context) -> None:
    """Make the bone picked in the bone list the armature's active bone (the Active Bone panel shows it)."""
    obj = context.active_object
    if obj is not None and obj.type == 'ARMATURE' and obj.pose is not None \
            and 0 <= settings.bone_index < len(obj.pose.bones):
        bone = obj.pose.bones[settings.bone_index].bone
        if obj.data.bones.active != bone:
            obj.data.bones.active = bone


# -----------------------------------------------------------------------------
# Registration

POSE_BONE_PROPERTIES = ("mpcm_weight", "mpcm_contact", "mpcm_contact_frames", "mpcm_radius")
classes = (MPCM_PG_push, MPCM_PG_graph_action, MPCM_PG_live, MPCM_PG_settings)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.mpcm = PointerProperty(type=MPCM_PG_settings, name="MPCM Bake")
    bpy.types.PoseBone.mpcm_weight = FloatProperty(
        name="MPCM Weight",
        description="Bundle weight of this bone in the MPCM bake (0 uses the global weight)",
        default=0.0, min=0.0, soft_max=50.0,
    )
    bpy.types.PoseBone.mpcm_contact = EnumProperty(
        name="MPCM Contact",
        description="Whether this bone touches the ground (its planted frames are held in place)",
        items=CONTACT_MODES,
        default='auto',
    )
    bpy.types.PoseBone.mpcm_contact_frames = StringProperty(
        name="MPCM Contact Frames",
        description=f"Scene frames where this contact is held planted, e.g. '{RANGE_EXAMPLE}' (others are detected)",
        default="",
    )
    bpy.types.PoseBone.mpcm_radius = FloatProperty(
        name="MPCM Radius",
        description="Radius of this bone's collision capsule, world units (0: none, it collides at its joints)",
        default=0.0, min=0.0, soft_max=1.0, subtype='DISTANCE',
    )


def unregister() -> None:
    for name in reversed(POSE_BONE_PROPERTIES):
        delattr(bpy.types.PoseBone, name)
    del bpy.types.Scene.mpcm
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
