"""The MPCM bake: provider -> matchers -> bundles, frame by frame.

``bake_iter`` is a generator in the style of ``bpy_extras.anim_utils``: it yields
its progress (0..1) every few frames so a modal operator can show a bar and cancel,
and returns a ``BakeResult``. ``bake`` drives it to the end.
"""

from __future__ import annotations

import re
import time
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Callable, Generator

import numpy as np

from . import metrics, physics
from .bundles import BundleParams, DiscreteBundles
from .capture import CaptureInfo, analyse
from .cuts import Breaks
from .constraints import ConstraintSettings, Push
from .contacts import ContactError, capture_contacts, contact_exclusions, dragged_chains, true_runs
from .dofs import DofLayout, TrackPoses
from .environment import CHAIN_LEVELS, ConstraintError, Environment, track_constraint_figures
from .matchers import SOLVERS, Matcher
from .provider import SPEED_RANGE, Provider, frame_steps
from .smoothing import flips_kept, smooth, splits, strongest_hz
from .skeleton import FK_CHUNK, Motion, Skeleton
from .soa import norm_last
from .stepper import MODES, OnlineStepper

PROGRESS_STEPS = 100
# Largest bundle weight, spring, damping and velocity weight a bake takes. Far above any
# useful value (the sidebar's soft maxima are 50, 20, 10 and 10); beyond it the
# controller's Riccati equation and the exact discretisation lose their precision,
# and spring or damping 1e12 make them fail outright.
MAX_BUNDLE_VALUE = 1e4


class SettingsError(ValueError):
    """Settings that cannot be baked; the message says which and why."""


# A result this many times beyond the capture's largest DOF value (plus one) ran away: no
# stable bundle gets there, a diverging solver or an absurd force does (1e89, 1e300).
RUNAWAY = 1e6


class DivergedError(SettingsError):
    """The bake's result is not finite or ran away from frame ``frame`` (0-based) on.

    Raised before anything is written; ``message(first)`` numbers the frame from ``first``
    (a Blender action's first frame)."""

    def __init__(self, frame: int, hint: str) -> None:
        self.frame, self.hint = int(frame), hint
        super().__init__(self.message())

    def message(self, first_frame: int = 0) -> str:
        return (f"the bake diverged (non-finite or runaway values from frame {self.frame + first_frame}); "
                f"nothing was written; {self.hint}")


def first_diverged_frame(values: np.ndarray, reference: np.ndarray) -> int | None:
    """The first row of ``values`` ``(T, ...)`` holding a non-finite number or one beyond
    ``RUNAWAY`` times the scale of ``reference`` (the capture's DOFs); None if every row is sound."""
    finite = reference[np.isfinite(reference)]
    limit = RUNAWAY * (1.0 + float(np.abs(finite).max(initial=0.0)))
    rows = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    # nan_to_num: NaN and inf are caught by isfinite, and compare quietly against the limit.
    sound = np.isfinite(rows).all(axis=1) & (np.abs(np.nan_to_num(rows)) <= limit).all(axis=1)
    bad = np.flatnonzero(~sound)
    return int(bad[0]) if bad.size else None


def divergence_hint(settings: "BakeSettings") -> str:
    """What to change when a bake diverged with ``settings``."""
    if settings.mode == "mpcm" and settings.solver != "exact":
        return "try solver exact"
    if settings.constraints.pushes:
        return "try smaller push forces"
    return "check the settings for extreme values"


