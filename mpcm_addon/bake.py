"""The MPCM bake: provider -> matchers -> bundles, frame by frame.

``bake_iter`` is a generator in the style of ``bpy_extras.anim_utils``: it yields
its progress (0..1) every few frames so a modal operator can show a bar and cancel,
and returns a ``BakeResult``. ``bake`` drives it to the end.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Generator

import numpy as np

from . import metrics
from .bundles import BundleParams, DiscreteBundles
from .constraints import ConstraintSettings
from .contacts import ContactError
from .dofs import DofLayout
from .environment import ConstraintError, Environment, constraint_metrics
from .matchers import SOLVERS, Matcher
from .provider import SPEED_RANGE, Provider
from .skeleton import Motion, Skeleton
from .stepper import MODES, OnlineStepper

PROGRESS_STEPS = 100


class SettingsError(ValueError):
    """Settings that cannot be baked; the message says which and why."""


@dataclass
class BakeSettings:
    mode: str = "mpcm"  # "mpcm" or "baseline" (bundles chase the reference directly)
    solver: str = "exact"  # matcher solver: "exact", "gd" or "cg"
    iterations: int = 10  # gd/cg iterations per frame
    weight: float = 4.0  # bundle weight (mass) M for every DOF
    spring: float = 1.0  # spring constant k
    damping: float = 0.3  # damping c
    speed: float = 1.0  # playback speed of the capture, 0.5-2.0
    velocity_weight: float = 1.0  # matcher weight of velocity vs position error
    bone_weights: dict[str, float] = field(default_factory=dict)  # per-bone weight overrides
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)  # ground, footskate, pushes

    def validate(self, bone_names: list[str] | None = None) -> None:
        def need(ok: bool, message: str) -> None:
            if not ok:
                raise SettingsError(message)

        need(self.mode in MODES, f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        need(self.solver in SOLVERS, f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        need(int(self.iterations) >= 1, f"iterations must be at least 1, got {self.iterations}")
        for name in ("weight", "spring", "damping", "velocity_weight"):
            value = getattr(self, name)
            need(np.isfinite(value) and value > 0.0 if name == "weight" else np.isfinite(value) and value >= 0.0,
                 f"{name} must be {'positive' if name == 'weight' else 'non-negative'} and finite, got {value}")
        need(SPEED_RANGE[0] <= self.speed <= SPEED_RANGE[1],
             f"speed must be between {SPEED_RANGE[0]} and {SPEED_RANGE[1]}, got {self.speed}")
        for bone, value in self.bone_weights.items():
            need(np.isfinite(value) and value > 0.0, f"weight of bone {bone!r} must be positive, got {value}")
            if bone_names is not None:
                need(bone in bone_names, f"bone weight given for unknown bone {bone!r}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class BakeResult:
    motion: Motion  # the result, one frame per time stamp
    dofs: np.ndarray  # (T, n) result DOFs
    time_stamps: np.ndarray  # (T,) source frame of every output frame
    metrics: dict  # {"result"|"baseline"|"reference": {metric: value}}
    timings: dict  # seconds: "setup", "steps", "metrics"; "per_frame_ms"
    settings: dict
    dof_count: int


def dof_weights(skeleton: Skeleton, layout: DofLayout, settings: BakeSettings) -> np.ndarray:
    by_bone = np.full(skeleton.bone_count, float(settings.weight))
    for name, value in settings.bone_weights.items():
        by_bone[skeleton.index(name)] = value
    return by_bone[layout.bone_of_dof]


def bake_iter(
    skeleton: Skeleton,
    motion: Motion,
    rot_bones,
    loc_bones,
    settings: BakeSettings,
    obstacles: list | None = None,
) -> Generator[float, None, BakeResult]:
    """Bake ``motion``; yields progress in [0, 1), returns a ``BakeResult``.

    ``obstacles`` are ``obstacles.MeshObstacle`` in the skeleton's space.
    """
    settings.validate(skeleton.names)
    t0 = time.perf_counter()
    layout = DofLayout.fit(motion, rot_bones, loc_bones)
    reference_dofs = layout.encode(motion)
    provider = Provider(reference_dofs, motion.fps, settings.speed)
    dt = 1.0 / motion.fps
    bundles = DiscreteBundles.build(
        dof_weights(skeleton, layout, settings), dt, BundleParams(settings.spring, settings.damping)
    )
    steppers = [OnlineStepper(bundles, None, "baseline")]
    if settings.mode == "mpcm":
        matcher = Matcher(bundles, dt, settings.solver, int(settings.iterations), settings.velocity_weight)
        steppers.insert(0, OnlineStepper(bundles, matcher, "mpcm"))
    env = None
    if settings.constraints.active or obstacles:
        try:
            obstacle_set = None
            if obstacles:
                from .obstacles import ObstacleSet  # built only when there are obstacles

                obstacle_set = ObstacleSet(obstacles)
            env = Environment(skeleton, layout, motion, settings.constraints, obstacle_set, bundles.weights)
        except (ConstraintError, ContactError) as exc:
            raise SettingsError(str(exc)) from None
    t1 = time.perf_counter()
    if env is None:
        stamps = provider.time_stamps()
        obs = provider.observe(stamps)  # (T, 2, n)
        tracks = yield from _run(steppers, obs)
    else:
        stamps, obs, tracks = yield from _run_constrained(steppers, provider, env)
    frames = len(stamps)
    t2 = time.perf_counter()
    # The reference is the capture at the time stamps, before any constraint correction.
    reference = provider.observe(stamps)[:, 0] if env is not None else obs[:, 0]
    named = {"result": tracks[0], "baseline": tracks[-1], "reference": reference}
    # One stacked decode serves the result and the metrics. In baseline mode the result
    # is the baseline; at speed 1 the reference poses are the source's own.
    own = {"result": tracks[0]}
    if len(steppers) > 1:
        own["baseline"] = tracks[-1]
    if not (frames == motion.frame_count and np.array_equal(stamps, np.arange(frames))):
        own["reference"] = reference
    decoded = layout.decode(np.concatenate(list(own.values())), motion)
    poses = {
        name: Motion(decoded.quats[i * frames:(i + 1) * frames], decoded.locs[i * frames:(i + 1) * frames], motion.fps)
        for i, name in enumerate(own)
    }
    poses.setdefault("baseline", poses["result"])
    poses.setdefault("reference", motion)
    scores = evaluate(skeleton, poses, named, reference)
    if env is not None:
        for name, values in constraint_metrics(env, poses, stamps).items():
            scores[name].update(values)
        scores["result"]["recovery_frames"] = env.recovery_frames()
    t3 = time.perf_counter()
    return BakeResult(
        motion=poses["result"],
        dofs=tracks[0],
        time_stamps=stamps,
        metrics=scores,
        timings={
            "setup": t1 - t0,
            "steps": t2 - t1,
            "metrics": t3 - t2,
            "per_frame_ms": 1000.0 * (t2 - t1) / max(1, frames - 1),  # all steppers + environment
        },
        settings=settings.as_dict(),
        dof_count=layout.size,
    )


def _run(steppers: list[OnlineStepper], obs: np.ndarray) -> Generator[float, None, np.ndarray]:
    """Step every stepper through precomputed observations; returns ``(S, T, n)`` positions."""
    frames = len(obs)
    tracks = np.empty((len(steppers), frames, obs.shape[-1]))
    for k, stepper in enumerate(steppers):
        stepper.reset(obs[0])
        tracks[k, 0] = obs[0, 0]
    chunk = max(1, frames // PROGRESS_STEPS)
    for t in range(1, frames):
        now, target = obs[t - 1], obs[t]
        for k, stepper in enumerate(steppers):
            tracks[k, t] = stepper.step(now, target)[0]
        if t % chunk == 0:
            yield t / frames
    return tracks


def _run_constrained(
    steppers: list[OnlineStepper], provider: Provider, env: Environment
) -> Generator[float, None, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The online loop with the environment: the time stamp advances frame by frame
    (waiting while a pushed chain recovers), the observation is corrected for the
    constraints and the environmental forces act on the bundles."""
    last, speed = provider.last, provider.speed
    limit = int(np.ceil(last / speed)) + 1 + env.max_frames_waited * max(1, len(env.pushes))
    xi, t = 0.0, 0
    now = env.target(0, xi, provider.observe(xi))
    for stepper in steppers:
        stepper.reset(now)
    stamps, obs, tracks = [xi], [now], [[now[0].copy()] for _ in steppers]
    chunk = max(1.0, last / PROGRESS_STEPS)
    next_report = chunk
    # The same time stamps as the free loop (0, speed, 2 speed, ... up to the last
    # source frame), longer only where a push made the time stamp wait.
    while (xi + speed <= last + 1e-9 or env.waiting) and t < limit:
        t += 1
        rate = env.rate(t, steppers[0].perturbation)
        xi = min(xi + speed * rate, last)
        target = env.target(t, xi, provider.observe(xi))
        forces = env.forces(t, [s.perturbation for s in steppers])
        for k, stepper in enumerate(steppers):
            tracks[k].append(stepper.step(now, target, forces[k])[0].copy())
        now = target
        stamps.append(xi)
        obs.append(target)
        if xi >= next_report:
            next_report += chunk
            yield min(xi / last, 0.99)
    return np.array(stamps), np.array(obs), np.array(tracks)


