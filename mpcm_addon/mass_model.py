"""The body's mass model for the physics check: one capsule along every bone segment.

Documented model (``physics.py`` uses it, the MuJoCo test rebuilds it as explicit
``inertial`` elements):

* **Segments.** A bone carries one segment to each child's head (the child's rest
  offset plus its location on the template frame) and one to its own end point (a BVH
  ``End Site``) if it has one. Bones that are no body parts (``body.helper_bones``) carry
  none and end none: Bandai Namco's floor-level ``joint_Root`` and 3ds Max's
  ``Bip01_Footsteps`` weigh nothing. Segments shorter than ``MIN_SEGMENT`` body sizes
  (coincident joints) are left out.
* **Capsules.** Every segment is a solid capsule of one radius, ``RADIUS`` body sizes,
  and uniform density, so a segment's mass is its capsule's volume; the masses are
  scaled so the whole body weighs 1.
* **Scale.** The body's size (``Skeleton.size``, its height for a standing rig) is taken
  as ``BODY_HEIGHT_M`` metres, whatever the file's units (cm for Bandai Namco), so
  gravity and accelerations compare as they do on a person of that height.

A bone's rigid body is the sum of its segments: mass, centre of mass and inertia about
that centre, all in the bone's own frame. Earlier measurement found the residual force
stable (within 17%) across capsule radii and mass distributions, so a uniform radius is
enough for a deterministic check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton import Skeleton

BODY_HEIGHT_M = 1.7  # metres a body size stands for
RADIUS = 0.04  # capsule radius, body sizes
MIN_SEGMENT = 0.005  # body sizes: shorter segments join two coincident joints


@dataclass
class MassModel:
    mass: np.ndarray  # (B,) share of the body's mass (sums to 1)
    com: np.ndarray  # (B, 3) centre of mass in the bone's frame, file units
    inertia: np.ndarray  # (B, 3, 3) about the centre of mass, bone frame, (body mass) x m^2
    segments: list[tuple[int, np.ndarray]]  # (bone, end point in the bone's frame, file units)
    scale: float  # metres per file unit
    radius: float  # capsule radius, file units

    @property
    def massive(self) -> np.ndarray:
        """Bones that carry mass."""
        return np.flatnonzero(self.mass > 0.0)


def _capsule(length: float, radius: float) -> tuple[float, float, float]:
    """Volume, axial and transverse inertia (per unit density, about the centre) of a capsule
    whose cylinder is ``length`` long (hemispherical caps of ``radius`` at both ends)."""
    cyl = np.pi * radius * radius * length
    caps = 4.0 / 3.0 * np.pi * radius ** 3  # both hemispheres
    axial = cyl * radius * radius / 2.0 + caps * 2.0 * radius * radius / 5.0
    transverse = cyl * (length * length / 12.0 + radius * radius / 4.0) + \
        caps * (2.0 * radius * radius / 5.0 + length * length / 4.0 + 3.0 * length * radius / 8.0)
    return cyl + caps, axial, transverse


def build(skeleton: Skeleton, helpers: list[int], template_locs: np.ndarray) -> MassModel:
    """The mass model of ``skeleton``; ``helpers``: bones that are no body parts;
    ``template_locs``: ``(B, 3)`` bone locations of one frame (what places a child's head)."""
    size = skeleton.size()
    scale = BODY_HEIGHT_M / size
    helper = np.zeros(skeleton.bone_count, dtype=bool)
    helper[list(helpers)] = True
    segments: list[tuple[int, np.ndarray]] = []
    child_heads = skeleton.rest_offset + np.einsum("bij,bj->bi", skeleton.rest_rotation, template_locs)
    for b, p in enumerate(skeleton.parents):  # setup only: once per bone
        if p >= 0 and not helper[b] and not helper[p]:
            segments.append((int(p), child_heads[b]))
        if not helper[b] and skeleton.has_tip[b]:
            segments.append((b, skeleton.tips[b].copy()))
    segments = [(b, end) for b, end in segments if np.linalg.norm(end) >= MIN_SEGMENT * size]
    radius_m = RADIUS * BODY_HEIGHT_M
    mass = np.zeros(skeleton.bone_count)
    first = np.zeros((skeleton.bone_count, 3))  # sum of m * centre
    second = np.zeros((skeleton.bone_count, 3, 3))  # sum of inertia about the bone origin
    eye = np.eye(3)
    for bone, end in segments:
        end_m = end * scale
        length = float(np.linalg.norm(end_m))
        m, axial, transverse = _capsule(length, radius_m)
        d = end_m / length
        centre = end_m / 2.0
        own = transverse * (eye - np.outer(d, d)) + axial * np.outer(d, d)
        mass[bone] += m
        first[bone] += m * centre
        second[bone] += own + m * (centre @ centre * eye - np.outer(centre, centre))  # parallel axis
    total = mass.sum()
    if total <= 0.0:
        return MassModel(mass, np.zeros((skeleton.bone_count, 3)), np.zeros((skeleton.bone_count, 3, 3)),
                         segments, scale, RADIUS * size)
    com_m = np.where(mass[:, None] > 0, first / np.where(mass > 0, mass, 1.0)[:, None], 0.0)
    # Back from the bone origin to the centre of mass (parallel axis theorem, the other way).
    shift = mass[:, None, None] * (np.einsum("bi,bi->b", com_m, com_m)[:, None, None] * eye
                                   - np.einsum("bi,bj->bij", com_m, com_m))
    inertia = (second - shift) / total
    return MassModel(mass / total, com_m / scale, inertia, segments, scale, RADIUS * size)
