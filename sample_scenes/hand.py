"""Sample scene: a hand comes down on a ball and grasps it.

The capture's defects: jitter, one pop, and fingers that close too far, through the
ball. The bake stops the fingers at the ball's surface.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import blend
from .authoring import BoneSpec, Rig, keyed, to_blender
from .shapes import icosphere

NAME = "hand"
TITLE = "Hand grasping a ball"
FPS, FRAMES = 30, 60
BALL_RADIUS = 0.045
BALL_CENTRE = (0.0, BALL_RADIUS, 0.1)  # BVH axes: resting on the table (y = 0)
CURL = 58.0  # degrees per finger joint at the end of the grasp: too far, into the ball
POP_FRAME = 22

FINGERS = {  # name -> (base x, lengths of the three phalanges)
    "Index": (0.03, (0.045, 0.028, 0.022)),
    "Middle": (0.01, (0.05, 0.031, 0.024)),
    "Ring": (-0.01, (0.046, 0.029, 0.022)),
    "Pinky": (-0.03, (0.036, 0.022, 0.019)),
}


def _bones() -> list[BoneSpec]:
    bones = [BoneSpec("Hand", None, (0.0, 0.25, 0.0))]
    for name, (x, (a, b, c)) in FINGERS.items():
        bones += [BoneSpec(f"{name}1", "Hand", (x, 0.0, 0.09)),
                  BoneSpec(f"{name}2", f"{name}1", (0.0, 0.0, a)),
                  BoneSpec(f"{name}3", f"{name}2", (0.0, 0.0, b), (0.0, 0.0, c))]
    bones += [BoneSpec("Thumb1", "Hand", (0.045, -0.01, 0.02)),
              BoneSpec("Thumb2", "Thumb1", (0.0, 0.0, 0.04)),
              BoneSpec("Thumb3", "Thumb2", (0.0, 0.0, 0.03), (0.0, 0.0, 0.025))]
    return bones


BONES = _bones()
RADII = {"Hand": 0.014, **{b.name: 0.009 for b in BONES[1:]}}
RADII.update({"Thumb1": 0.011, "Thumb2": 0.01})

SETTINGS = {
    "preset": 'HAND',
    "scene": {"mode": 'mpcm', "solver": 'exact', "weight": 2.0, "spring": 1.0, "damping": 0.3,
              "ground": 'off', "footskate": False},
    "bones": {name: {"mpcm_radius": r, "mpcm_contact": 'never'} for name, r in RADII.items()},
    "pushes": [],  # nothing to shove: the hand's task is the contact itself
}


def author(seed: int = 3):
    """The grasp as a :class:`~.authoring.Rig`, and the frame the fingers close furthest."""
    rig = Rig(BONES, FRAMES, FPS)
    t = rig.t
    rig.root_position(keyed(t, [(0.0, (0.0, 0.26, -0.03)), (0.7, (0.0, 0.115, -0.01)),
                                (1.5, (0.0, 0.115, -0.01)), (2.0, (0.0, 0.14, -0.01))]))
    closing = keyed(t, [(0.0, 0.05), (0.55, 0.1), (1.2, 1.0), (2.0, 1.0)])
    for k, name in enumerate(FINGERS):
        for joint in (1, 2, 3):
            rig.rot(f"{name}{joint}", "X", CURL * closing * (1.0 + 0.05 * k) * (0.8 if joint == 1 else 1.0))
        rig.rot(f"{name}1", "Y", 4.0 * (k - 1.5) * (1.0 - closing))  # fingers spread, then close
    # The thumb turns in across the palm, then curls under the ball.
    rig.rot("Thumb1", "Y", -35.0 - 25.0 * closing)
    rig.rot("Thumb1", "X", 20.0 + 25.0 * closing)
    rig.rot("Thumb2", "X", CURL * 0.8 * closing)
    rig.rot("Thumb3", "X", CURL * 0.8 * closing)
    rig.rot("Hand", "X", keyed(t, [(0.0, -10.0), (0.7, 5.0), (2.0, 5.0)]))
    rig.add_capture_defects(seed, jitter_deg=0.8, pop_frame=POP_FRAME, pop_deg=10.0, root_jitter=0.001)
    return rig, int(np.argmax(closing > 0.999))


def build(path: Path) -> Path:
    """Write the ready-to-bake grasp scene to ``path``."""
    with blend.sample_scene():
        rig, closed = author()
        obj = blend.import_rig(rig, "Hand", "Grasp")
        blend.add_body(obj, RADII)
        verts, faces = icosphere(3, BALL_RADIUS)
        centre = to_blender(BALL_CENTRE)
        blend.add_obstacle("Ball", verts + centre, faces)
        blend.add_ground(size=1.0, centre=(0.0, float(centre[1])))
        blend.add_camera((0.8, float(centre[1]) + 0.35, 0.35), (0.0, float(centre[1]), 0.07), ortho_scale=0.36)
        blend.apply_settings(obj, SETTINGS)
        return blend.finish(obj, path, {"title": TITLE, "key_frames": [closed - 12, closed, closed + 12]})
