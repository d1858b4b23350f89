"""Sample scene: a human walk stepping over a log, with a shove on the chest afterwards.

The capture's defects: jitter, one pop, feet that skate a little while planted, and a
step-over that is too low, so both feet clip the log. The bake keeps the feet planted,
lifts them out of the log and takes the shove.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import biped, blend
from .authoring import frame_ranges, step_track, to_blender
from .shapes import cylinder_mesh

NAME = "human_walk"
TITLE = "Human walk stepping over a log"
FPS, FRAMES = 30, 150
SPEED = 1.0  # m/s
CYCLE = 1.1  # s, two steps
STANCE = 0.68  # s a foot is planted per step
STEP = SPEED * CYCLE / 2.0
LOG_RADIUS = 0.1
LOG_Z = 1.9  # forward position (BVH Z) of the log's axis
LIFT, CROSSING_LIFT = 0.06, 0.16  # ankle arc heights: a normal step, and the too-low step-over
POP_FRAME = 100

# The scene's MPCM settings in one place (a preset call can replace this dict).
SETTINGS = {
    "preset": 'HUMAN',
    "scene": {"mode": 'mpcm', "solver": 'exact', "weight": 4.0, "spring": 1.0, "damping": 0.3,
              "ground": 'height', "ground_height": 0.0, "footskate": True},
    "bones": biped.contact_settings(),
    # A shove on the chest from the front after the log (scene frames; world axes: the
    # walker walks along -Y, so +Y pushes it back).
    "pushes": [{"bone": "Chest", "frame": 68, "frames": 6, "force": (0.0, 70.0, 0.0)}],
}


def _footfalls() -> dict[str, list[float]]:
    """Forward positions of each foot's plants: even steps, longer ones around the log."""
    left = [LOG_Z - 0.34 - 2 * STEP * k for k in range(3, 0, -1)] + [LOG_Z - 0.34]
    right = [LOG_Z - 0.34 - STEP - 2 * STEP * k for k in range(2, -1, -1)] + [LOG_Z + 0.3]
    left += [LOG_Z + 0.3 + STEP + 2 * STEP * k for k in range(3)]
    right += [LOG_Z + 0.3 + 2 * STEP * (k + 1) for k in range(3)]
    return {"Left": left, "Right": right}


def author(seed: int = 11):
    """The walk as a :class:`~.authoring.Rig`, each foot's planted spans ``{side: [(start, end, z)]}``,
    and the frame where each foot is deepest in the log."""
    rig = biped.new_rig(FRAMES, FPS)
    t = rig.t
    start = LOG_Z - 1.6  # pelvis forward position at t = 0
    pelvis = np.stack((0.02 * np.sin(2 * np.pi * t / CYCLE),
                       0.86 + 0.015 * np.cos(4 * np.pi * t / CYCLE),
                       start + SPEED * t), axis=1)
    rig.root_position(pelvis)
    plants_by_side, deepest = {}, {}
    for side, sign in biped.SIDES:
        falls = _footfalls()[side]
        # A foot is planted while the pelvis passes over it.
        plants = [((z - start) / SPEED - STANCE / 2, (z - start) / SPEED + STANCE / 2, z) for z in falls]
        over = next(k for k, z in enumerate(falls) if z > LOG_Z) - 1  # the swing after plant k crosses
        ahead, lift = step_track(t, plants, LIFT, {over: CROSSING_LIFT}, slide=0.04)
        ankle = np.stack((np.full_like(t, 0.1 * sign), biped.ANKLE_HEIGHT + lift, ahead), axis=1)
        pitch = -25.0 * lift / CROSSING_LIFT  # toe up while swinging
        biped.place_leg(rig, side, pelvis, ankle, pitch)
        plants_by_side[side] = plants
    phase = 2 * np.pi * t / CYCLE
    rig.rot("Spine", "Y", -5 * np.sin(phase))
    rig.rot("Chest", "X", 5 + 2 * np.cos(2 * phase))
    biped.relaxed_arms(rig, 20 * np.sin(phase))
    rig.add_capture_defects(seed, pop_frame=POP_FRAME)
    for side, _ in biped.SIDES:
        deepest[side] = int(np.argmax(_log_depth(rig, side)))
    return rig, plants_by_side, deepest


def _log_depth(rig, side: str) -> np.ndarray:
    """How deep ``side``'s foot capsule is in the log, per frame (metres; < 0: clear of it)."""
    ankle = rig.joint_positions()[:, rig.names.index(f"{side}Foot")]
    toe = rig.tip_positions(f"{side}Foot")
    u = np.linspace(0.0, 1.0, 11)[None, :, None]
    points = ankle[:, None] + (toe - ankle)[:, None] * u  # along the foot's axis
    distance = np.hypot(points[..., 1] - LOG_RADIUS, points[..., 2] - LOG_Z).min(axis=1)
    return LOG_RADIUS + biped.RADII[f"{side}Foot"] - distance


def settings(plants_by_side: dict) -> dict:
    """``SETTINGS`` with each foot's planted frames, which the authoring knows."""
    out = {**SETTINGS, "bones": {k: dict(v) for k, v in SETTINGS["bones"].items()}}
    t = np.arange(FRAMES) / FPS
    for side, plants in plants_by_side.items():
        out["bones"][f"{side}Foot"]["mpcm_contact_frames"] = frame_ranges(t, plants, blend.FIRST_FRAME)
    return out


def build(path: Path) -> Path:
    """Write the ready-to-bake walk scene to ``path``."""
    with blend.sample_scene():
        rig, plants, deepest = author()
        obj = blend.import_rig(rig, "Walker", "Walk")
        blend.add_body(obj, biped.RADII)
        centre = to_blender((0.0, LOG_RADIUS, LOG_Z))
        blend.add_obstacle("Log", *cylinder_mesh(centre, axis=0, radius=LOG_RADIUS, length=1.2))
        blend.add_ground(centre=(0.0, float(centre[1])))
        blend.add_camera((5.0, float(centre[1]) + 1.0, 1.7), (0.0, float(centre[1]), 1.0), ortho_scale=3.3)
        blend.apply_settings(obj, settings(plants))
        shove = SETTINGS["pushes"][0]["frame"] - blend.FIRST_FRAME + 8
        return blend.finish(obj, path, {"title": TITLE, "key_frames": sorted(deepest.values()) + [shove]})