def check_diverged(values: np.ndarray, reference: np.ndarray, settings: "BakeSettings") -> None:
    """Raise :class:`DivergedError` if ``values`` (a result, one row per frame) is not sound."""
    frame = first_diverged_frame(values, reference)
    if frame is not None:
        raise DivergedError(frame, divergence_hint(settings))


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
    smoothing: float = 0.0  # 0-1: look-ahead smoothing of what the matchers track (0: none; smoothing.py)
    bone_weights: dict[str, float] = field(default_factory=dict)  # per-bone weight overrides
    constraints: ConstraintSettings = field(default_factory=ConstraintSettings)  # ground, footskate, pushes
    # Motion graph (off when extend is 0): the output has ``extend`` frames of a walk
    # through the capture's motion graph, turning ``turn`` degrees per second (positive:
    # counter-clockwise about the up axis) or steered along ``path``.
    extend: int = 0  # output frames; 0: bake the capture as it is
    turn: float = 0.0  # degrees per second of output
    seed: int = 0  # the graph walk's random seed
    graph_threshold: float | None = None  # largest transition distance, body sizes (None: default)
    # Names of the extra clips of the same skeleton in the graph (their motions are bake_iter's
    # ``graph_clips``: the settings stay JSON); ``clip_name`` names the input's own frames.
    graph_clips: list[str] = field(default_factory=list)
    clip_name: str = "capture"
    path: list[tuple[float, float, float]] | None = None  # polyline to walk along, skeleton space
    speed_curve: list[float] | None = None  # speed per output frame (0.5-2.0); overrides speed
    physics: bool = True  # the physics check of every track (physics.py); off saves its cost
    # The baseline's figures from its joint positions: joint delay, discontinuity and error,
    # jerk ratio, foot slide and penetration, the physics check, and their worst frames.
    # Off, the baseline is measured on its DOFs alone (discontinuity, delay): its forward
    # kinematics is never run. Only matters in MPCM mode (in baseline mode it is the result).
    baseline_joints: bool = True

    def validate(self, bone_names: list[str] | None = None) -> None:
        def need(ok: bool, message: str) -> None:
            if not ok:
                raise SettingsError(message)

        need(self.mode in MODES, f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        need(self.solver in SOLVERS, f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        need(int(self.iterations) >= 1, f"iterations must be at least 1, got {self.iterations}")
        for name in ("weight", "spring", "damping", "velocity_weight"):
            value = getattr(self, name)
            low_ok = value > 0.0 if name == "weight" else value >= 0.0
            need(bool(np.isfinite(value) and low_ok and value <= MAX_BUNDLE_VALUE),
                 f"{name} must be {'positive' if name == 'weight' else 'non-negative'} and at most "
                 f"{MAX_BUNDLE_VALUE:g}, got {value}")
        need(bool(np.isfinite(self.smoothing)) and 0.0 <= self.smoothing <= 1.0,
             f"smoothing must be between 0 and 1, got {self.smoothing}")
        need(SPEED_RANGE[0] <= self.speed <= SPEED_RANGE[1],
             f"speed must be between {SPEED_RANGE[0]} and {SPEED_RANGE[1]}, got {self.speed}")
        if self.speed_curve is not None:
            curve = np.asarray(self.speed_curve, dtype=np.float64).reshape(-1)
            need(curve.size > 0 and bool(np.all((curve >= SPEED_RANGE[0]) & (curve <= SPEED_RANGE[1]))),
                 f"every speed of the speed curve must be between {SPEED_RANGE[0]} and {SPEED_RANGE[1]}")
        need(float(self.extend) == int(self.extend) and (int(self.extend) == 0 or int(self.extend) >= 2),
             f"extend must be 0 (off) or at least 2 frames, got {self.extend}")
        need(np.isfinite(self.turn), f"turn must be a finite number of degrees per second, got {self.turn}")
        need(self.graph_threshold is None or (np.isfinite(self.graph_threshold) and self.graph_threshold > 0.0),
             f"graph threshold must be a positive number, got {self.graph_threshold}")
        need(float(self.seed) == int(self.seed), f"seed must be a whole number, got {self.seed}")
        if self.path is not None:
            pts = np.asarray(self.path, dtype=np.float64)
            need(pts.ndim == 2 and pts.shape[1] == 3 and len(pts) >= 2 and bool(np.all(np.isfinite(pts))),
                 "a path must be at least two finite 3D points")
        if not self.extend:
            need(self.turn == 0.0 and self.path is None, "turn and path need extend (a motion graph bake)")
            need(not self.graph_clips, "graph clips need extend (a motion graph bake)")
        for bone, value in self.bone_weights.items():
            need(bool(np.isfinite(value) and 0.0 < value <= MAX_BUNDLE_VALUE),
                 f"weight of bone {bone!r} must be positive and at most {MAX_BUNDLE_VALUE:g}, got {value}")
            if bone_names is not None:
                need(bone in bone_names, f"bone weight given for unknown bone {bone!r}")

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "BakeSettings":
        """Settings from :meth:`as_dict`'s form, as a report stores them: a key that is
        absent (a setting that was not set) takes its default; an unknown one raises
        ``SettingsError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SettingsError(f"unknown bake settings: {', '.join(unknown)}")
        out = dict(values)
        c = dict(out.get("constraints") or {})
        unknown = sorted(set(c) - {f.name for f in fields(ConstraintSettings)})
        if unknown:
            raise SettingsError(f"unknown constraint settings: {', '.join(unknown)}")
        c["pushes"] = [Push(**dict(p, force=tuple(p["force"]))) for p in c.get("pushes", ())]
        c["contact_ranges"] = {bone: [tuple(span) for span in spans]
                               for bone, spans in (c.get("contact_ranges") or {}).items()}
        out["constraints"] = ConstraintSettings(**c)
        if out.get("path") is not None:
            out["path"] = [tuple(point) for point in out["path"]]
        return cls(**out)


@dataclass
class BakeResult:
    motion: Motion  # the result, one frame per time stamp
    dofs: np.ndarray  # (T, n) result DOFs
    time_stamps: np.ndarray  # (T,) time stamp of every output frame, in frames of the motion baked
    metrics: dict  # {"result"|"baseline"|"reference": {metric: value}}
    timings: dict  # seconds: "setup", "steps", "metrics"; "per_frame_ms"
    settings: dict
    dof_count: int
    # Frame of the input clip shown at each output frame (the nearest one).
    source_frames: np.ndarray | None = None
    # Motion graph bakes: the graph's size, the transitions used and the capture's own figures.
    motion_graph: dict | None = None
    # The worst frames of every track: {track: {metric: {"frames": [0-based output frames], "values": [...]}}}.
    worst_frames: dict | None = None
    # What the capture is: skeleton_kind, helper_bones, the ground used (mode, height in the
    # skeleton's space, note), and cuts / tracking_pops / tracking_loss in 0-based output frames.
    capture: dict | None = None
    # What the caller should tell the user about this bake (a push cut short, ...), one line each.
    notes: list[str] = field(default_factory=list)
    # Physics check: each track's residual force per output frame, body weights (empty: no check).
    residual: dict = field(default_factory=dict)


def dof_weights(skeleton: Skeleton, layout: DofLayout, settings: BakeSettings) -> np.ndarray:
    by_bone = np.full(skeleton.bone_count, float(settings.weight))
    for name, value in settings.bone_weights.items():
        by_bone[skeleton.index(name)] = value
    return by_bone[layout.bone_of_dof]


def online_parts(
    skeleton: Skeleton,
    motion: Motion,
    rot_bones,
    loc_bones,
    settings: BakeSettings,
    baseline: bool = True,
    breaks: Breaks | None = None,
    capture: CaptureInfo | None = None,
    constraints: ConstraintSettings | None = None,
) -> tuple[DofLayout, Provider, DiscreteBundles, list[OnlineStepper]]:
    """The online loop's pieces for ``motion`` (already validated settings): the DOF
    layout, the provider of the capture's DOFs, the bundles and the steppers.
    ``breaks``: the capture's jumps (``cuts.detect``): the provider never differentiates
    across them, and learns the bones whose DOFs jump (``provider.bone_jumps``).
    ``capture`` (``capture.analyse``) and ``constraints`` (those of ``motion``'s frames, by
    default ``settings.constraints``): with footskate clearing on, the smoothing keeps the
    legs of planted feet on the capture (``contacts.dragged_chains``).

    The steppers are the result's first (MPCM or baseline, per ``settings.mode``) and,
    with ``baseline`` in MPCM mode, the baseline last. The batch bake and the live
    preview (``live.LiveSession``) build from this one place.
    """
    layout = DofLayout.fit(motion, rot_bones, loc_bones)
    reference_dofs = layout.encode(motion)
    jumps = None
    if breaks is not None:
        popped = breaks.excused()
        popped[1:] |= popped[:-1]  # the frame a pop comes back on is part of it
        flips, steps = layout.bone_jumps(skeleton, motion, reference_dofs, popped, getattr(capture, "joins", None))
        # Asked to smooth, the bake smooths a limb's visible jump like the rest of the motion,
        # and a bone's quick glitch its joints hardly show (smoothing.flips_kept).
        jumps = flips_kept(flips, reference_dofs, motion.quats[:, layout.rot_bones]) if settings.smoothing \
            else merged_jumps(flips, steps)
    restarts = None if breaks is None else breaks.restarts()
    cuts = None if breaks is None else splits(breaks)  # what the smoothing never crosses
    strongest = strongest_hz(reference_dofs, motion.fps, _joint_jerk(skeleton, layout, motion, cuts, jumps),
                             cuts, jumps) if settings.smoothing else None
    provider = Provider(reference_dofs, motion.fps, speed_setting(settings), frames=int(settings.extend) or None,
                        restarts=restarts, bone_jumps=jumps, joins=getattr(capture, "joins", None),
                        smoothing=float(settings.smoothing), smoothing_splits=cuts, strongest_hz=strongest,
                        held=_held(skeleton, layout, motion, settings, reference_dofs, cuts, jumps, capture,
                                   constraints, strongest))
    dt = 1.0 / motion.fps
    bundles = discrete_bundles(dof_weights(skeleton, layout, settings), dt, BundleParams(settings.spring, settings.damping))
    steppers = []
    if settings.mode == "mpcm":
        matcher = Matcher(bundles, dt, settings.solver, int(settings.iterations), settings.velocity_weight)
        steppers.append(OnlineStepper(bundles, matcher, "mpcm"))
    if baseline or settings.mode == "baseline":
        steppers.append(OnlineStepper(bundles, None, "baseline"))
    return layout, provider, bundles, steppers


def _joint_jerk(skeleton: Skeleton, layout: DofLayout, motion: Motion, cuts: np.ndarray | None,
                jumps: dict | None) -> Callable[[np.ndarray], float]:
    """DOF values ``(F, n)`` -> the joints' second differences summed over points and
    frames, the jerk a viewer sees, FK ``FK_CHUNK`` frames at a time (a long take's points
    are never held). None straddles a cut or a bone's jump: the smoothing keeps those
    frames' jumps (and the capture either side of a bone's), whatever its strength."""
    frames = motion.frame_count
    kept = list(np.flatnonzero(cuts)) if cuts is not None else []
    keep = metrics.away_from_restarts(kept + sorted(jumps or {}), frames)

    def jerk(dofs: np.ndarray) -> float:
        poses = TrackPoses(layout, dofs, motion)
        total = 0.0
        for start in range(0, frames - 2, FK_CHUNK):  # chunks overlap by the two frames a difference spans
            pts = skeleton.points_of_frames(*skeleton.world_frames_soa(*poses.chunk_soa(start, start + FK_CHUNK + 2)))
            second = norm_last(pts[2:] - 2.0 * pts[1:-1] + pts[:-2]).sum(axis=1)
            total += float(second[keep[start:start + len(second)]].sum())
        return total

    return jerk


def _held(skeleton: Skeleton, layout: DofLayout, motion: Motion, settings: BakeSettings, reference_dofs: np.ndarray,
          cuts: np.ndarray | None, jumps: dict | None, capture: CaptureInfo | None,
          constraints: ConstraintSettings | None, strongest: float | None) -> list | None:
    """What the smoothing keeps on the capture: with footskate clearing, the legs of the
    plants the smoothing would drag (``contacts.dragged_chains``)."""
    c = settings.constraints if constraints is None else constraints
    if not settings.smoothing or not c.footskate or capture is None:
        return None
    excluded = contact_exclusions(skeleton, c.contacts, c.excluded_contacts, capture.helpers)
    try:
        found = capture_contacts(skeleton, motion, c.contacts, excluded, c.contact_ranges, capture.points)
    except ContactError:
        return None  # the environment reports it
    plain = smooth(reference_dofs, float(settings.smoothing), motion.fps, cuts, jumps, strongest=strongest)
    return dragged_chains(skeleton, layout, motion, plain, found, CHAIN_LEVELS, capture.points)


def merged_jumps(a: dict, b: dict) -> dict:
    """Two ``{frame: (n,) bool}`` maps as one."""
    out = {f: m.copy() for f, m in a.items()}
    for f, m in b.items():
        out[f] = out[f] | m if f in out else m
    return out


def discrete_bundles(weights: np.ndarray, dt: float, params: BundleParams) -> DiscreteBundles:
    """The discretised bundles; ``SettingsError`` if they cannot be computed or are not finite
    (a combination of weight, spring and damping the Riccati equation cannot solve)."""
    why = "they are not finite"
    try:
        bundles = DiscreteBundles.build(weights, dt, params)
    except (np.linalg.LinAlgError, ValueError) as exc:
        bundles, why = None, str(exc).rstrip(".") or type(exc).__name__
    if bundles is None or not all(np.all(np.isfinite(a)) for a in (bundles.phi, bundles.gamma, bundles.force)):
        raise SettingsError(f"the bundles of weights from {float(np.min(weights)):g} to {float(np.max(weights)):g}, spring "
                            f"{params.spring:g} and damping {params.damping:g} at {1.0 / dt:g} fps cannot be "
                            f"computed ({why}); use values nearer the defaults (weight 4, spring 1, damping 0.3)")
    return bundles


def speed_setting(settings: BakeSettings):
    """The constant speed, or the speed curve (one speed per output frame) if there is one."""
    return settings.speed if settings.speed_curve is None else np.asarray(settings.speed_curve, dtype=np.float64)


def make_environment(
    skeleton: Skeleton,
    layout: DofLayout,
    motion: Motion,
    constraints: ConstraintSettings,
    obstacles: list | None,
    weights: np.ndarray,
    capture: CaptureInfo | None = None,
) -> Environment:
    """The environment of the online loop; constraints that do not fit raise ``SettingsError``."""
    try:
        obstacle_set = None
        if obstacles:
            from .obstacles import ObstacleSet  # built only when there are obstacles

            obstacle_set = ObstacleSet(obstacles)
        return Environment(skeleton, layout, motion, constraints, obstacle_set, weights, capture)
    except (ConstraintError, ContactError) as exc:
        raise SettingsError(str(exc)) from None


def bake_iter(
    skeleton: Skeleton,
    motion: Motion,
    rot_bones,
    loc_bones,
    settings: BakeSettings,
    obstacles: list | None = None,
    graph_clips: list[tuple[str, Motion]] | None = None,
) -> Generator[float, None, BakeResult]:
    """Bake ``motion``; yields progress in [0, 1), returns a ``BakeResult``.

    ``obstacles`` are ``obstacles.MeshObstacle`` in the skeleton's space. ``graph_clips``:
    ``(name, motion)`` of more clips of ``skeleton`` (its bone order) that join the motion
    graph of an ``extend`` bake; their names are recorded in ``settings.graph_clips``.
    """
    if graph_clips:
        settings = replace(settings, graph_clips=[name for name, _ in graph_clips])
    settings.validate(skeleton.names)
    check_graph_clips(skeleton, graph_clips or [])
    t0 = time.perf_counter()
    source, graph, walk, constraint_settings = motion, None, None, settings.constraints
    if settings.extend:
        graph, walk = extend_walk(skeleton, [motion] + [m for _, m in graph_clips or []], rot_bones, loc_bones, settings)
        motion = walk.motion  # the plain motion graph's walk is what the bake now plays
        constraint_settings = walk_constraints(settings.constraints, walk.frames)
        # The analysis is the capture's (its clips'), as the walk plays it: only a real cut
        # of the capture restarts the bundles; a transition is a jump they smooth.
        info = walk_capture(skeleton, graph, walk)
    else:
        info = analyse(skeleton, motion)  # body bones, kind, jumps and floor of the capture
    restarts = info.breaks.restarts()
    layout, provider, bundles, steppers = online_parts(skeleton, motion, rot_bones, loc_bones, settings,
                                                       breaks=info.breaks, capture=info, constraints=constraint_settings)
    env = None
    if constraint_settings.active or obstacles:
        env = make_environment(skeleton, layout, motion, constraint_settings, obstacles, bundles.weights, info)
        env.collide_per_frame = False  # the result is cleared of the obstacles after the loop: Environment.clear
    t1 = time.perf_counter()
    seen = [0.0]  # the loop's progress so far (the metrics' progress holds at least there)
    if env is None or not env.answers_bundles:
        stamps = provider.time_stamps()
        obs = provider.observe(stamps)  # (T, 2, n)
        cut_frames = crossed(stamps, restarts)
        jumps = bone_jump_frames(stamps, provider.bone_jumps)
        if env is not None:  # the corrections depend on the capture alone: all frames first
            own = not settings.smoothing and len(stamps) == motion.frame_count and \
                np.array_equal(stamps, np.arange(len(stamps)))
            anew = _anew(cut_frames, stamps, info)
            for done in env.corrections(stamps, obs, anew, own_frames=own, central=True):
                seen[0] = 0.4 * min(done, (len(stamps) - 1) / len(stamps))
                yield seen[0]
            if steppers[0].linear:
                # The result's bundles over the whole take, as _run steps them: the planted
                # points are held in what they reach, not only in what they are shown.
                def respond(observed: np.ndarray) -> np.ndarray:
                    return _finish(steppers[0].track(observed, cut_frames, jumps))
                for done in env.settle(stamps, obs, respond, anew):
                    seen[0] = 0.4 + 0.1 * min(done, (len(stamps) - 1) / len(stamps))
                    yield seen[0]
        steps = _run(steppers, obs, cut_frames, jumps)
        clearing = env is not None and env.clearance is not None
        tracks = yield from (_scaled(steps, 0.0, 1.0, seen) if env is None else
                             _scaled(steps, 0.5, 0.4 if clearing else 0.5, seen))
        if clearing:
            yield from _cleared(env, tracks[0], anew, seen)
    else:
        clearing = env.clearance is not None
        stamps, obs, tracks = yield from _scaled(_run_constrained(steppers, provider, env, restarts,
                                                                  getattr(info, "joins", None)),
                                                 0.0, 0.9 if clearing else 1.0, seen)
        cut_frames = crossed(stamps, restarts)  # the output frames where the loop restarted
        if clearing:
            yield from _cleared(env, tracks[0], cut_frames, seen)
    frames = len(stamps)
    notes = [] if env is None else push_notes(env, stamps, provider)
    t2 = time.perf_counter()
    # The reference is the capture at the time stamps, before any smoothing or constraint
    # correction: the capture itself where the stamps are its frames (no copy of a long take).
    same_frames = frames == motion.frame_count and np.array_equal(stamps, np.arange(frames))
    reference = provider.capture if same_frames else provider.capture_at(stamps)
    del obs  # the observations (positions and velocities) are done with: a long take needs the memory
    provider.done_observing()
    # A diverged result must never reach a file: refuse it before decoding or scoring it.
    check_diverged(tracks[0], reference, settings)
    named = {"result": tracks[0], "baseline": tracks[-1], "reference": reference}
    # The metrics are whole-take array work; yielding between their stages lets a
    # modal caller redraw (and see a cancel) between them. Progress holds at the loop's last.
    last_fraction = max(0.99, (frames - 1) / frames, seen[0])  # the loop's last stays below 1
    yield last_fraction
    # The metrics decode the tracks a chunk at a time where they measure them; the result
    # is decoded whole once they are done (it is written out). In baseline mode the result
    # is the baseline; where the stamps are the capture's frames, the reference poses are its own.
    # (A short take's result is decoded whole at once: it is measured and written.)
    poses = {"result": TrackPoses(layout, tracks[0], motion) if frames > FK_CHUNK else layout.decode(tracks[0], motion)}
    poses["baseline"] = TrackPoses(layout, tracks[-1], motion) if len(steppers) > 1 else poses["result"]
    poses["reference"] = motion if same_frames else TrackPoses(layout, reference, motion)
    yield last_fraction
    figures: dict[str, dict] = {}
    constrained: dict[str, dict] = {}  # the constraint figures, from the same joint positions
    per_frame: dict[str, dict[str, np.ndarray]] = {}

    def constraint_figures(name: str, pts: np.ndarray) -> None:
        constrained[name] = track_constraint_figures(env, poses[name], pts, stamps, per_frame.setdefault(name, {}))

    # Without baseline_joints (and with a baseline of its own), the baseline is measured on its DOFs alone.
    dofs_only = () if settings.baseline_joints or len(steppers) == 1 else ("baseline",)
    scores, points = evaluate(skeleton, poses, named, reference, figures, cut_frames, keep_points=graph is not None,
                              reference_points=info.points if same_frames else None,
                              on_points=None if env is None else constraint_figures, dofs_only=dofs_only)
    if env is not None:
        yield last_fraction
        for name, values in constrained.items():
            scores[name].update(values)
        for name, series in per_frame.items():  # ground and obstacle depths, from frame 0
            figures[name].update({metric: (depths, 0) for metric, depths in series.items()})
        scores["result"]["recovery_frames"] = env.recovery_frames()
        scores["baseline"]["recovery_frames"] = env.recovery_frames(baseline=len(steppers) > 1)
    # Physics check: the residual force of every track, on the bake's ground or the capture's floor.
    yield last_fraction
    check = physics.check_tracks(skeleton, {name: pose for name, pose in poses.items() if name not in dofs_only},
                                 info.helpers, info.floor() if env is None or env.ground is None
                                 else env.ground, constraint_settings.contacts, constraint_settings.excluded_contacts,
                                 cut_frames) if settings.physics else physics.OFF
    for name, values in check.metrics.items():
        scores[name]["physics"] = values
    nearest = provider.nearest_frames(stamps)
    graph_info = None
    if graph is not None:
        yield last_fraction
        graph_info = _graph_report(skeleton, layout, graph, walk, source, poses, points, figures, stamps, scores,
                                   settings)
        nearest = walk.frames[nearest]
    worst = metrics.worst_report(figures)
    capture = dict(info.report(skeleton), **_output_breaks(info, stamps), ground={
        "mode": constraint_settings.ground,
        "height": None if env is None or env.ground is None else float(env.ground),
        "note": "" if env is None else env.ground_note,
    }, physics=check.about)
    baked = poses["result"] if isinstance(poses["result"], Motion) else layout.decode(tracks[0], motion)
    t3 = time.perf_counter()
    return BakeResult(
        motion=baked,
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
        source_frames=nearest,
        motion_graph=graph_info,
        worst_frames=worst,
        capture=capture,
        notes=notes,
        residual=check.residual,
    )


def push_notes(env: Environment, stamps: np.ndarray, provider: Provider) -> list[str]:
    """What the user should know about the pushes of a bake with output time stamps
    ``stamps``: a push that starts after the last output frame, or that the end cuts
    short, and how much of the capture a wait for recovery left unplayed."""
    frames, out = len(stamps), []
    for k, push in enumerate(env.pushes, 1):
        what = f"push {k} on {env.sk.names[push.bone]!r} (0-based output frame {push.start}, {push.frames} frames)"
        if push.start >= frames:
            out.append(f"{what} starts after the last output frame {frames - 1}: it never acts")
        elif push.start + push.frames > frames:
            out.append(f"{what} is cut short by the end of the output: it acts for {frames - push.start} frames")
    # The wait is measured against the free loop's last time stamp (at --speed other than 1
    # it need not be the capture's last frame); without a push nothing waits.
    free_end = float(provider.time_stamps()[-1])
    left = free_end - float(stamps[-1])
    if env.pushes and left > 1e-6:
        out.append(f"the wait for the pushed body to recover held the capture's clock: the output keeps its "
                   f"{frames} frames and ends at capture frame {stamps[-1]:.1f} of {provider.end:.0f}, "
                   f"{left:.1f} frames before it would have without the push")
    return out


_NOTE_FRAMES = (  # the frame numbers of push_notes' texts, and how a numbering from a first frame says them
    (re.compile(r"\(0-based output frame (-?\d+), "), "(frame {0}, "),
    (re.compile(r"the last output frame (-?\d+):"), "the last frame {0}:"),
    (re.compile(r"ends at capture frame (-?\d+(?:\.\d+)?) of (-?\d+)"), "ends at capture frame {0} of {1}"),
)


def notes_from_frame(notes: list[str], first_frame: int) -> list[str]:
    """``push_notes``' texts with their frames numbered from ``first_frame`` (a baked action's
    first frame: the scene frames a user typed) instead of 0-based output frames."""
    def shifted(template):
        def number(match):
            values = [float(g) + first_frame for g in match.groups()]
            return template.format(*(f"{v:.1f}" if "." in g else f"{int(v)}"
                                     for v, g in zip(values, match.groups())))
        return number

    out = []
    for note in notes:
        for pattern, template in _NOTE_FRAMES:
            note = pattern.sub(shifted(template), note)
        out.append(note)
    return out


def check_graph_clips(skeleton: Skeleton, clips: list[tuple[str, Motion]]) -> None:
    """Every extra graph clip is a motion of ``skeleton``'s bones."""
    for name, clip in clips:
        if clip.quats.shape[1:] != (skeleton.bone_count, 4) or clip.locs.shape[1:] != (skeleton.bone_count, 3):
            raise SettingsError(f"graph clip {name!r} is not a motion of this skeleton's "
                                f"{skeleton.bone_count} bones")


