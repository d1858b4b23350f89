"""A small generated biped with a procedural walk: the tests' quick rig (no scene around it).

The four full sample scenes are in ``catalog.SCENES``; this one is just an armature and its
action, built in a fraction of a second, with a known pop at frame 60 (0-based).

The motion is authored here (no third-party capture): a sinusoidal walk cycle with
forward travel, plus tracker-like jitter and one dropped-marker pop so that the bake
has something to clean. It is written as a BVH with the engine's writer and brought
in through Blender's own BVH importer, which makes a normal armature and action.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mpcm_addon.bvh import BvhFile
from . import biped
from .authoring import BoneSpec, Rig

FPS = 30
FRAMES = 150
POP_FRAME = 60

# The sample scenes' biped, standing a little taller (metres, Y up, facing +Z).
BONES = [BoneSpec("Hips", None, (0.0, 0.95, 0.0)), *biped.BONES[1:]]


def demo_rig(seed: int = 7) -> Rig:
    """The demo walk as an authored :class:`~.authoring.Rig`."""
    rig = Rig(BONES, FRAMES, FPS)
    t = rig.t
    phase = 2.0 * np.pi * t / 1.1  # one stride pair per 1.1 s
    rig.root_position(np.stack((0.02 * np.sin(phase), 0.95 + 0.02 * np.cos(2 * phase), 1.3 * t), axis=1))
    rig.rot("Hips", "Y", 6 * np.sin(phase))
    rig.rot("Spine", "Y", -4 * np.sin(phase))
    rig.rot("Chest", "X", 4 + 2 * np.cos(2 * phase))
    for side, sign in biped.SIDES:
        rig.rot(f"{side}UpLeg", "X", -25 * sign * np.sin(phase))
        rig.rot(f"{side}Leg", "X", 30 + 30 * np.sin(phase + sign * 1.2))
        rig.rot(f"{side}Foot", "X", -10 * sign * np.sin(phase + 0.5))
        rig.rot(f"{side}Arm", "X", 20 * sign * np.sin(phase))
        rig.rot(f"{side}Arm", "Z", sign * 8.0)
        rig.rot(f"{side}ForeArm", "X", -15 - 10 * np.cos(phase))
    # Tracker jitter and one dropped-marker pop on the rotations only (degrees).
    rng = np.random.default_rng(seed)
    rig.values[:, 3:] += rng.normal(0.0, 0.6, size=rig.values[:, 3:].shape)
    rig.values[POP_FRAME, 3:] += rng.normal(0.0, 12.0, size=rig.values.shape[1] - 3)
    return rig


def demo_bvh(seed: int = 7) -> tuple[BvhFile, np.ndarray]:
    """The demo skeleton and its motion values (degrees, metres)."""
    bvh = demo_rig(seed).bvh()
    return bvh, bvh.values


def write_demo_scene(path: Path) -> Path:
    """Write a .blend with armature 'DemoRig' carrying action 'DemoWalk'."""
    import bpy

    from . import blend

    blend.new_scene()
    blend.import_rig(demo_rig(), "DemoRig", "DemoWalk")
    path.unlink(missing_ok=True)  # a fresh file, not a .blend1 backup of the last demo
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False)
    return path
