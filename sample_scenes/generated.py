"""A small generated biped with a procedural walk: the tests' quick rig (no scene around it).

The four full sample scenes are in ``catalog.SCENES``; this one is just an armature and its
action, built in a fraction of a second, with a known pop at frame 60 (0-based).

The motion is authored here (no third-party capture): a sinusoidal walk cycle with
forward travel, plus tracker-like jitter and one dropped-marker pop so that the bake
has something to clean. It is written as a BVH with the engine's writer and brought
in through Blender's own BVH importer, which makes a normal armature and action.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..mpcm_addon.bvh import BvhFile, BvhJoint, write_bvh

FPS = 30
FRAMES = 150
ROT = ["Zrotation", "Xrotation", "Yrotation"]

# name, parent, offset (metres, Y up, facing +Z), end-site offset or None
_BONES = [
    ("Hips", -1, (0.0, 0.95, 0.0), None),
    ("Spine", 0, (0.0, 0.12, 0.0), None),
    ("Chest", 1, (0.0, 0.22, 0.0), None),
    ("Head", 2, (0.0, 0.25, 0.0), (0.0, 0.2, 0.0)),
    ("LeftArm", 2, (0.18, 0.18, 0.0), None),
    ("LeftForeArm", 4, (0.0, -0.28, 0.0), (0.0, -0.25, 0.0)),
    ("RightArm", 2, (-0.18, 0.18, 0.0), None),
    ("RightForeArm", 6, (0.0, -0.28, 0.0), (0.0, -0.25, 0.0)),
    ("LeftUpLeg", 0, (0.1, -0.05, 0.0), None),
    ("LeftLeg", 8, (0.0, -0.43, 0.0), None),
    ("LeftFoot", 9, (0.0, -0.42, 0.0), (0.0, -0.05, 0.15)),
    ("RightUpLeg", 0, (-0.1, -0.05, 0.0), None),
    ("RightLeg", 11, (0.0, -0.43, 0.0), None),
    ("RightFoot", 12, (0.0, -0.42, 0.0), (0.0, -0.05, 0.15)),
]


def demo_bvh(seed: int = 7) -> tuple[BvhFile, np.ndarray]:
    """The demo skeleton and its motion values (degrees, metres)."""
    joints = []
    for i, (name, parent, offset, end) in enumerate(_BONES):
        channels = (["Xposition", "Yposition", "Zposition"] if i == 0 else []) + ROT
        joints.append(BvhJoint(name, parent, [f"{v:.4f}" for v in offset], channels,
                               None if end is None else [f"{v:.4f}" for v in end]))
    t = np.arange(FRAMES) / FPS
    phase = 2.0 * np.pi * t / 1.1  # one stride pair per 1.1 s
    values = np.zeros((FRAMES, 3 + 3 * len(_BONES)))

    def rot(bone: str, axis: str, degrees: np.ndarray) -> None:
        index = [b[0] for b in _BONES].index(bone)
        values[:, 3 + 3 * index + "ZXY".index(axis)] = degrees

    values[:, 0] = 0.02 * np.sin(phase)
    values[:, 1] = 0.95 + 0.02 * np.cos(2 * phase)
    values[:, 2] = 1.3 * t
    rot("Hips", "Y", 6 * np.sin(phase))
    rot("Spine", "Y", -4 * np.sin(phase))
    rot("Chest", "X", 4 + 2 * np.cos(2 * phase))
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        rot(f"{side}UpLeg", "X", -25 * sign * np.sin(phase))
        rot(f"{side}Leg", "X", 30 + 30 * np.sin(phase + sign * 1.2))
        rot(f"{side}Foot", "X", -10 * sign * np.sin(phase + 0.5))
        rot(f"{side}Arm", "X", 20 * sign * np.sin(phase))
        rot(f"{side}Arm", "Z", sign * 8.0)
        rot(f"{side}ForeArm", "X", -15 - 10 * np.cos(phase))
    rng = np.random.default_rng(seed)
    values[:, 3:] += rng.normal(0.0, 0.6, size=values[:, 3:].shape)  # tracker jitter, degrees
    values[60, 3:] += rng.normal(0.0, 12.0, size=values.shape[1] - 3)  # one dropped-marker pop
    bvh = BvhFile(joints, f"{1.0 / FPS:.6f}", values, FRAMES)
    return bvh, values


def write_demo_scene(path: Path) -> Path:
    """Write a .blend with armature 'DemoRig' carrying action 'DemoWalk'."""
    import addon_utils
    import bpy

    addon_utils.enable("io_anim_bvh", default_set=False)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bvh, values = demo_bvh()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "DemoWalk.bvh"
        write_bvh(str(src), bvh, values)
        bpy.ops.import_anim.bvh(filepath=str(src), use_fps_scale=False, update_scene_fps=True,
                                update_scene_duration=True, rotate_mode='NATIVE')
    rig = bpy.context.active_object
    rig.name = "DemoRig"
    rig.animation_data.action.name = "DemoWalk"
    path.unlink(missing_ok=True)  # a fresh file, not a .blend1 backup of the last demo
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=False)
    return path