def extend_walk(skeleton: Skeleton, clips: list[Motion], rot_bones, loc_bones, settings: BakeSettings,
            render: bool = True):
    """The motion graph of the capture (``clips[0]``) and any extra clips, and a walk through
    it long enough for ``extend`` output frames (``render=False``: not rendered, see
    ``motion_graph.synthesize``)."""
    from .motion_graph import MotionGraphError, build, synthesize

    motion = clips[0]
    try:
        graph = build(skeleton, clips, loc_bones, settings.graph_threshold)
    except MotionGraphError as exc:
        raise SettingsError(str(exc)) from None
    if graph.root not in set(int(b) for b in np.asarray(rot_bones).reshape(-1)):
        raise SettingsError(f"the travelling root {skeleton.names[graph.root]!r} has no animated rotation, "
                            "so the motion graph cannot turn it")
    frames = int(settings.extend)
    steps = frame_steps(speed_setting(settings), frames)
    stamps = np.concatenate(([0.0], np.cumsum(steps)))
    count = max(2, int(np.ceil(stamps[-1] - 1e-9)) + 1)
    # When each walk frame is shown: the time warp's inverse (frames past the end keep the last speed).
    k = np.arange(count, dtype=np.float64)
    seconds = np.interp(k, stamps, np.arange(frames) / motion.fps)
    past = k > stamps[-1]
    seconds[past] = (frames - 1) / motion.fps + (k[past] - stamps[-1]) / (steps[-1] * motion.fps)
    try:
        walk = synthesize(graph, count, seed=int(settings.seed), turn_rate=np.radians(settings.turn),
                          path=None if settings.path is None else np.asarray(settings.path, dtype=np.float64),
                          seconds=seconds, render=render)
    except MotionGraphError as exc:
        raise SettingsError(str(exc)) from None
    return graph, walk


