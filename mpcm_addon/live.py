"""Live preview: the online stepper drives one pose per frame while the host plays.

A :class:`LiveSession` is built from the same inputs as a bake and from the same
pieces (``bake.online_parts``): the DOF layout, the provider, the bundles and one
stepper (MPCM or baseline, as the settings say). It precomputes the observation of
every output frame once, so a frame costs one stepper step and one pose decode.

``step(frame)`` returns the pose of that frame. Sequential frames step the bundles; a
few skipped frames (playback drops frames to keep time) are stepped through; any other
jump (scrubbing back, or far ahead) re-seeds the bundles on the capture at that frame,
so a scrubbed pose is the capture's own and playing on from there is smooth again.

The environment is the bake's own (``bake.make_environment``): ground, footskate and
obstacles correct what the matchers track and push back through forces, frame by
frame as in the batch loop, so without pushes the preview shows what the bake makes.
Live pushes are Cartesian forces on bone heads, spread over the chain by the batch
bake's weighted Jacobian transpose (``Environment.push_forces``). They act on the
stepper's perturbation state, so a held push deflects the chain (heavier bundles
further and for longer) and a released one recovers with the bundles' own dynamics.

What stays the bake's alone: a motion graph (extend, turn, path) and the settings'
own pushes, whose wait for recovery holds the time stamp, which a preview playing
by the scene's clock cannot do.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable

import numpy as np

from .bake import BakeSettings, bone_jump_frames, crossed, make_environment, online_parts
from .capture import analyse
from .skeleton import Motion, Skeleton

MAX_CATCH_UP = 4  # frames a forward jump may skip and still be stepped through


@dataclass
class LivePose:
    """One frame's animated channels, in the bone order of the session."""

    quats: np.ndarray  # (R, 4) scalar-last rotations of ``LiveSession.rot_bones``
    locs: np.ndarray  # (L, 3) locations of ``LiveSession.loc_bones``
    source_frame: int  # capture frame nearest the frame's time stamp
    reseeded: bool  # the bundles were re-seeded on the capture at this frame


class LiveSession:
    """Online MPCM for one armature, one frame at a time (see the module docstring)."""

    def __init__(
        self,
        skeleton: Skeleton,
        motion: Motion,
        rot_bones,
        loc_bones,
        settings: BakeSettings,
        obstacles: list | None = None,
        max_catch_up: int = MAX_CATCH_UP,
    ) -> None:
        """``obstacles`` are ``obstacles.MeshObstacle`` in the skeleton's space, as for a bake.
        Settings that cannot be used raise ``SettingsError``."""
        constraints = replace(settings.constraints, pushes=[])
        settings = replace(settings, extend=0, turn=0.0, path=None, constraints=constraints)
        settings.validate(skeleton.names)
        info = analyse(skeleton, motion)  # the bake's cuts and bone jumps, restarted alike
        layout, provider, bundles, steppers = online_parts(
            skeleton, motion, rot_bones, loc_bones, settings, baseline=False, breaks=info.breaks, capture=info)
        self.layout = layout
        self.stepper = steppers[0]
        self.stamps = provider.time_stamps()
        self.obs = provider.observe(self.stamps)  # (T, 2, n): value and velocity per output frame
        self.source_frames = provider.nearest_frames(self.stamps)
        self._restart = crossed(self.stamps, info.breaks.restarts())
        self._jumps = bone_jump_frames(self.stamps, provider.bone_jumps)
        # The environment serves the push path always and corrects the targets when asked to.
        self.env = make_environment(skeleton, layout, motion, constraints, obstacles, bundles.weights, info)
        self.constrained = constraints.active or bool(obstacles)
        self.max_catch_up = int(max_catch_up)
        self._index = {name: i for i, name in enumerate(skeleton.names)}
        self._last: int | None = None
        self._now: np.ndarray | None = None  # the (corrected) observation of the last frame
        self._pose: LivePose | None = None

    @property
    def rot_bones(self) -> np.ndarray:
        return self.layout.rot_bones

    @property
    def loc_bones(self) -> np.ndarray:
        return self.layout.loc_bones

    @property
    def frame_count(self) -> int:
        """Output frames with their own observation; later frames hold the last one."""
        return len(self.obs)

    def bone_index(self, name: str) -> int | None:
        """Skeleton index of bone ``name``, or ``None`` if the skeleton has no such bone."""
        return self._index.get(name)

    def reset(self) -> None:
        """Forget the running state: the next :meth:`step` re-seeds."""
        self._last = None
        self._pose = None

    def step(self, frame: int, pushes: Iterable[tuple[int, np.ndarray]] = ()) -> LivePose:
        """The pose at output ``frame`` (0-based; outside the clip the ends hold).

        ``pushes`` are ``(bone index, force (3,))`` pairs in the skeleton's space, in
        bundle weight x length / s^2, held for the frames stepped now.
        """
        t = int(frame)
        gap = None if self._last is None else t - self._last
        if gap == 0 and self._pose is not None:
            return self._pose  # the same frame evaluated again: time did not move
        reseeded = gap is None or gap < 0 or gap > self.max_catch_up
        if reseeded:
            self.env.reset()
            self._now = self._target(t)
            self.stepper.reset(self._now)
        else:
            pushes = list(pushes)
            bones = np.array([b for b, _ in pushes], dtype=np.int64)
            forces = np.array([f for _, f in pushes], dtype=np.float64).reshape(-1, 3)
            for k in range(self._last + 1, t + 1):
                self._advance(k, bones, forces)
        self._last = t
        quats, locs = self.layout.decode_pose(self.stepper.state[0])
        source = int(self.source_frames[min(max(t, 0), len(self.obs) - 1)])
        self._pose = LivePose(quats, locs, source, reseeded)
        return self._pose

    def _target(self, t: int) -> np.ndarray:
        """The observation of output frame ``t``, corrected by the environment if it acts."""
        k = min(max(t, 0), len(self.obs) - 1)
        if not self.constrained:
            return self.obs[k]
        return self.env.target(t, float(self.stamps[k]), self.obs[k])

    def _advance(self, t: int, bones: np.ndarray, forces: np.ndarray) -> None:
        """One frame of the batch bake's online loop, plus the live pushes."""
        if 0 <= t < len(self._restart) and self._restart[t]:
            self.env.reset()  # a cut: start again on the capture, as the bake does
            self._now = self._target(t)
            self.stepper.reset(self._now)
            return
        target = self._target(t)
        force = None
        if self.constrained:
            lags = [self.stepper.lag(self._now, target)] if self.env.collide_per_frame else None
            force = self.env.forces(t, [self.stepper.perturbation], lags)[0]
        if len(bones):
            push = self.env.push_forces(target[0], bones, forces)
            force = push if force is None else force + push
        self.stepper.step(self._now, target, force)
        switch = self._jumps.get(t)
        if switch is not None:
            self.stepper.reset(target, switch)
        self._now = target
