"""Environmental constraints on real capture: footskate, ground, obstacles, pushes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from support import punch_box, read_mocap
from mpcm_addon import BakeSettings, DofLayout, SettingsError, bake
from mpcm_addon import metrics
from mpcm_addon.constraints import ConstraintSettings, Push
from mpcm_addon.contacts import capture_points, contact_bones, detect
from mpcm_addon.environment import Environment
from mpcm_addon.kinematics import PoseKinematics
from mpcm_addon.obstacles import MeshObstacle, ObstacleSet
from sample_scenes.shapes import box_mesh


def _box(lo, hi) -> MeshObstacle:
    return MeshObstacle(*box_mesh(lo, hi), "box")


def test_single_pose_kinematics_match_fk_and_finite_differences():
    bvh = read_mocap("bandai-namco/dataset-1_kick_normal_001.bvh")
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    layout = DofLayout.fit(motion, rot, loc)
    dofs = layout.encode(motion)
    kin = PoseKinematics(sk, layout, motion)
    x = dofs[200]
    world, axes, pivots = kin.frame(x)
    full = sk.world_transforms(motion.quats[200:201], motion.locs[200:201])[0]
    np.testing.assert_allclose(world, full, atol=1e-9)
    bones = np.array([sk.index("Toes_R"), sk.index("Hand_L")])
    pts = world[bones, :3, 3]
    jac = kin.jacobian(pts, bones, axes, pivots)
    eps = 1e-6
    for k in range(0, len(x), 5):
        step = x.copy()
        step[k] += eps
        moved = (kin.frame(step)[0][bones, :3, 3] - pts) / eps
        np.testing.assert_allclose(jac[:, :, k], moved, atol=1e-4 * sk.size())


def test_contacts_detected_on_a_walk():
    bvh = read_mocap("cmu/12_01_walk.bvh", drop_tpose=True)
    sk, motion = bvh.skeleton(), bvh.motion()
    bones = contact_bones(sk, None)
    assert {sk.names[b] for b in bones} == {"LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"}
    contacts = detect(sk, capture_points(sk, motion, bones), bones, motion.fps, {"LeftFoot": [(0, 5)]})
    share = contacts.planted.mean(axis=0)
    assert np.all((share > 0.25) & (share < 0.75))  # a walk plants each foot about half the time
    assert contacts.planted[:6, contacts.names.index("LeftFoot")].all()  # forced range
    with pytest.raises(ValueError, match="unknown contact bone"):
        contact_bones(sk, ["Tail"])


def test_footskate_clears_slide_of_a_walk_with_shortened_travel():
    bvh = read_mocap("cmu/12_01_walk.bvh", drop_tpose=True)
    v = bvh.values  # root travel (Hips X and Z position channels) scaled to 60%
    for col in (0, 2):
        v[:, col] = v[0, col] + 0.6 * (v[:, col] - v[0, col])
    rot, loc = bvh.animated_bones()
    settings = BakeSettings(constraints=ConstraintSettings(ground="auto", footskate=True))
    m = bake(bvh.skeleton(), bvh.motion(), rot, loc, settings).metrics
    assert m["result"]["foot_slide"] <= 0.1 * m["reference"]["foot_slide"]
    assert m["result"]["discontinuity"] <= m["reference"]["discontinuity"]
    assert set(m["result"]["foot_slide_per_bone"]) == {"LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase"}
    assert m["result"]["ground_penetration_max"] <= 0.005


def test_raised_ground_lifts_a_cartwheel():
    bvh = read_mocap("cmu/05_06_dance_cartwheel_jete.bvh")
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    lowest = sk.points(motion.quats, motion.locs)[..., 1].min()
    ground = lowest + 0.03 * sk.size()
    settings = BakeSettings(constraints=ConstraintSettings(ground="height", ground_height=ground))
    m = bake(sk, motion, rot, loc, settings).metrics
    assert m["reference"]["ground_penetration_max"] >= 0.029
    assert m["result"]["ground_penetration_max"] <= 0.005


def test_box_stops_a_punch_and_leaves_other_frames_alone():
    bvh = read_mocap("cmu/02_05_punch_strike.bvh", drop_tpose=True)
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    size = sk.size()
    box, world = punch_box(sk, motion)  # the hand enters the box by 10% of body size
    free = bake(sk, motion, rot, loc, BakeSettings())
    hit = bake(sk, motion, rot, loc, BakeSettings(), obstacles=[box])
    assert hit.metrics["reference"]["obstacle_penetration_max"] >= 0.10
    assert hit.metrics["result"]["obstacle_penetration_max"] <= 0.005
    # Away from every moment the capture touches the box, the bake is unchanged.
    layout = DofLayout.fit(motion, rot, loc)
    env = Environment(sk, layout, motion, ConstraintSettings(), ObstacleSet([box]))
    touching = env.obstacle_depths(world).max(axis=1) > 0.0
    near = binary_dilation(touching, iterations=int(0.5 * motion.fps))
    a = sk.points(free.motion.quats, free.motion.locs) / size
    b = sk.points(hit.motion.quats, hit.motion.locs) / size
    assert np.linalg.norm(a - b, axis=-1).max(axis=1)[~near].max() < 0.005


def test_push_on_the_chest_recovers_smoothly():
    bvh = read_mocap("cmu/12_01_walk.bvh", drop_tpose=True)
    sk, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    size = sk.size()
    push = Push("Spine1", 150, (4.0 * size * 30.0, 0.0, 0.0), 12)
    r = bake(sk, motion, rot, loc, BakeSettings(constraints=ConstraintSettings(pushes=[push])))
    (frames,) = r.metrics["result"]["recovery_frames"]
    assert frames is not None and 12 < frames < 240
    assert len(r.time_stamps) == len(bvh.values)  # the output keeps the input's frame count
    assert r.time_stamps[-1] < len(bvh.values) - 1.5  # as the time stamp waited while recovering
    pts = sk.points(r.motion.quats, r.motion.locs) / size
    ref = sk.points(motion.quats, motion.locs) / size
    assert metrics.discontinuity_per_frame(pts).max() <= 3.0 * metrics.discontinuity_per_frame(ref).max()
    deviation = np.linalg.norm(pts - ref[np.rint(r.time_stamps).astype(int)], axis=-1).max(axis=1)
    assert deviation[150:150 + frames].max() > 0.04  # the push is visible
    assert deviation[150 + frames + 30:].max() < 0.02  # and the rest tracks the capture


def test_unknown_bones_in_constraints_are_settings_errors():
    bvh = read_mocap("bandai-namco/dataset-2_run_normal_001.bvh")
    rot, loc = bvh.animated_bones()
    for bad in (ConstraintSettings(pushes=[Push("Tail", 3, (1.0, 0.0, 0.0))]),
                ConstraintSettings(footskate=True, contacts=["Tail"])):
        with pytest.raises(SettingsError):
            bake(bvh.skeleton(), bvh.motion(), rot, loc, BakeSettings(constraints=bad))
