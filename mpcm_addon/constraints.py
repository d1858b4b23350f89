"""Settings of the environmental constraints (paper IV-D): ground, footskate, pushes.

Units: every length, height, position and force is in the skeleton's own space — for a
BVH its file units and axes (Y up), for Blender the armature's space (Blender units,
Z up). A push force is in (bundle weight) x (length unit) / s^2: it is spread over the
pushed bone's chain by a weighted Jacobian transpose and divided by the bundle weights,
so a push of ``weight * body_size * 10`` accelerates a light chain by about ten body
sizes per second squared.
"""

from __future__ import annotations

from dataclasses import dataclass, field

GROUND_MODES = ("auto", "height", "off")


@dataclass
class Push:
    """A user push: ``force`` (world space) on ``bone`` from output ``frame`` for ``frames`` frames."""

    bone: str
    frame: int  # 0-based output frame where the push starts
    force: tuple[float, float, float]
    frames: int = 6


@dataclass
class ConstraintSettings:
    ground: str = "off"  # "auto": the capture's own floor (none without contacts); "height": ground_height; "off"
    ground_height: float = 0.0
    footskate: bool = False  # clear foot sliding while planted
    contacts: list[str] | None = None  # contact bones; None: detected from bone names and motion
    excluded_contacts: list[str] = field(default_factory=list)  # never contacts, even when detected
    # Per contact bone, forced planted frame ranges (0-based source frames, inclusive).
    contact_ranges: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    pushes: list[Push] = field(default_factory=list)
    # Per-bone collision radii (skeleton units): a bone given one is a capsule against
    # obstacles, balls of that radius along its length; the others collide at their joints.
    capsule_radii: dict[str, float] = field(default_factory=dict)
    # Per-bone multipliers of the Jacobian-transpose weights (1 = default falloff).
    jacobian_weights: dict[str, float] = field(default_factory=dict)
    recovery_threshold: float = 0.02  # body sizes: a pushed chain has recovered below this

    @property
    def active(self) -> bool:
        return self.ground != "off" or self.footskate or bool(self.pushes)