def walk_capture(skeleton: Skeleton, graph, walk) -> CaptureInfo:
    """The capture analysis of the clips of ``graph`` as ``walk`` (``motion_graph.Synthesis``,
    rendered) plays them (:meth:`capture.CaptureInfo.played`); the floor is the clips' over
    the frames a walk can visit (the graph's component)."""
    clips = analyse(skeleton, graph.motion, graph.clip_starts)
    return clips.played(walk.frames, walk.motion, skeleton, reachable=graph.component)


def walk_constraints(constraints: ConstraintSettings, frames: np.ndarray) -> ConstraintSettings:
    """``constraints`` with contact frame ranges (frames of the capture) moved onto the walk's frames."""
    if not constraints.contact_ranges:
        return constraints
    ranges = {}
    for bone, spans in constraints.contact_ranges.items():
        held = np.zeros(len(frames), dtype=bool)
        for a, b in spans:
            held |= (frames >= a) & (frames <= b)
        ranges[bone] = [(start, stop - 1) for start, stop in true_runs(held)]
    return replace(constraints, contact_ranges=ranges)


TRANSITION_SECONDS = 0.1  # output frames this close to a transition count as "at" it


def transition_half_width(fps: float) -> int:
    """Frames either side of a transition that count as "at" it (at least 2)."""
    return max(2, int(round(TRANSITION_SECONDS * fps)))


