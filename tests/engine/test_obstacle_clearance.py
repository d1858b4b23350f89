"""Obstacles change the motion only where, and as much as, they must, on every shared clip.

Each obstacle is placed from the clip itself: a box where its fastest joint passes off the
floor (a hand's swing, a paw, a finger), a block on the floor in a swinging foot's way and
a hurdle across a walk's path. The result is measured with the tests' own geometry (the
box's planes, the skeleton's joints), never the bake's report, on both sides: no joint
stays inside, near the obstacle no joint moves more than the capture's deepest
penetration calls for (1.5 times it, plus 1% of body size: the same bound an outside check
holds the product to; for an obstacle on the floor the penetration is how far below its
top a joint inside is, what stepping over it calls for), and on frames where nothing is
near it the result is the obstacle-free bake's.
"""

from __future__ import annotations

import numpy as np
import pytest

from support import ALL_CLIPS, read_mocap
from support.obstacles import OrientedBox, clip_joints, foot_path_boxes, passage_box
from mpcm_addon import BakeSettings, bake

NEAR = 0.5  # body sizes: a frame with a joint this near the box's centre is near it
_FREE: dict[str, np.ndarray] = {}


def _bake_points(bvh, obstacles=None):
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    result = bake(sk, motion, rot, loc, BakeSettings(), obstacles=obstacles)
    return sk.points(result.motion.quats, result.motion.locs), result


def _free_points(clip, bvh):
    if clip not in _FREE:
        _FREE[clip] = _bake_points(bvh)[0]
    return _FREE[clip]


def _measure(clip, bvh, box, size, over: int | None = None):
    """``(penetration, capture's deepest, largest joint change near, far error ratio)``, body
    sizes. ``over``: the up axis of an obstacle on the floor, whose penetration is how far
    a joint inside is below its top (a thin hurdle calls for a foot lifted over it, not
    for its thickness)."""
    captured, _, _, _ = clip_joints(bvh)
    free = _free_points(clip, bvh)
    boxed, result = _bake_points(bvh, [box.obstacle()])
    assert boxed.shape == free.shape
    deepest = float((box.depth(captured) if over is None else box.below_top(captured, over)).max()) / size
    penetration = float(box.depth(boxed).max()) / size
    near = np.linalg.norm(captured - box.centre, axis=2).min(axis=1) <= NEAR * size
    changed = float(np.linalg.norm(boxed[near] - free[near], axis=2).max()) / size if near.any() else 0.0
    far = ~near
    if far.any():
        def error(points):
            return np.sqrt(np.mean(np.sum((points[far] - captured[far]) ** 2, axis=2))) / size
        ratio = error(boxed) / max(error(free), 0.002)
    else:
        ratio = 1.0
    return penetration, deepest, changed, ratio, result


def _check(penetration, deepest, changed, ratio, what):
    assert deepest > 0.01, f"{what}: the capture hardly enters the obstacle ({100 * deepest:.1f}%): no test"
    assert penetration <= 0.005, f"{what}: a joint stays {100 * penetration:.2f}% of body size inside"
    allowed = 1.5 * deepest + 0.01
    assert changed <= allowed, f"{what}: near it a joint moved {100 * changed:.1f}% (allowed {100 * allowed:.1f}%)"
    assert ratio <= 1.5, f"{what}: where nothing is near, the error is {ratio:.2f}x the obstacle-free bake's"


@ALL_CLIPS
def test_a_box_where_the_fastest_joint_passes_is_cleared_by_what_it_calls_for(clip):
    bvh = read_mocap(clip)
    points, size, up, floor = clip_joints(bvh)
    placed = passage_box(points, size, up, floor)
    if placed is None:
        pytest.skip(f"{clip}: no joint passes high enough above the floor for a box")
    box, joint, frame = placed
    penetration, deepest, changed, ratio, result = _measure(clip, bvh, box, size)
    _check(penetration, deepest, changed, ratio, f"{clip}, box at joint {joint}, frame {frame}")
    # The bake's own report agrees that nothing is left inside.
    assert result.metrics["result"]["obstacle_penetration_max"] <= 0.005


@ALL_CLIPS
@pytest.mark.parametrize("kind", ["block", "hurdle"])
def test_an_obstacle_on_the_floor_in_a_swinging_foots_way(clip, kind):
    bvh = read_mocap(clip)
    points, size, up, floor = clip_joints(bvh)
    placed = foot_path_boxes(points, size, up, floor)
    if placed is None:
        pytest.skip(f"{clip}: no foot swings low and fast over the floor")
    box, joint, frame = placed[kind]
    penetration, deepest, changed, ratio, _ = _measure(clip, bvh, box, size, over=up)
    _check(penetration, deepest, changed, ratio, f"{clip}, {kind} at joint {joint}, frame {frame}")


@ALL_CLIPS
def test_a_box_no_joint_reaches_changes_nothing(clip):
    bvh = read_mocap(clip)
    points, size, up, floor = clip_joints(bvh)
    side = (up + 1) % 3  # three body sizes beside everything the clip reaches
    centre = np.zeros(3)
    centre[side] = points[..., side].max() + 3.0 * size
    centre[up] = floor + 0.5 * size
    far = OrientedBox(centre, np.eye(3), np.full(3, 0.15 * size))
    assert far.depth(points).max() == 0.0
    boxed, _ = _bake_points(bvh, [far.obstacle()])
    assert np.array_equal(boxed, _free_points(clip, bvh))
