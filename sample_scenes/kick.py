"""Sample scene: a standing kick into a box.

The capture's defects: jitter, one pop, a standing foot that skates a little, and a
kick that drives the foot into the box. The bake stops the foot at the box and keeps
the standing foot planted.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import biped, blend
from .authoring import keyed, to_blender
from .shapes import box_mesh

NAME = "kick"
TITLE = "Kick into a box"
FPS, FRAMES = 30, 90
BOX_FRONT = 0.5  # forward position (BVH Z) of the box face the foot hits
BOX_SIZE = (0.5, 0.7, 0.4)  # width, height, depth (metres)
POP_FRAME = 70

SETTINGS = {
    "preset": 'HUMAN',
    "scene": {"mode": 'mpcm', "solver": 'exact', "weight": 4.0, "spring": 1.0, "damping": 0.3,
              "ground": 'height', "ground_height": 0.0, "footskate": True},
    "bones": biped.contact_settings(),
    "pushes": [],
}

# Right ankle keys (time s, (x, y, z) BVH) and foot pitch keys (degrees, toe down > 0).
KICK = [(0.0, (-0.1, biped.ANKLE_HEIGHT, 0.0)), (0.6, (-0.1, biped.ANKLE_HEIGHT, 0.0)),
        (1.0, (-0.1, 0.28, -0.3)), (1.35, (-0.1, 0.36, 0.43)), (1.55, (-0.1, 0.33, 0.36)),
        (1.9, (-0.1, 0.18, 0.1)), (2.2, (-0.1, biped.ANKLE_HEIGHT, 0.05))]
PITCH = [(0.0, 0.0), (0.6, 0.0), (1.0, 20.0), (1.35, 32.0), (1.55, 30.0), (1.9, 10.0), (2.2, 0.0)]


def author(seed: int = 23):
    """The kick as a :class:`~.authoring.Rig`, and the frame where the foot is deepest in the box."""
    rig = biped.new_rig(FRAMES, FPS)
    t = rig.t
    # The pelvis leans back and dips a little as the leg swings through.
    pelvis = keyed(t, [(0.0, (0.0, 0.86, 0.0)), (0.6, (0.0, 0.86, 0.0)), (1.0, (0.02, 0.84, 0.03)),
                       (1.35, (0.02, 0.85, -0.06)), (2.2, (0.0, 0.86, 0.0))])
    rig.root_position(pelvis)
    right = keyed(t, KICK)
    biped.place_leg(rig, "Right", pelvis, right, keyed(t, PITCH))
    # The standing foot skates 2 cm forward over the take (a capture defect).
    left = np.stack((np.full_like(t, 0.1), np.full_like(t, biped.ANKLE_HEIGHT), 0.02 * t / t[-1]), axis=1)
    biped.place_leg(rig, "Left", pelvis, left, 0.0)
    swing = keyed(t, [(0.0, 0.0), (0.6, 0.0), (1.0, -35.0), (1.35, 40.0), (2.2, 0.0)])
    biped.relaxed_arms(rig, swing)
    rig.rot("Chest", "X", keyed(t, [(0.0, 3.0), (1.0, -4.0), (1.35, -10.0), (2.2, 3.0)]))
    rig.add_capture_defects(seed, pop_frame=POP_FRAME)
    deepest = int(np.argmax(rig.tip_positions("RightFoot")[:, 2]))
    return rig, deepest


def build(path: Path) -> Path:
    """Write the ready-to-bake kick scene to ``path``."""
    with blend.sample_scene():
        rig, deepest = author()
        obj = blend.import_rig(rig, "Kicker", "Kick")
        blend.add_body(obj, biped.RADII)
        width, height, depth = BOX_SIZE
        # BVH box from the face the foot meets to its back, centred on the kicking leg.
        lo = to_blender((-0.1 - width / 2, 0.0, BOX_FRONT + depth))
        hi = to_blender((-0.1 + width / 2, height, BOX_FRONT))
        blend.add_obstacle("Box", *box_mesh(np.minimum(lo, hi), np.maximum(lo, hi)))
        blend.add_ground()
        blend.add_camera((5.0, 1.5, 1.8), (0.0, -0.3, 1.0), ortho_scale=3.2)
        blend.apply_settings(obj, SETTINGS)
        return blend.finish(obj, path, {"title": TITLE, "key_frames": [deepest - 8, deepest, deepest + 10]})