def _graph_report(skeleton, layout, graph, walk, source, poses, points, per_frame, stamps, scores,
                  settings: BakeSettings) -> dict:
    """Graph size, transitions used (with their output frames) and the figures a motion graph
    bake is judged by; the per-track figures are added to ``scores``, the capture's returned.

    ``points`` and ``per_frame`` are the joint positions and per-frame figures ``evaluate`` made."""
    from .motion_graph import heading_rate

    fps, size, root = source.fps, skeleton.size(), graph.root
    frames = len(stamps)
    used = []
    names = [settings.clip_name] + list(settings.graph_clips)
    for t in walk.transitions:
        # The first output frame that shows any of the frame jumped to.
        out = int(np.searchsorted(stamps, t["frame"] - 1 + 1e-9, side="right"))
        if out < frames:
            ends = graph.clip_of(np.array([t["from"], t["to"]]))
            used.append(dict(t, output_frame=out, from_clip=names[ends[0]], to_clip=names[ends[1]]))
    near = np.zeros(frames, dtype=bool)
    half = transition_half_width(fps)
    for t in used:
        near[max(0, t["output_frame"] - half):t["output_frame"] + half + 1] = True
    near = near[1:-1]  # the per-frame discontinuity of frame t sits at index t - 1

    def figures(motion: Motion, pts: np.ndarray) -> dict:
        steps = norm_last(np.diff(pts, axis=0))
        ground = np.delete(pts[:, root], skeleton.up_axis, axis=1)
        seconds = max(len(pts) - 1, 1) / fps
        return {
            "max_joint_step": float(steps.max()) if steps.size else 0.0,  # body sizes per frame
            "travel_per_second": float(np.linalg.norm(np.diff(ground, axis=0), axis=1).sum() / seconds),
            "heading_rate": heading_rate(graph, motion),  # degrees per second
        }

    for name in scores:
        per = per_frame[name]["discontinuity"][0]
        pick = near[:len(per)]
        if name not in points:  # measured on its DOFs alone (evaluate's dofs_only)
            scores[name]["transition_discontinuity"] = float(per[pick].mean()) if pick.any() else 0.0
            continue
        pose, pts = poses[name], points[name]
        fig = figures(pose.motion() if isinstance(pose, TrackPoses) else pose, pts)
        per_pos = per_frame[name]["position_discontinuity"][0]
        fig["transition_discontinuity"] = float(per[pick].mean()) if pick.any() else 0.0
        fig["transition_position_discontinuity"] = float(per_pos[pick].mean()) if pick.any() else 0.0
        scores[name].update(fig)
    pts = skeleton.points(source.quats, source.locs) / size
    capture = figures(source, pts)
    capture["discontinuity"] = metrics.discontinuity(layout.encode(source))
    capture["position_discontinuity"] = metrics.discontinuity(pts)
    return dict(graph.summary(), clip_names=names, output_frames=frames, transitions_used=used, capture=capture)


