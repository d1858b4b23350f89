"""The root returns to the capture's path after the environment moved it.

Planted feet may hold the root while they are down and an obstacle may deflect the
body, but afterwards the root comes back to the capture smoothly, so a bake neither
leads nor lags the capture for good and its drift stays bounded over a walk.
"""

from __future__ import annotations

import numpy as np
import pytest

from support import punch_box, read_mocap
from support.recovery import root_offset, root_paths
from mpcm_addon import BakeSettings, DofLayout, bake
from mpcm_addon.constraints import ConstraintSettings
from mpcm_addon.environment import Environment
from mpcm_addon.obstacles import ObstacleSet


def _clip(name):
    return read_mocap(name, drop_tpose=name.startswith("cmu/"))


@pytest.mark.parametrize("clip", ["cmu/12_01_walk.bvh", "bandai-namco/dataset-1_walk_normal_001.bvh"])
def test_planted_feet_do_not_drag_the_root_off_a_walk(clip):
    bvh = _clip(clip)
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    r = bake(sk, motion, rot, loc, BakeSettings(constraints=ConstraintSettings(ground="auto", footskate=True)))
    offset = root_offset(sk, motion, rot, loc, r)
    # Before, the root followed every planted foot for good: 16% (CMU) and 26% (Bandai)
    # of body size by the end.
    assert offset.max() < 0.07, offset.max()
    second = int(motion.fps)
    assert offset[-second:].max() < 0.05  # bounded: what the capture skates in a quarter second
    m = r.metrics
    assert m["result"]["foot_slide"] <= 0.5 * m["reference"]["foot_slide"]  # and the feet stay planted
    # The return is smooth: no pop in the hips' path beyond the capture's own roughness.
    baked, capture = root_paths(sk, motion, rot, loc, r, travelling=True)
    assert np.abs(np.diff(baked, 2, axis=0)).max() <= 2.0 * np.abs(np.diff(capture, 2, axis=0)).max()


def test_drift_stays_bounded_when_the_capture_skates_all_the_way():
    bvh = _clip("cmu/12_01_walk.bvh")
    v = bvh.values  # root travel scaled to 60%: every planted foot slides back
    for col in (0, 2):
        v[:, col] = v[0, col] + 0.6 * (v[:, col] - v[0, col])
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    r = bake(sk, motion, rot, loc, BakeSettings(constraints=ConstraintSettings(ground="auto", footskate=True)))
    offset = root_offset(sk, motion, rot, loc, r)
    assert offset.max() < 0.15, offset.max()  # before: 0.82 body sizes, growing with every step
    assert r.metrics["result"]["foot_slide"] <= 0.12 * r.metrics["reference"]["foot_slide"]


def test_a_box_that_stops_a_punch_does_not_shove_the_body():
    bvh = _clip("cmu/02_05_punch_strike.bvh")
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    box, world = punch_box(sk, motion)  # the hand enters the box by 10% of body size
    r = bake(sk, motion, rot, loc, BakeSettings(), obstacles=[box])
    assert r.metrics["result"]["obstacle_penetration_max"] <= 0.005
    offset = root_offset(sk, motion, rot, loc, r)
    # The arm folds against the box; the reaction to what the fold already cleared is
    # not felt again by the whole body (before: the root was shoved by 4% of body size).
    assert offset.max() < 0.02, offset.max()
    env = Environment(sk, DofLayout.fit(motion, rot, loc), motion, ConstraintSettings(), ObstacleSet([box]))
    last_touch = int(np.flatnonzero(env.obstacle_depths(world).max(axis=1) > 0.0).max())
    assert offset[last_touch + int(0.5 * motion.fps):].max() < 0.002  # back on the capture soon after


def test_a_body_lifted_from_the_first_frame_does_not_jump_at_the_start():
    clip = "bandai-namco/dataset-1_walk_normal_001.bvh"
    bvh = _clip(clip)
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    # A ground 2% of body size above the toes: the first frame is below it.
    ground = 0.0431 * sk.size()  # the toes are at 2.2-2.6% (the auto ground never lifts this capture)
    r = bake(sk, motion, rot, loc, BakeSettings(constraints=ConstraintSettings(ground="height", ground_height=ground)))
    baked, capture = root_paths(sk, motion, rot, loc, r, travelling=True)
    lift = baked[0] - capture[0]
    assert lift[sk.up_axis] > 0.01 * sk.size()  # the ground lifts the body from the start
    # The lift is where the bake starts, not a motion: before, the first frame's lift
    # counted as an upward velocity and the hips shot up by 1% of body size.
    start = np.abs(np.diff(baked[:4], 2, axis=0)).max()
    assert start <= 2.0 * np.abs(np.diff(capture[:4], 2, axis=0)).max()
