"""Body presets in Blender: the engine's presets (``mpcm_addon.presets``) applied to a
scene's MPCM settings and an armature's pose bones.

A preset sets the scene's MPCM settings and, on the armature's pose bones, which bones
are contacts (``mpcm_contact``), their weight overrides (``mpcm_weight``) and, for
fingers, capsule radii (``mpcm_radius``). Applying a preset first clears the weight,
contact mode and radius of every bone (typed contact frames are kept), so applying one
preset after another gives the same result as applying the second alone.
"""

from __future__ import annotations

import bpy

_ITEMS: list[tuple[str, str, str]] = []  # kept alive: Blender holds on to the enum strings


def preset_items(_self=None, _context=None) -> list[tuple[str, str, str]]:
    """``(key, label, description)`` of every preset: an ``EnumProperty`` items callback,
    so registering the add-on does not load the engine (numpy, SciPy) to list them."""
    if not _ITEMS:
        from .mpcm_addon.presets import PRESETS

        _ITEMS.extend((p.key, p.label, p.description) for p in PRESETS.values())
    return _ITEMS


def apply_preset(scene: bpy.types.Scene, obj: bpy.types.Object | None, key: str) -> dict:
    """Apply preset ``key`` to ``scene``'s MPCM settings and (if given) armature ``obj``'s bones.

    Returns what was set: ``{"preset", "label", "settings", "contacts", "weights", "radii"}``
    (bone names to values; radii in world units). Raises ``KeyError`` for an unknown key.
    """
    from .mpcm_addon.presets import PRESETS, pick_bones

    preset = PRESETS[key]
    settings = scene.mpcm
    for name, value in preset.settings:
        setattr(settings, name, value)
    contacts: list[str] = []
    weights: dict[str, float] = {}
    radii: dict[str, float] = {}
    if obj is not None and obj.type == 'ARMATURE' and obj.pose is not None:
        bones = list(obj.data.bones)
        index = {b.name: i for i, b in enumerate(bones)}
        parents = [index[b.parent.name] if b.parent else -1 for b in bones]
        contacts, weights, fractions = pick_bones(preset, [b.name for b in bones], parents)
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
