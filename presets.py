"""Body presets: scene settings and per-bone overrides that suit a human, a quadruped or a hand.

A preset sets the scene's MPCM settings and, on the armature's pose bones, which bones
are contacts (``mpcm_contact``), their weight overrides (``mpcm_weight``) and, for
fingers, capsule radii (``mpcm_radius``). Bones are recognised by name (case-insensitive,
without a ``mixamorig:``-style namespace), so BVH / CMU, Bandai Namco, Mixamo and Rigify
naming all work; control bones (IK, pole, target, MCH...) are left alone.

Applying a preset first clears the weight, contact mode and radius of every bone (typed
contact frames are kept), so applying one preset after another gives the same result
as applying the second alone.

The values start from the paper's defaults (weight 4.0, spring 1.0, damping 0.3):
* heavier bundles move more smoothly but lag more (the matchers make up the lag), so the
  bones that carry the body (root, pelvis, spine) get heavier bundles: their jitter moves
  every child bone;
* light, quick extremities (hands, fingers, tail) get lighter bundles, so fast finger and
  tail motion is not smoothed away; their errors are small on screen anyway.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import bpy

# Bones that drive a rig rather than deform it: never contacts, never weighted.
_HELPER_TOKENS = frozenset(("ik", "fk", "pole", "target", "mch", "ctrl", "ctl", "roll", "vis", "tweak", "helper"))
_FINGERS = r"thumb|index|middle|mid\d|ring|pinky|pinkie|little|finger|digit|^f_"


@dataclass(frozen=True)
class Preset:
    """One body type: scene settings and name rules for the pose bones.

    ``contacts``: regex of contact bone names; ``contact_leaves``: regex of chains whose
    last bone (no child in the same chain) is a contact, used when ``contacts`` finds none
    (or always, when ``contacts`` is empty); ``weights``: ``(regex, weight)``, first match
    wins; ``root_weight``: weight of the bones without a parent (0: no override);
    ``radii``: ``(regex, fraction of the bone's length)`` for capsule radii.
    """

    key: str
    label: str
    description: str
    settings: tuple[tuple[str, object], ...]
    contacts: str = ""
    contact_leaves: str = ""
    weights: tuple[tuple[str, float], ...] = ()
    root_weight: float = 0.0
    radii: tuple[tuple[str, float], ...] = ()


PRESETS: dict[str, Preset] = {
    "HUMAN": Preset(
        key="HUMAN",
        label="Human",
        description="A biped: feet and toes planted on an auto-detected ground, heavy torso, light hands",
        # The paper's values: they were tuned on human motion capture. Footskate is
        # cleared because sliding feet are the most visible artefact of a human bake.
        settings=(("weight", 4.0), ("spring", 1.0), ("damping", 0.3), ("velocity_weight", 1.0),
                  ("ground", 'auto'), ("footskate", True)),
        contacts=r"foot|toe|ankle|heel",
        weights=(
            (_FINGERS, 1.0),  # quick, small: a quarter of the default
            (r"hand|wrist", 2.0),
            (r"hips?$|pelvis|^root$|^cog$", 8.0),  # the body's centre: twice the default
            (r"spine|chest|torso|abdomen|lowerback|upperback|waist", 6.0),
        ),
        root_weight=8.0,
        # Capsules derived from the body size are as thick as a forearm: far too thick for a
        # finger. A finger segment is about three times as long as it is thick.
        radii=((_FINGERS, 0.3),),
    ),
    "QUADRUPED": Preset(
        key="QUADRUPED",
        label="Quadruped",
        description="Four legs: paws or hooves planted, heavy trunk, light tail and ears",
        # A little more damping than the paper: a trot swings each leg twice as often as a
        # human walk, and the extra damping keeps the quick swings from overshooting.
        settings=(("weight", 4.0), ("spring", 1.0), ("damping", 0.4), ("velocity_weight", 1.0),
                  ("ground", 'auto'), ("footskate", True)),
        contacts=r"paw|hoof|foot|feet|toe",
        # Rigs that name legs only "front"/"hind": the end of each leg chain touches the ground.
        contact_leaves=r"front|hind|fore|rear|leg",
        weights=(
            (r"tail", 1.5),
            (r"ear|jaw|tongue|eye", 1.0),
            (r"hips?$|pelvis|^root$|^cog$", 8.0),
            (r"spine|chest|torso|body|ribcage|belly|^back$", 6.0),
        ),
        root_weight=8.0,
    ),
    "HAND": Preset(
        key="HAND",
        label="Hand",
        description="A hand on its own: fingertips as contacts, no ground, light quick fingers",
        # Fingers flex in a few frames: a lighter global bundle follows a fist closing
        # without lag. Hand trackers (Leap Motion) report jittery velocities, so velocity
        # errors weigh half as much. A hand floats in the air: no ground, no footskate
        # (turn Clear Footskate on to pin the fingertips on a table).
        settings=(("weight", 2.0), ("spring", 1.0), ("damping", 0.3), ("velocity_weight", 0.5),
                  ("ground", 'off'), ("footskate", False)),
        contacts=r"tip$|tip\W|distal",
        contact_leaves=_FINGERS,
        weights=(
            (r"forearm|arm|wrist", 6.0),  # the hand's base carries every finger
            (r"hand|palm|metacarpal|carpal", 4.0),
        ),
        root_weight=6.0,
        radii=((_FINGERS, 0.3),),
    ),
}


def preset_items() -> list[tuple[str, str, str]]:
    """``(key, label, description)`` of every preset, for an ``EnumProperty``."""
    return [(p.key, p.label, p.description) for p in PRESETS.values()]


def bare_name(name: str) -> str:
    """``name`` without namespace or side markers' case: ``mixamorig:LeftFoot`` -> ``leftfoot``."""
    return re.split(r"[:|]", name)[-1].lower()


def is_helper(name: str) -> bool:
    """Whether ``name`` looks like a rig control bone (IK, pole, target, MCH-...) rather than a body part."""
    short = re.split(r"[:|]", name)[-1]
    words = re.sub(r"([a-z])([A-Z])", r"\1 \2", short)  # camelCase -> words
    tokens = {t for t in re.split(r"[^a-z0-9]+", words.lower()) if t}
    return bool(tokens & _HELPER_TOKENS)


def _matches(pattern: str, name: str) -> bool:
    return bool(pattern) and re.search(pattern, bare_name(name)) is not None


def _chain_leaves(bones, pattern: str) -> list[str]:
    """Bones matching ``pattern`` none of whose children match it: the ends of those chains."""
    return [b.name for b in bones if _matches(pattern, b.name)
            and not any(_matches(pattern, c.name) and not is_helper(c.name) for c in b.children)]


def pick_bones(preset: Preset, armature: bpy.types.Armature) -> tuple[list[str], dict[str, float], dict[str, float]]:
    """What ``preset`` sets on ``armature``'s bones: contact names, weights, radius fractions."""
    bones = [b for b in armature.bones if not is_helper(b.name)]
    if any(b.name.startswith("DEF-") for b in bones):  # Rigify: the deform bones are the body
        bones = [b for b in bones if b.name.startswith("DEF-")]
    contacts = [b.name for b in bones if _matches(preset.contacts, b.name)]
    if not contacts and preset.contact_leaves:
        contacts = _chain_leaves(bones, preset.contact_leaves)
    weights: dict[str, float] = {}
    radii: dict[str, float] = {}
    for b in bones:
        if preset.root_weight and b.parent is None:
            weights[b.name] = preset.root_weight
        else:
            weight = next((w for pattern, w in preset.weights if _matches(pattern, b.name)), 0.0)
            if weight:
                weights[b.name] = weight
        fraction = next((f for pattern, f in preset.radii if _matches(pattern, b.name)), 0.0)
        if fraction:
            radii[b.name] = fraction
    return contacts, weights, radii


def apply_preset(scene: bpy.types.Scene, obj: bpy.types.Object | None, key: str) -> dict:
    """Apply preset ``key`` to ``scene``'s MPCM settings and (if given) armature ``obj``'s bones.

    Returns what was set: ``{"preset", "label", "settings", "contacts", "weights", "radii"}``
    (bone names to values; radii in world units). Raises ``KeyError`` for an unknown key.
    """
    preset = PRESETS[key]
    settings = scene.mpcm
    for name, value in preset.settings:
        setattr(settings, name, value)
    contacts: list[str] = []
    weights: dict[str, float] = {}
    radii: dict[str, float] = {}
    if obj is not None and obj.type == 'ARMATURE' and obj.pose is not None:
        contacts, weights, fractions = pick_bones(preset, obj.data)
        scale = obj.matrix_world.to_3x3().median_scale  # radii are in world units
        for pb in obj.pose.bones:
            pb.mpcm_weight = weights.get(pb.name, 0.0)
            pb.mpcm_contact = 'always' if pb.name in contacts else 'auto'
            radius = fractions.get(pb.name, 0.0) * pb.bone.length * scale
            pb.mpcm_radius = radius
            if radius > 0.0:
                radii[pb.name] = radius
    return {"preset": key, "label": preset.label, "settings": dict(preset.settings),
            "contacts": contacts, "weights": weights, "radii": radii}


def describe(applied: dict, shown: int = 4) -> str:
    """One line about an applied preset, e.g. "Human preset: 2 contact bones (LeftFoot, RightFoot), 3 weight overrides"."""
    contacts = applied["contacts"]
    names = ", ".join(contacts[:shown]) + (f", +{len(contacts) - shown} more" if len(contacts) > shown else "")
    what = (f"{len(contacts)} contact bone{'s' if len(contacts) != 1 else ''} ({names})" if contacts
            else "no contact bones found by name (contacts are detected)")
    weights = len(applied["weights"])
    line = f"{applied['label']} preset: {what}, {weights} weight override{'s' if weights != 1 else ''}"
    if applied["radii"]:
        line += f", {len(applied['radii'])} capsule radii"
    return line