def evaluate(
    skeleton: Skeleton,
    poses: dict[str, Motion],
    tracks: dict[str, np.ndarray],
    reference: np.ndarray,
) -> dict[str, dict[str, float]]:
    """Discontinuity and delay of each DOF track, on DOFs and on joint positions.

    ``poses`` holds each track's decoded motion.
    """
    names = list(tracks)
    fps = poses["reference"].fps
    frames = len(reference)
    points = np.stack([skeleton.points(poses[n].quats, poses[n].locs).reshape(frames, -1) for n in names])
    points /= skeleton.size()
    ref_points = points[names.index("reference")]
    # The reference is its own zero-delay alignment; the others share its spectrum.
    moving = [n for n in names if n != "reference"]
    lag_dofs = dict(zip(moving, metrics.delays([tracks[n] for n in moving], reference)))
    lag_points = dict(zip(moving, metrics.delays([points[names.index(n)] for n in moving], ref_points)))
    out: dict[str, dict[str, float]] = {}
    for name, pts in zip(names, points):
        dofs = tracks[name]
        lag_dof = lag_dofs.get(name, 0.0)
        lag_pos = lag_points.get(name, 0.0)
        err = pts.reshape(frames, -1, 3) - ref_points.reshape(frames, -1, 3)
        out[name] = {
            "discontinuity": metrics.discontinuity(dofs),
            "delay_frames": lag_dof,
            "delay_seconds": lag_dof / fps,
            "position_discontinuity": metrics.discontinuity(pts),
            "position_delay_frames": lag_pos,
            "position_delay_seconds": lag_pos / fps,
            "position_error": float(np.sqrt(np.mean(np.sum(err * err, axis=-1)))),
        }
    return out


def bake(
    skeleton: Skeleton, motion: Motion, rot_bones, loc_bones, settings: BakeSettings, obstacles: list | None = None
) -> BakeResult:
    """Run ``bake_iter`` to completion."""
    gen = bake_iter(skeleton, motion, rot_bones, loc_bones, settings, obstacles)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value
