"""Sample scene: a four-legged rig trotting, jumping a hurdle and trotting on.

The capture's defects: jitter, one pop (the paws jump and dip into the ground), and a
jump whose hind legs dangle through the hurdle's rail. The bake keeps the paws above
the ground and folds the hind legs over the rail; a shove on the chest after landing
is taken and recovered.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import blend
from .authoring import BoneSpec, Rig, leg_ik, step_track, to_blender
from .shapes import box_mesh, cylinder_mesh

NAME = "quadruped"
TITLE = "Quadruped trot and jump over a hurdle"
FPS, FRAMES = 30, 120
SPEED = 1.4  # m/s
CYCLE, STANCE = 0.6, 0.3  # trot: s per stride, s a paw is down
HEIGHT = 0.5  # hips above the ground while trotting
TAKEOFF, FLIGHT = 1.5, 0.71  # s: when the paws leave the ground, how long they stay off
HURDLE_Z = 2.2  # forward position (BVH Z) of the hurdle's middle
HURDLE = (0.24, 0.08, 0.9)  # height, thickness and width of the hurdle's wall, metres
RAIL = 0.04  # radius of the round rail along the wall's top
ARC = 0.14  # how much the hips rise at the top of the jump
PAW_HEIGHT = 0.04  # ankle above the ground with the paw down
POP_FRAME = 30
UPPER, LOWER = 0.26, 0.26  # leg bone lengths, front and hind alike

BONES = [
    BoneSpec("Hips", None, (0.0, HEIGHT, 0.0)),
    BoneSpec("Spine", "Hips", (0.0, 0.02, 0.22)),
    BoneSpec("Chest", "Spine", (0.0, 0.0, 0.22)),
    BoneSpec("Neck", "Chest", (0.0, 0.06, 0.1)),
    BoneSpec("Head", "Neck", (0.0, 0.12, 0.08), (0.0, -0.02, 0.18)),
    BoneSpec("LeftUpperArm", "Chest", (0.09, -0.04, 0.0)),
    BoneSpec("LeftForeArm", "LeftUpperArm", (0.0, -UPPER, 0.0)),
    BoneSpec("LeftFrontFoot", "LeftForeArm", (0.0, -LOWER, 0.0), (0.0, -0.04, 0.06)),
    BoneSpec("RightUpperArm", "Chest", (-0.09, -0.04, 0.0)),
    BoneSpec("RightForeArm", "RightUpperArm", (0.0, -UPPER, 0.0)),
    BoneSpec("RightFrontFoot", "RightForeArm", (0.0, -LOWER, 0.0), (0.0, -0.04, 0.06)),
    BoneSpec("Tail", "Hips", (0.0, 0.03, -0.06), (0.0, 0.06, -0.3)),
    BoneSpec("LeftThigh", "Hips", (0.09, -0.04, 0.0)),
    BoneSpec("LeftShin", "LeftThigh", (0.0, -UPPER, 0.0)),
    BoneSpec("LeftHindFoot", "LeftShin", (0.0, -LOWER, 0.0), (0.0, -0.04, 0.06)),
    BoneSpec("RightThigh", "Hips", (-0.09, -0.04, 0.0)),
    BoneSpec("RightShin", "RightThigh", (0.0, -UPPER, 0.0)),
    BoneSpec("RightHindFoot", "RightShin", (0.0, -LOWER, 0.0), (0.0, -0.04, 0.06)),
]
# leg -> (upper bone, hip forward of the root, trot group, front leg?)
LEGS = {
    "LeftHind": ("LeftThigh", 0.0, 0, False), "RightHind": ("RightThigh", 0.0, 1, False),
    "LeftFront": ("LeftUpperArm", 0.44, 1, True), "RightFront": ("RightUpperArm", 0.44, 0, True),
}
RADII = {"Hips": 0.09, "Spine": 0.1, "Chest": 0.09, "Neck": 0.06, "Head": 0.06, "Tail": 0.025}
for _side in ("Left", "Right"):
    RADII.update({f"{_side}Thigh": 0.045, f"{_side}Shin": 0.03, f"{_side}HindFoot": 0.03,
                  f"{_side}UpperArm": 0.04, f"{_side}ForeArm": 0.03, f"{_side}FrontFoot": 0.03})
PAWS = [f"{side}{end}Foot" for side in ("Left", "Right") for end in ("Hind", "Front")]

SETTINGS = {
    "preset": 'QUADRUPED',
    "scene": {"mode": 'mpcm', "solver": 'exact', "weight": 3.0, "spring": 1.0, "damping": 0.3,
              # Planted paws hold the body while down; it returns to the capture's path after.
              "ground": 'height', "ground_height": 0.0, "footskate": True},
    "bones": {**{name: {"mpcm_radius": r} for name, r in RADII.items()},
              **{paw: {"mpcm_radius": RADII[paw], "mpcm_contact": 'always'} for paw in PAWS},
              # Over the preset's heavy trunk: the root keeps the scene weight. With the
              # preset's heavy root the hind legs clear the rail less well (deepest 0.35%
              # of body size instead of 0.15%). The light tail (1.5) is the preset's.
              "Hips": {"mpcm_radius": RADII["Hips"], "mpcm_weight": 0.0}},
    "pushes": [{"bone": "Chest", "frame": 95, "frames": 5, "force": (40.0, 0.0, 0.0)}],
}


def _plants(root_z, group: int, hip: float, landing: float) -> list[tuple[float, float, float]]:
    """A paw's planted spans: trot strides, a last plant ending at take-off, a landing plant."""
    def down(centre: float, half: float = STANCE / 2) -> tuple[float, float, float]:
        return centre - half, centre + half, float(root_z(centre)) + hip

    shift = 0.3 * group  # the two diagonal pairs are half a stride apart
    before = [down(TAKEOFF - STANCE / 2 - shift - CYCLE * k) for k in range(4, -1, -1)]
    land = landing
    after = [(land, land + STANCE, float(root_z(land + STANCE / 2)) + hip)]
    after += [down(land + STANCE / 2 + shift + CYCLE * k) for k in range(1, 4)]
    return before + after