def _anew(cut_frames: np.ndarray, stamps: np.ndarray, info: CaptureInfo) -> np.ndarray:
    """The output frames where the environment's corrections start again: the cuts, and the
    transitions of a motion graph's walk (``PlayedCapture.joins``): a planted foot's anchor
    from before a transition would hold the foot where the other clip had it, and on a loop
    the body would drift by that much at every pass; the bundles smooth the new anchor in."""
    joins = getattr(info, "joins", None)
    return cut_frames if joins is None else cut_frames | crossed(stamps, joins)


def crossed(stamps: np.ndarray, restarts: np.ndarray) -> np.ndarray:
    """``(T,)`` bool: output frames whose time stamp passed a restart frame since the
    previous one (at speed 1, the restart frames themselves); never the first."""
    count = np.concatenate(([0], np.cumsum(restarts)))  # count[k]: restarts before frame k
    passed = count[np.minimum(np.floor(np.asarray(stamps) + 1e-9).astype(np.int64) + 1, len(restarts))]
    out = np.zeros(len(stamps), dtype=bool)
    out[1:] = passed[1:] > passed[:-1]
    return out


def _output_breaks(info: CaptureInfo, stamps: np.ndarray) -> dict:
    """The capture's cuts, pops and tracking loss as 0-based output frames (the first
    output frame at or after each capture frame; the same at speed 1)."""
    def out(frame: int) -> int:
        return int(min(np.searchsorted(stamps, frame - 1e-9), len(stamps) - 1))

    b = info.breaks
    return {"cuts": [out(c) for c in b.cuts],
            "tracking_pops": [[out(a), out(z)] for a, z in b.pops],
            "tracking_loss": [[out(a), out(z)] for a, z in b.lost]}


def _passed(jumps: dict, before: float, now: float) -> np.ndarray | None:
    """The DOFs of ``jumps`` (``{frame: (n,) bool}``) whose frame the time stamp passed
    going from ``before`` to ``now``; None if none."""
    masks = [jumps[f] for f in range(int(before + 1e-9) + 1, int(now + 1e-9) + 1) if f in jumps]
    return None if not masks else np.any(masks, axis=0)


