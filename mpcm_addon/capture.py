"""What a bake learns about a capture before it runs, from the capture alone.

One forward-kinematics pass gives the body's bones (``body.helper_bones``), its kind
(``body.skeleton_kind``), where it jumps (``cuts.detect``) and its floor: the lowest
level its body reaches over the frames that are real motion. A capture that stands on
its own floor is therefore never lifted by the automatic ground; the ground keeps the
corrections (planted feet, obstacles, pushes) from taking the body below it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body import helper_bones, skeleton_kind
from .cuts import Breaks, detect
from .skeleton import Motion, Skeleton


KEEP_POINTS_FRAMES = 20_000  # captures up to this long keep their joint positions (CaptureInfo.points)


@dataclass
class CaptureInfo:
    kind: str  # "human", "quadruped", "hand" or "other"
    helpers: list[int]  # bones that are not body parts
    breaks: Breaks  # cuts, tracking pops and tracking loss
    body_points: np.ndarray  # (P,) bool: which of Skeleton.points' points are body parts
    lowest: np.ndarray  # (F,) height of the lowest body point of every frame
    points: np.ndarray | None = None  # (F, P, 3) Skeleton.points of the capture in body sizes (None: a long take)

    def floor(self) -> float | None:
        """The capture's own floor: the lowest its body gets outside pops and tracking loss."""
        usable = ~self.breaks.excused()
        return float(self.lowest[usable].min()) if usable.any() else None

    def report(self, skeleton: Skeleton) -> dict:
        """The part of the bake report that describes the capture (frames 0-based)."""
        return dict(skeleton_kind=self.kind, helper_bones=[skeleton.names[b] for b in self.helpers],
                    **self.breaks.as_dict())


def body_point_mask(skeleton: Skeleton, helpers: list[int]) -> np.ndarray:
    """``(P,)`` bool over :meth:`Skeleton.points` (heads, then tips of tipped bones): not a helper's."""
    return ~np.isin(skeleton.point_owners, helpers)


def analyse(skeleton: Skeleton, motion: Motion) -> CaptureInfo:
    """Body bones, kind, jumps and per-frame lowest body point of ``motion``."""
    points = skeleton.points(motion.quats, motion.locs)
    heads = points[:, :skeleton.bone_count]
    helpers = helper_bones(skeleton, heads)
    kind = skeleton_kind(skeleton, heads, helpers)
    mask = body_point_mask(skeleton, helpers)
    lowest = points[:, mask, skeleton.up_axis].min(axis=1) if mask.any() else np.zeros(len(points))
    points /= skeleton.size()
    breaks = detect(points[:, mask], motion.fps)
    # Kept, in body sizes, for the metrics and the contacts to read (no second FK of the
    # capture); a long take's are let go: its memory matters more than one more FK.
    return CaptureInfo(kind, helpers, breaks, mask, lowest, points if len(points) <= KEEP_POINTS_FRAMES else None)