def author(seed: int = 5):
    """The trot and jump as a :class:`~.authoring.Rig`, each paw's planted spans, and the
    frames where the paws cross the hurdle."""
    rig = Rig(BONES, FRAMES, FPS)
    t = rig.t
    start = HURDLE_Z - 0.8 - SPEED * TAKEOFF

    def root_z(time):
        return start + SPEED * np.asarray(time)

    landing = TAKEOFF + FLIGHT
    u = np.clip((t - TAKEOFF) / FLIGHT, 0.0, 1.0)
    flying = (t > TAKEOFF) & (t < landing)
    pelvis = np.stack((np.zeros_like(t),
                       HEIGHT + 0.01 * np.cos(4 * np.pi * t / CYCLE) + ARC * np.sin(np.pi * u) * flying,
                       root_z(t)), axis=1)
    rig.root_position(pelvis)
    tuck = np.sin(np.pi * u) ** 0.6 * flying  # how far the legs are drawn in during the flight
    crossings, plants_by_paw = {}, {}
    for leg, (upper, hip_z, group, front) in LEGS.items():
        plants = _plants(root_z, group, hip_z, landing)
        ahead, lift = step_track(t, plants, 0.07)
        hip = pelvis + rig.offset(upper) + (0.0, 0.0, hip_z) + ((0.0, 0.02, 0.0) if front else 0.0)
        paw = np.stack((hip[:, 0], PAW_HEIGHT + lift, ahead), axis=1)
        # Front legs fold up neatly; the hind legs only half fold: the capture's defect.
        folded = hip + ((0.0, -0.17, 0.12) if front else (0.0, -0.3, -0.12))
        fold = tuck ** 0.5 if front else tuck  # forelegs tuck early, as they go over first
        paw = paw + (folded - paw) * fold[:, None]
        top, joint = leg_ik(hip, paw, UPPER, LOWER, knee_forward=not front)
        lower = upper.replace("Thigh", "Shin").replace("UpperArm", "ForeArm")
        rig.rot(upper, "X", top)
        rig.rot(lower, "X", joint)
        paw_bone = lower.replace("Shin", "HindFoot").replace("ForeArm", "FrontFoot")
        rig.rot(paw_bone, "X", -top - joint)
        plants_by_paw[paw_bone] = plants
        crossings[leg] = int(np.argmin(np.abs(paw[:, 2] - HURDLE_Z) + 10.0 * ~flying))
    phase = 2 * np.pi * t / CYCLE
    rig.rot("Tail", "Y", 15 * np.sin(phase))
    rig.rot("Tail", "X", -20 + 25 * tuck)
    rig.rot("Neck", "X", 3 * np.sin(2 * phase) - 10 * tuck)
    rig.add_capture_defects(seed, jitter_deg=0.5, pop_frame=POP_FRAME)
    return rig, plants_by_paw, crossings


def build(path: Path) -> Path:
    """Write the ready-to-bake quadruped scene to ``path``."""
    with blend.sample_scene():
        rig, _, crossings = author()
        obj = blend.import_rig(rig, "Quadruped", "TrotJump")
        blend.add_body(obj, RADII)
        height, thickness, width = HURDLE
        a = to_blender((-width / 2, 0.0, HURDLE_Z - thickness / 2))
        b = to_blender((width / 2, height, HURDLE_Z + thickness / 2))
        blend.add_obstacle("Hurdle", *box_mesh(np.minimum(a, b), np.maximum(a, b)))
        rail = to_blender((0.0, height, HURDLE_Z))
        blend.add_obstacle("HurdleRail", *cylinder_mesh(rail, axis=0, radius=RAIL, length=width))
        y = -HURDLE_Z
        blend.add_ground(centre=(0.0, y))
        blend.add_camera((5.0, y + 1.2, 1.4), (0.0, y, 0.45), ortho_scale=2.6)
        blend.apply_settings(obj, SETTINGS)
        hind = max(crossings["LeftHind"], crossings["RightHind"])
        front = min(crossings["LeftFront"], crossings["RightFront"])
        return blend.finish(obj, path, {"title": TITLE, "key_frames": [front, hind, hind + 8]})