def bone_jump_frames(stamps: np.ndarray, jumps: dict) -> dict[int, np.ndarray]:
    """``{output frame: (n,) bool}``: the DOFs of bones that jump (``provider.bone_jumps``)
    at each output frame of the (non-decreasing) time stamps ``stamps``: the first whose
    time stamp reaches the jump's frame, as :func:`_passed` finds it frame by frame."""
    reached = np.floor(np.asarray(stamps) + 1e-9).astype(np.int64)
    out: dict[int, np.ndarray] = {}
    for frame, mask in jumps.items():  # a handful per take
        t = int(np.searchsorted(reached, frame, side="left"))
        if 0 < t < len(reached):
            out[t] = out[t] | mask if t in out else mask
    return out


def _finish(steps: Generator):
    """What the generator ``steps`` returns, its progress left unread."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def _cleared(env: Environment, track: np.ndarray, restarts: np.ndarray, seen: list[float]) -> Generator:
    """The result's positions ``track`` out of the obstacles, in place (``Environment.clear``:
    the least joint motion, only where it must), as the last tenth of the loop's progress."""
    for done in env.clear(track, restarts):
        seen[0] = 0.9 + 0.09 * done
        yield seen[0]


def _scaled(steps: Generator, start: float, share: float, seen: list[float] | None = None) -> Generator:
    """``steps``' progress mapped to ``start + share * fraction`` (the latest also put in
    ``seen[0]``); returns what it returns."""
    while True:
        try:
            fraction = next(steps)
        except StopIteration as stop:
            return stop.value
        value = start + share * fraction
        if seen is not None:
            seen[0] = value
        yield value


