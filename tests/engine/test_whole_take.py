"""The whole-take paths give what the frame-by-frame loop gives, on every shared clip.

Without pushes and obstacles the bake corrects the observations for the whole take
before the bundles run (``Environment.corrections``) and runs linear steppers as IIR
filters (``OnlineStepper.track``); the frame-by-frame paths (``Environment.target`` and
``OnlineStepper.step``, which the live preview and the pushed or obstacle bakes use)
are the definition they must reproduce: on every clip, with its cuts and bone jumps,
at speed 1 (the capture's own frames) and 0.7 (between them), with the ground and with
footskate clearing (two passes: the root then travels the first pass's path, smoothed).
"""

from __future__ import annotations

import numpy as np
import pytest
from support import ALL_CLIPS, read_mocap
from support.cli import run_to_end


def _parts(clip: str, speed: float, footskate: bool):
    from mpcm_addon.bake import BakeSettings, bone_jump_frames, crossed, make_environment, online_parts
    from mpcm_addon.capture import analyse
    from mpcm_addon.constraints import ConstraintSettings

    bvh = read_mocap(clip)
    skeleton, motion = bvh.skeleton(), bvh.motion()
    rot, loc = bvh.animated_bones()
    settings = BakeSettings(speed=speed, constraints=ConstraintSettings(ground="auto", footskate=footskate))
    info = analyse(skeleton, motion)
    layout, provider, bundles, steppers = online_parts(skeleton, motion, rot, loc, settings, breaks=info.breaks)
    stamps = provider.time_stamps()
    cuts = crossed(stamps, info.breaks.restarts())
    env = make_environment(skeleton, layout, motion, settings.constraints, None, bundles.weights, info)
    fresh = make_environment(skeleton, layout, motion, settings.constraints, None, bundles.weights, info)
    return provider, steppers, stamps, cuts, bone_jump_frames(stamps, provider.bone_jumps), env, fresh, motion



@ALL_CLIPS
@pytest.mark.parametrize("speed", [1.0, 0.7])
@pytest.mark.parametrize("footskate", [False, True])
def test_whole_take_corrections_are_the_frame_by_frame_ones(clip, speed, footskate):
    provider, _, stamps, cuts, _, env, fresh, motion = _parts(clip, speed, footskate)
    assert not env.answers_bundles
    obs = provider.observe(stamps)

    def frame_by_frame(rough: bool = False) -> np.ndarray:  # the definition, resetting at the cuts
        out = np.empty_like(obs)
        for t, xi in enumerate(stamps):
            if t == 0 or cuts[t]:
                fresh.reset()
            out[t] = fresh.target(t, float(xi), obs[t], rough)
        return out

    two_passes = footskate and fresh.contacts.count and fresh._root is not None
    one_by_one = frame_by_frame(rough=bool(two_passes))
    if two_passes:
        # Footskate clearing takes two passes: the first (rough: it only finds where the
        # planted feet take the root) then the root travels its path, smoothed.
        from mpcm_addon.environment import ROOT_PATH_SMOOTHING
        from mpcm_addon.smoothing import smooth

        moved = (one_by_one[:, 0, fresh._root] - obs[:, 0, fresh._root]) @ fresh.root_frame.T
        moved[:, fresh.up] = 0.0
        fresh.root_path = smooth(moved, ROOT_PATH_SMOOTHING, fresh.fps, cuts)
        one_by_one = frame_by_frame()
    own = speed == 1.0 and len(stamps) == motion.frame_count
    run_to_end(env.corrections(stamps, obs, cuts, own_frames=own))
    scale = max(1.0, float(np.abs(one_by_one).max()))
    # Faded corrections let go below 1e-9 (environment.SNAP) and the lifts are summed in
    # closed form: the two agree far below anything visible.
    assert np.abs(obs - one_by_one).max() <= 1e-7 * scale, clip


@ALL_CLIPS
def test_whole_take_correction_velocities_are_central_differences(clip):
    """With ``central`` the bake's corrections are the same poses, and the velocity each adds
    to the capture's is its central difference over the output frames (never across a cut),
    as the capture's own velocities are."""
    provider, _, stamps, cuts, _, env, fresh, _ = _parts(clip, 1.0, True)
    raw = provider.observe(stamps)
    plain, central = raw.copy(), raw.copy()
    run_to_end(fresh.corrections(stamps, plain, cuts))
    run_to_end(env.corrections(stamps, central, cuts, central=True))
    assert np.array_equal(central[:, 0], plain[:, 0]), clip
    offset = central[:, 0] - raw[:, 0]
    bounds = [0] + [int(f) for f in np.flatnonzero(cuts)] + [len(stamps)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            continue
        want = raw[a:b, 1] + np.gradient(offset[a:b], axis=0) * env.fps if fresh.contacts.count else plain[a:b, 1]
        assert np.allclose(central[a:b, 1], want, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(want).max()))), clip


@ALL_CLIPS
@pytest.mark.parametrize("speed", [1.0, 0.7])
def test_whole_take_stepping_is_the_frame_by_frame_one(clip, speed):
    provider, steppers, stamps, cuts, jumps, _, _, _ = _parts(clip, speed, False)
    obs = provider.observe(stamps)
    for stepper in steppers:
        assert stepper.linear
        filtered = run_to_end(stepper.track(obs, cuts, jumps))
        stepper.reset(obs[0])
        stepped = np.empty_like(filtered)
        stepped[0] = obs[0, 0]
        for t in range(1, len(obs)):
            if cuts[t]:
                stepper.reset(obs[t])
                stepped[t] = obs[t, 0]
                continue
            stepped[t] = stepper.step(obs[t - 1], obs[t])[0]
            if t in jumps:
                stepper.reset(obs[t], jumps[t])
                stepped[t] = stepper.state[0]
        scale = max(1.0, float(np.abs(stepped).max()))
        assert np.abs(filtered - stepped).max() <= 1e-9 * scale, (clip, stepper.mode)

