"""Body presets: settings and per-bone rules that suit a human, a quadruped or a hand.

The rules are bone-name patterns (case-insensitive, without a ``mixamorig:``-style
namespace), so BVH / CMU, Bandai Namco, Mixamo and Rigify naming all work; control bones
(IK, pole, target, MCH...) are left alone. The sidebar's preset buttons (the add-on's
``presets.py``) and the command line's ``--preset`` both pick bones through
:func:`pick_bones`, so a preset means the same in either.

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

import numpy as np

from .skeleton import Skeleton

# Bones that drive a rig rather than deform it: never contacts, never weighted.
_HELPER_TOKENS = frozenset(("ik", "fk", "pole", "target", "mch", "ctrl", "ctl", "roll", "vis", "tweak", "helper"))
FINGERS = r"thumb|index|middle|mid\d|ring|pinky|pinkie|little|finger|digit|^f_"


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
        # The paper's values: they were tuned on human motion capture. Footskate stays
        # opt-in: holding planted feet moves the root after them, which takes the body
        # off the capture (up to 7% of body size RMS on the Bandai Namco clips).
        settings=(("weight", 4.0), ("spring", 1.0), ("damping", 0.3), ("velocity_weight", 1.0),
                  ("ground", 'auto'), ("footskate", False)),
        contacts=r"foot|toe|ankle|heel",
        weights=(
            (FINGERS, 1.0),  # quick, small: a quarter of the default
            (r"hand|wrist", 2.0),
            (r"hips?$|pelvis|^root$|^cog$", 8.0),  # the body's centre: twice the default
            (r"spine|chest|torso|abdomen|lowerback|upperback|waist", 6.0),
        ),
        root_weight=8.0,
        # Capsules derived from the body size are as thick as a forearm: far too thick for a
        # finger. A finger segment is about three times as long as it is thick.
        radii=((FINGERS, 0.3),),
    ),
    "QUADRUPED": Preset(
        key="QUADRUPED",
        label="Quadruped",
        description="Four legs: paws or hooves planted, heavy trunk, light tail and ears",
        # A little more damping than the paper: a trot swings each leg twice as often as a
        # human walk, and the extra damping keeps the quick swings from overshooting.
        settings=(("weight", 4.0), ("spring", 1.0), ("damping", 0.4), ("velocity_weight", 1.0),
                  ("ground", 'auto'), ("footskate", False)),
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
        contact_leaves=FINGERS,
        weights=(
            (r"forearm|arm|wrist", 6.0),  # the hand's base carries every finger
            (r"hand|palm|metacarpal|carpal", 4.0),
        ),
        root_weight=6.0,
        radii=((FINGERS, 0.3),),
    ),
}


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


KIND_PRESETS = {"human": "HUMAN", "quadruped": "QUADRUPED", "hand": "HAND"}  # body.skeleton_kind -> preset key


def _chain_leaves(bones: list[int], names: list[str], children: list[list[int]], pattern: str) -> list[str]:
    """Bones matching ``pattern`` none of whose children match it: the ends of those chains."""
    return [names[b] for b in bones if _matches(pattern, names[b])
            and not any(_matches(pattern, names[c]) and not is_helper(names[c]) for c in children[b])]


def pick_bones(preset: Preset, names: list[str], parents: list[int]) -> tuple[list[str], dict[str, float], dict[str, float]]:
    """What ``preset`` sets on a skeleton's bones (``names``, ``parents``: -1 for a root):
    contact names, weights, and capsule radii as fractions of each bone's length."""
    children: list[list[int]] = [[] for _ in names]
    for b, p in enumerate(parents):
        if p >= 0:
            children[p].append(b)
    bones = [b for b, n in enumerate(names) if not is_helper(n)]
    if any(names[b].startswith("DEF-") for b in bones):  # Rigify: the deform bones are the body
        bones = [b for b in bones if names[b].startswith("DEF-")]
    contacts = [names[b] for b in bones if _matches(preset.contacts, names[b])]
    if not contacts and preset.contact_leaves:
        contacts = _chain_leaves(bones, names, children, preset.contact_leaves)
    weights: dict[str, float] = {}
    radii: dict[str, float] = {}
    for b in bones:
        name = names[b]
        if preset.root_weight and parents[b] < 0:
            weights[name] = preset.root_weight
        else:
            weight = next((w for pattern, w in preset.weights if _matches(pattern, name)), 0.0)
            if weight:
                weights[name] = weight
        fraction = next((f for pattern, f in preset.radii if _matches(pattern, name)), 0.0)
        if fraction:
            radii[name] = fraction
    return contacts, weights, radii


def bone_lengths(skeleton: Skeleton) -> np.ndarray:
    """``(B,)`` rest length of every bone: to its end point, else to its first child (0 for neither)."""
    lengths = np.linalg.norm(np.nan_to_num(skeleton.tips), axis=1)
    for b in range(skeleton.bone_count):  # setup only
        kids = np.flatnonzero(skeleton.parents == b)
        if not skeleton.has_tip[b] and len(kids):
            lengths[b] = float(np.linalg.norm(skeleton.rest_offset[kids[0]]))
    return lengths


def preset_settings(key: str, skeleton: Skeleton, helpers: list[int] = ()) -> dict:
    """What preset ``key`` sets for ``skeleton``, as the fields of the bake settings:
    ``settings`` (the scene values: weight, spring, damping, velocity_weight, ground,
    footskate), ``bone_weights``, ``contacts`` (exactly these; bones in ``helpers`` left
    out) and ``capsule_radii`` (in the skeleton's units). As the sidebar's preset button
    sets it, with every contact bone set to 'Always'."""
    preset = PRESETS[key]
    contacts, weights, fractions = pick_bones(preset, skeleton.names, [int(p) for p in skeleton.parents])
    skip = {skeleton.names[b] for b in helpers}
    lengths = bone_lengths(skeleton)
    radii = {name: fraction * float(lengths[skeleton.index(name)]) for name, fraction in fractions.items()}
    return {"settings": dict(preset.settings), "bone_weights": weights,
            "contacts": [c for c in contacts if c not in skip],
            "capsule_radii": {n: r for n, r in radii.items() if r > 0.0}}