def _run(steppers: list[OnlineStepper], obs: np.ndarray, restart: np.ndarray | None = None,
         jumps: dict | None = None) -> Generator[float, None, np.ndarray]:
    """Step every stepper through precomputed observations; returns ``S`` tracks of ``(T, n)`` positions.
    At the output frames ``restart`` marks, the steppers start again on the observation;
    at those of ``jumps`` (``{frame: (n,) bool}``), only the DOFs of the bones that jump do."""
    frames = len(obs)
    if all(stepper.linear for stepper in steppers):  # the default: the whole take at once
        # One array per stepper: the result keeps its own track, not the baseline's with it.
        out = []
        for k, stepper in enumerate(steppers):
            out.append((yield from _scaled(stepper.track(obs, restart, jumps), k / len(steppers), 1 / len(steppers))))
        return out
    tracks = np.empty((len(steppers), frames, obs.shape[-1]))
    for k, stepper in enumerate(steppers):
        stepper.reset(obs[0])
        tracks[k, 0] = obs[0, 0]
    chunk = max(1, frames // PROGRESS_STEPS)
    for t in range(1, frames):
        now, target = obs[t - 1], obs[t]
        if restart is not None and restart[t]:
            for k, stepper in enumerate(steppers):
                stepper.reset(target)
                tracks[k, t] = target[0]
            continue
        switch = jumps.get(t) if jumps else None
        for k, stepper in enumerate(steppers):
            tracks[k, t] = stepper.step(now, target)[0]
            if switch is not None:
                stepper.reset(target, switch)
                tracks[k, t] = stepper.state[0]
        if t % chunk == 0:
            yield t / frames
    return tracks


def _observed(provider: Provider, xi: float, rate: float) -> np.ndarray:
    """The observation ``(2, n)`` at time stamp ``xi`` while the clock runs at ``rate`` of
    its speed (``Environment.rate``): a clock that waits plays the capture that much
    slower, so its velocity is the capture's times ``rate`` (still, at a standstill), and
    the bundles are not asked to hold a pose and move on at once."""
    seen = provider.observe(xi)
    if rate < 1.0:
        seen[1] *= rate
    return seen


def _run_constrained(
    steppers: list[OnlineStepper], provider: Provider, env: Environment, restarts: np.ndarray | None = None,
    joins: np.ndarray | None = None,
) -> Generator[float, None, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The online loop with the environment: the time stamp advances frame by frame
    (waiting while a pushed chain recovers), the observation is corrected for the
    constraints and the environmental forces act on the bundles. Where the time stamp
    passes one of ``restarts`` (a cut), corrections and steppers start again there; where
    it passes one of ``joins`` (a motion graph's transition, see :func:`_anew`), only the
    corrections do."""
    last = provider.last
    # Exactly the free loop's frame count (the input's, or --extend's): a wait for a
    # pushed chain delays the time stamp, so it ends short of the capture's end instead
    # of padding the output; a push past the end never starts (``push_notes`` says so).
    frames = len(provider.time_stamps())
    xi, t = 0.0, 0
    count = None if restarts is None or not restarts.any() else np.concatenate(([0], np.cumsum(restarts)))
    joined = None if joins is None or not joins.any() else np.concatenate(([0], np.cumsum(joins)))
    now = env.target(0, xi, provider.observe(xi))
    for stepper in steppers:
        stepper.reset(now)
    # Filled in place: lists of per-frame arrays would hold every frame twice on a long take.
    stamps, obs = np.zeros(frames), np.empty((frames,) + now.shape)
    tracks = np.empty((len(steppers), frames, now.shape[-1]))
    obs[0], tracks[:, 0] = now, now[0]
    chunk = max(1, frames // PROGRESS_STEPS)
    # The same time stamps as the free loop (0, speed, 2 speed, ... up to the last
    # frame played), behind it only where a push made the time stamp wait.
    while t < frames - 1:
        t += 1
        rate = env.rate(t, steppers[0].perturbation, steppers[0].bundles.phi)
        if len(steppers) > 1:
            env.watch_baseline(t, steppers[-1].perturbation, steppers[-1].bundles.phi)
        before, xi = xi, min(xi + provider.step_speed(t) * rate, last)
        stamps[t] = xi
        if count is not None and count[int(xi + 1e-9) + 1] > count[int(before + 1e-9) + 1]:
            env.reset()  # anchors, lifts and offsets from before a cut mean nothing after it
            now = obs[t] = env.target(t, xi, _observed(provider, xi, rate))
            for stepper in steppers:
                stepper.reset(now)
            tracks[:, t] = now[0]
            continue
        if joined is not None and joined[int(xi + 1e-9) + 1] > joined[int(before + 1e-9) + 1]:
            env.reset()  # a transition: the corrections start again, the bundles smooth the jump
        target = obs[t] = env.target(t, xi, _observed(provider, xi, rate))
        lags = [s.lag(now, target) for s in steppers] if env.collide_per_frame else None  # collisions only
        forces = env.forces(t, [s.perturbation for s in steppers], lags)
        switch = _passed(provider.bone_jumps, before, xi) if provider.bone_jumps else None
        for k, stepper in enumerate(steppers):
            stepper.step(now, target, forces[k])
            if switch is not None:
                stepper.reset(target, switch)
            tracks[k, t] = stepper.state[0]
        now = target
        if t % chunk == 0:
            yield min(t / frames, 0.99)
    return stamps, obs, tracks


def evaluate(
    skeleton: Skeleton,
    poses: dict,
    tracks: dict[str, np.ndarray],
    reference: np.ndarray,
    figures: dict | None = None,
    restarts: np.ndarray | None = None,
    keep_points: bool = True,
    reference_points: np.ndarray | None = None,
    on_points: Callable[[str, np.ndarray], None] | None = None,
    dofs_only: tuple[str, ...] = (),
) -> tuple[dict[str, dict[str, float]], dict[str, np.ndarray]]:
    """Discontinuity and delay of each DOF track, on DOFs and on joint positions.

    ``poses`` holds each track's poses: a :class:`Motion`, or a :class:`TrackPoses`
    decoded chunk by chunk. ``restarts``: ``(F,)`` bool, output frames where the capture
    jumps (a cut): the ``jerk_ratio`` leaves out the second differences that straddle one.

    The tracks are measured one at a time against the reference, so a long take holds
    the joint positions of two tracks at most. Also returns each track's joint positions
    ``(F, P, 3)`` in body sizes, for the other reports to reuse (with ``keep_points``;
    else ``{}``). The scores are means of the per-frame figures
    (``metrics.track_figures``), which are put in ``figures`` if it is given (for the
    worst-frame report). ``reference_points``: the reference's joint positions in body
    sizes if known (``CaptureInfo.points``: no second FK of the capture); ``on_points``:
    called with each track's name and joint positions, for more figures from them.
    ``dofs_only``: tracks measured on their DOFs alone (discontinuity and delay): no
    joint positions, so none of the figures from them and no ``on_points`` call; the
    other tracks' figures are the same as without it.
    """
    fps = poses["reference"].fps
    frames = len(reference)
    size = skeleton.size()

    def joints_of(pose) -> np.ndarray:
        pts = skeleton.points_of(pose)
        pts /= size
        return pts

    ref_points = joints_of(poses["reference"]) if reference_points is None else reference_points
    ref_flat = ref_points.reshape(frames, -1)
    per_frame: dict[str, dict] = {}
    kept: dict[str, np.ndarray] = {}
    measured: dict[int, np.ndarray] = {}  # the points of a pose two tracks share (baseline mode)
    moving = [name for name in tracks if name != "reference"]
    jointed = [name for name in moving if name not in dofs_only]
    # The DOF tracks are all in memory: one call shares the reference's spectrum.
    lag_dofs = dict(zip(moving, metrics.delays([tracks[name] for name in moving], reference)))
    lag_points = {}
    # A short take (or one whose points are kept anyway) holds every track's points at
    # once, so one delay call measures all their joints; a long one measures a track at
    # a time and holds two tracks' points at most.
    together = keep_points or frames <= FK_CHUNK
    if together:
        for name in jointed:
            if id(poses[name]) not in measured:
                measured[id(poses[name])] = joints_of(poses[name])
        lag_points = dict(zip(jointed, metrics.delays(
            [measured[id(poses[name])].reshape(frames, -1) for name in jointed], ref_flat)))
    for name, track in tracks.items():
        if name in dofs_only:
            per_frame[name] = metrics.track_figures(track, None, None)
            continue
        pose = poses[name]
        if name == "reference":
            pts = ref_points
        else:
            pts = measured.get(id(pose))
            if pts is None:
                measured.clear()  # the last track's points are done with: two tracks' at most
                pts = measured[id(pose)] = joints_of(pose)
            if not together:  # the reference is its own zero-delay alignment; the others are measured against it
                lag_points[name] = metrics.delays([pts.reshape(frames, -1)], ref_flat)[0]
        per_frame[name] = metrics.track_figures(track, pts, None if name == "reference" else ref_points)
        if on_points is not None:
            on_points(name, pts)
        if keep_points:
            kept[name] = pts
    if figures is not None:
        figures.update(per_frame)

    def mean(values: np.ndarray) -> float:
        return float(values.mean()) if len(values) else 0.0

    out: dict[str, dict[str, float]] = {}
    for name in tracks:
        lag_dof = lag_dofs.get(name, 0.0)
        figure = per_frame[name]
        out[name] = {
            "discontinuity": mean(figure["discontinuity"][0]),
            "delay_frames": lag_dof,
            "delay_seconds": lag_dof / fps,
        }
        if name in dofs_only:
            continue
        lag_pos = lag_points.get(name, 0.0)
        error = figure["position_error"][0] if "position_error" in figure else np.zeros(1)
        out[name].update({
            "position_discontinuity": mean(figure["position_discontinuity"][0]),
            "position_delay_frames": lag_pos,
            "position_delay_seconds": lag_pos / fps,
            "position_error": float(np.sqrt(np.mean(error * error))),  # RMS over frames and joints
        })
    # Smoothness against the capture's own: the joints' second difference (what a viewer
    # sees as jitter) as a fraction of the capture's; with position_error (the deviation,
    # body sizes) and position_delay_frames (the lag) it places a bake on the trade-off.
    keep = metrics.away_from_restarts(np.flatnonzero(restarts[:frames]) if restarts is not None else [], frames)
    own = mean(per_frame["reference"]["position_discontinuity"][0][keep])
    for name in tracks:
        if name in dofs_only:
            continue
        mine = mean(per_frame[name]["position_discontinuity"][0][keep])
        out[name]["jerk_ratio"] = mine / own if own > 0.0 else 1.0
    return out, kept


def bake(
    skeleton: Skeleton, motion: Motion, rot_bones, loc_bones, settings: BakeSettings, obstacles: list | None = None,
    graph_clips: list[tuple[str, Motion]] | None = None,
) -> BakeResult:
    """Run ``bake_iter`` to completion."""
    gen = bake_iter(skeleton, motion, rot_bones, loc_bones, settings, obstacles, graph_clips)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            return stop.value
