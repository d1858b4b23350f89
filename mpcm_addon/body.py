"""Which bones of a capture are the body, and which kind of body it is.

Exporters add bones that are not body parts: Bandai Namco's ``joint_Root`` sits on the
floor at the origin while the body's translation is on the hips; 3ds Max's
``Bip01_Footsteps`` hangs off the root at floor level. Taken for body parts they put a
point "below the ground" on every frame, so they are found from the data:

* a **detached** bone: none of its links to its children is rigid (each child's
  distance from it changes over the take) and it has no end point of its own, so it
  is no body segment (``joint_Root``, whose child, the hips, carries the translation);
* a **floor marker**: a leaf hanging directly off the root (no joint between them)
  that stays at the level of the body's lowest points, where no limb without a joint
  could reach (``Bip01_Footsteps``).

The kind (human, quadruped, hand) decides the preset a command-line bake applies. It
is read from the bone names and checked against the motion: a hand has finger chains
and no legs; a quadruped carries its spine level (hips to head mostly horizontal over
the take) or has a tail; anything else with legs is a human.
"""

from __future__ import annotations

import re

import numpy as np

from .presets import FINGERS, bare_name
from .skeleton import Skeleton
from .soa import norm_last

RIGID_TOLERANCE = 0.01  # body sizes: a link whose length varies less than this is rigid
FLOOR_MARKER_HEIGHT = 0.1  # body sizes above the lowest body point: still "at floor level"
LEVEL_SPINE_DEGREES = 55.0  # hips-to-head further from vertical than this: a level spine

_FINGER = re.compile(FINGERS)  # the presets' finger names (matched on lower-case bare names)
_LEG = re.compile(r"thigh|upleg|up_leg|upperleg|leg|knee|shin|calf|foot|toe|ankle|hip(?!s)", re.IGNORECASE)
_TAIL = re.compile(r"tail", re.IGNORECASE)
_HEAD = re.compile(r"head(?!nub|_?end)|skull", re.IGNORECASE)
_PELVIS = re.compile(r"hips?$|pelvis", re.IGNORECASE)


def helper_bones(skeleton: Skeleton, heads: np.ndarray) -> list[int]:
    """Bones that are not body parts, from the capture's bone heads ``(F, B, 3)``.

    Every parent-child link is measured at once (one gather of the heads), so a setup
    pays a few array operations, not a Python loop over the bones.
    """
    parents, size, count = skeleton.parents, skeleton.size(), skeleton.bone_count
    pos = heads
    has_tip = skeleton.has_tip & (np.linalg.norm(np.nan_to_num(skeleton.tips), axis=1) > 1e-9)
    linked = np.flatnonzero(parents >= 0)  # every bone that has a parent: one link each
    # Detached: a bone with children and no end point whose every link to a child stretches.
    candidate = (skeleton.children > 0) & ~has_tip
    links = linked[candidate[parents[linked]]]
    lengths = norm_last(pos[:, links] - pos[:, parents[links]])  # (F, K)
    rigid = np.ptp(lengths, axis=0) <= RIGID_TOLERANCE * size
    helper = candidate & (np.bincount(parents[links], weights=rigid, minlength=count) == 0)
    body = np.flatnonzero(~helper)
    if len(body) and len(pos):
        lowest = pos[:, body, skeleton.up_axis].min(axis=1)
        # A floor marker: a leaf off the root, beside a sibling that has children, at floor level.
        parent = np.where(parents >= 0, parents, 0)
        limbs = np.bincount(parents[linked], weights=skeleton.children[linked] > 0, minlength=count)
        leaf = (parents >= 0) & (parents[parent] < 0) & (skeleton.children == 0) & ~helper & (limbs[parent] > 0)
        markers = np.flatnonzero(leaf)
        if len(markers):
            height = np.median(pos[:, markers, skeleton.up_axis] - lowest[:, None], axis=0)
            helper[markers[height < FLOOR_MARKER_HEIGHT * size]] = True
    return [int(b) for b in np.flatnonzero(helper)]


def skeleton_kind(skeleton: Skeleton, heads: np.ndarray, helpers: list[int] = ()) -> str:
    """``"human"``, ``"quadruped"``, ``"hand"`` or ``"other"`` for the capture's bone heads ``(F, B, 3)``."""
    body = [b for b in range(skeleton.bone_count) if b not in set(helpers)]
    names = [skeleton.names[b] for b in body]
    bare = [bare_name(n) for n in names]
    fingers = sum(bool(_FINGER.search(n)) for n in bare)
    legs = sum(bool(_LEG.search(n)) for n in bare)
    if fingers >= 8 and legs == 0:
        return "hand"
    if legs == 0:
        return "other"
    if any(_TAIL.search(n) for n in bare):
        return "quadruped"
    head = next((b for b, n in zip(body, bare) if _HEAD.search(n)), None)
    pelvis = next((b for b, n in zip(body, bare) if _PELVIS.search(n)), body[0] if body else None)
    if head is None or pelvis is None or head == pelvis or not len(heads):
        return "human"
    spine = heads[:, head] - heads[:, pelvis]
    up = np.abs(spine[:, skeleton.up_axis]) / np.maximum(np.linalg.norm(spine, axis=1), 1e-12)
    angle = np.degrees(np.arccos(np.clip(np.median(up), 0.0, 1.0)))
    return "quadruped" if angle > LEVEL_SPINE_DEGREES else "human"
