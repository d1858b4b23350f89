"""The sample scenes' human: a 14-bone biped (metres, BVH axes) and its leg and arm helpers."""

from __future__ import annotations

import numpy as np

from .authoring import BoneSpec, Rig, leg_ik

THIGH, SHIN = 0.43, 0.42
ANKLE_HEIGHT = 0.05  # ankle above the ground with the foot flat (the toe end touches it)
TOE = np.array([0.0, -0.05, 0.15])  # foot end site from the ankle

BONES = [
    BoneSpec("Hips", None, (0.0, 0.9, 0.0)),
    BoneSpec("Spine", "Hips", (0.0, 0.12, 0.0)),
    BoneSpec("Chest", "Spine", (0.0, 0.22, 0.0)),
    BoneSpec("Head", "Chest", (0.0, 0.25, 0.0), (0.0, 0.2, 0.0)),
    BoneSpec("LeftArm", "Chest", (0.18, 0.18, 0.0)),
    BoneSpec("LeftForeArm", "LeftArm", (0.0, -0.28, 0.0), (0.0, -0.25, 0.0)),
    BoneSpec("RightArm", "Chest", (-0.18, 0.18, 0.0)),
    BoneSpec("RightForeArm", "RightArm", (0.0, -0.28, 0.0), (0.0, -0.25, 0.0)),
    BoneSpec("LeftUpLeg", "Hips", (0.1, -0.05, 0.0)),
    BoneSpec("LeftLeg", "LeftUpLeg", (0.0, -THIGH, 0.0)),
    BoneSpec("LeftFoot", "LeftLeg", (0.0, -SHIN, 0.0), tuple(TOE)),
    BoneSpec("RightUpLeg", "Hips", (-0.1, -0.05, 0.0)),
    BoneSpec("RightLeg", "RightUpLeg", (0.0, -THIGH, 0.0)),
    BoneSpec("RightFoot", "RightLeg", (0.0, -SHIN, 0.0), tuple(TOE)),
]

# Capsule radii (metres) of the bones that own body pieces; the same radii are the
# bake's collision capsules (PoseBone.mpcm_radius), so what is seen is what collides.
RADII = {
    "Hips": 0.08, "Spine": 0.09, "Chest": 0.085, "Head": 0.1,
    "LeftArm": 0.04, "LeftForeArm": 0.035, "RightArm": 0.04, "RightForeArm": 0.035,
    "LeftUpLeg": 0.06, "LeftLeg": 0.045, "LeftFoot": 0.04,
    "RightUpLeg": 0.06, "RightLeg": 0.045, "RightFoot": 0.04,
}
SIDES = (("Left", 1.0), ("Right", -1.0))


def new_rig(frames: int, fps: int) -> Rig:
    return Rig(BONES, frames, fps)


def place_leg(rig: Rig, side: str, pelvis: np.ndarray, ankle: np.ndarray, foot_pitch) -> None:
    """Thigh, knee and foot angles that put ``side``'s ankle at ``ankle`` ``(frames, 3)``.

    ``pelvis`` is the root's position (the root does not rotate in these scenes);
    ``foot_pitch`` the foot's world X rotation in degrees (0: flat, positive: toe down).
    """
    hip = pelvis + rig.offset(f"{side}UpLeg")
    thigh, knee = leg_ik(hip, ankle, THIGH, SHIN)
    rig.rot(f"{side}UpLeg", "X", thigh)
    rig.rot(f"{side}Leg", "X", knee)
    rig.rot(f"{side}Foot", "X", np.asarray(foot_pitch) - thigh - knee)


def relaxed_arms(rig: Rig, swing) -> None:
    """Arms hanging a little out from the body, swinging forward and back by ``swing`` degrees."""
    for side, sign in SIDES:
        rig.rot(f"{side}Arm", "X", -sign * np.asarray(swing))
        rig.rot(f"{side}Arm", "Z", sign * 8.0)
        rig.rot(f"{side}ForeArm", "X", -15.0 - 0.3 * np.abs(swing))


def contact_settings(radius_scale: float = 1.0) -> dict:
    """Per-bone settings: feet are the contacts, every body piece's radius is its capsule's, a heavy head."""
    bones = {name: {"mpcm_radius": r * radius_scale} for name, r in RADII.items()}
    bones["Head"]["mpcm_weight"] = 6.0  # a heavier head bundle: a steadier head through pops
    for side, _ in SIDES:
        bones[f"{side}Foot"]["mpcm_contact"] = 'always'
    return bones
