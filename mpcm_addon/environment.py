"""Environmental constraints inside the per-frame loop (paper IV-D, eqs. 15-17).

Two mechanisms act together each frame:

* **Forces** enter the bundle dynamics (``x' = C x + D x_d + b f_env``): user pushes,
  and the footskate force from a planted contact's drift. Cartesian forces become DOF
  forces through a weighted Jacobian transpose (``kinematics.PoseKinematics.falloff``:
  joints nearer the root move less). The matchers do not see these forces, so a push
  deflects the bundles and they recover with their own dynamics while the time stamp
  waits.
* **Exact corrections** of the observation the matchers track: the ground lifts the
  root so no point is below it, and a planted contact pins its point (the root follows
  the planted feet, a damped IK step on the leg removes what is left). Forces alone
  leave visible slide, because the matchers pull the bundles back toward the capture
  within a few frames; correcting what they track removes it without fighting them.
  Corrections are warm-started frame to frame and released smoothly.

Obstacles are kept out of the result itself, after the loop (:meth:`Environment.clear`,
``clearance``): the least motion of the joints that takes every collision ball out,
where and as much as a contact needs, eased in before it and out after it. That exact
correction is what bounds eq. 15-17's reaction (stiffness from depth, along the normal):
a reaction the bundles answer a frame or two late overshoots, and a limb pushed back
and forth by it took the whole body, root included, with it. The frame-by-frame
interface (:meth:`target`, :meth:`forces`) still answers obstacles where nothing can
wait for the whole take (the live preview, :attr:`collide_per_frame`): the depth left
after the correction is what the reaction answers.

Nothing moves the root for good: its horizontal offset returns to the capture's path
with ``ROOT_RETURN_SECONDS`` (planted legs absorb the return, so the feet stay put), so
drift from planted feet stays bounded over a walk.

Where the corrections are computed for the whole take before the bundles run (no pushes),
the bake also knows what the bundles will make of them: their velocities are central
differences, as the capture's are (``corrections`` with ``central``), and the planted
legs' targets are settled so that what the bundles reach, not only what they are
shown, holds the planted points (``settle``).
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
from dataclasses import dataclass

import numpy as np
from scipy.linalg import get_lapack_funcs

from .capture import CaptureInfo, analyse
from .clearance import Clearance, CollisionBalls
from .constraints import ConstraintSettings
from .contacts import Contacts, capture_points, contact_bones, contact_exclusions, detect, point_index, posed_size
from .dofs import DofLayout
from .kinematics import PoseKinematics
from .skeleton import FK_CHUNK, Motion, Skeleton
from .smoothing import smooth

CHAIN_LEVELS = 4  # IK moves at most this many joints above a constrained bone
RELEASE_SECONDS = 0.15  # corrections fade with this time constant once not needed
ROOT_RETURN_SECONDS = 0.25  # the root's horizontal offset returns to the capture's path this fast
COLLISION_PASSES = 3  # IK steps per frame at most while a ball is inside an obstacle (or a plant is off)
PLANT_TOLERANCE = 0.002  # body sizes: a planted point this near its anchor needs no second IK step
DAMPING = 0.01  # IK damping, body sizes
COLLISION_HZ, FOOTSKATE_HZ = 7.5, 4.0  # stiffness of the reaction forces
# The footskate reaction is computed from the bundles' perturbation at one frame and held
# over the next: a spring of angular frequency w is stable so only while w * dt stays
# small (with its critical damping, 2 w dt is the velocity's gain per frame). Above this
# the 4 Hz spring on a 30 fps take overshoots more every frame and a pushed bake runs away.
STABLE_STEP = 0.25  # the largest w * dt of the footskate spring
MAX_WAIT_SECONDS = 10.0  # a push that never recovers stops holding the time stamp
LIFT_SECONDS = 0.2  # a planned ground lift rises (and falls) over this long: no pop
ROOT_PATH_SMOOTHING = 1.0  # strength (smoothing.smooth) of the zero-phase smoothing of footskate's root path
CLEAR_PASSES = 3  # rounds of Environment.clear at most: the first clears, the others finish what it left
SETTLE_PASSES = 3  # rounds of Environment.settle: each removes most of what the bundles still slide
# A planted foot's heel is held no higher than the capture's by a soft IK row (this
# weight against the held points' 1: the reach for the planted point comes first), and
# out of the floor by a hard one aimed this far above it (body sizes).
HEEL_WEIGHT = 0.2
HEEL_FLOOR_MARGIN = 0.003
STIFF_FLOOR = 0.01  # the least a DOF the capture barely moves takes part in a planted leg's IK
STILL = 1e-6  # body sizes (locations), or quaternion components: a bone the capture moves less is still
SNAP = 1e-9  # radians, or body sizes: a correction faded below this is gone (the state is clean again)
DECAYED = 1e-3  # a bundle's response to a push has died away at this fraction of itself


# The Cholesky factor and solve behind scipy's cho_factor / cho_solve, called directly:
# the same LAPACK routines without their per-call checks (this runs every frame).
_POTRF, _POTRS = get_lapack_funcs(("potrf", "potrs"), (np.zeros(1),))


class ConstraintError(ValueError):
    """Constraint settings that do not fit the skeleton."""


@dataclass
class PushState:
    bone: int
    start: int
    frames: int
    force: np.ndarray
    # The frame the result (baseline) was back within the threshold to stay (Environment._recovery).
    recovered_at: int | None = None
    baseline_recovered_at: int | None = None

    def active(self, t: int) -> bool:
        return self.start <= t < self.start + self.frames


_EMPTY, _EMPTY3, _EMPTY_JAC = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 0))
_NONE = np.zeros(0, dtype=np.int64)  # no indices
_NO_HITS = (_NONE, _EMPTY3, _EMPTY, _EMPTY3)  # what Environment._collisions finds when nothing penetrates


class FrameGeometry:
    """What the force model needs from this frame's corrected target pose.

    Filled in by :meth:`Environment.target`; the empty defaults are shared, never written.
    """

    __slots__ = ("jac", "pushed", "normals", "depths", "falloff", "plants", "hits", "floors")

    def __init__(self) -> None:
        self.jac = _EMPTY_JAC  # (k, 3, n) Jacobian of the force points
        self.pushed: list[int] = []  # the push of each push row
        self.normals, self.depths = _EMPTY3, _EMPTY  # per colliding point
        self.falloff = _EMPTY3  # (k, n) Jacobian-transpose weights of the points
        # Rows: plants first, then collisions, then points kept out of the floor, then pushes.
        self.plants = self.hits = self.floors = 0

    @property
    def rows(self) -> int:
        return self.plants + self.hits + self.floors + len(self.pushed)

    def push_rows(self) -> Iterator[tuple[int, int]]:
        """``(row, push index)`` of every push row."""
        return zip(range(self.plants + self.hits + self.floors, self.rows), self.pushed)


class _Rows:
    """One frame's IK rows, in the order the constraints add them (plants, collisions,
    floor, heels): each row's point, owner bone, error and chain mask."""

    __slots__ = ("_pts", "_bones", "_err", "_mask")

    def __init__(self) -> None:
        self._pts: list[np.ndarray] = []
        self._bones: list[np.ndarray] = []
        self._err: list[np.ndarray] = []
        self._mask: list[np.ndarray] = []

    def add(self, pts: np.ndarray, bones: np.ndarray, err: np.ndarray, mask: np.ndarray) -> None:
        self._pts.append(pts)
        self._bones.append(bones)
        self._err.append(err)
        self._mask.append(mask)

    def __bool__(self) -> bool:
        return bool(self._pts)

    @staticmethod
    def _joined(parts: list[np.ndarray], empty: np.ndarray) -> np.ndarray:
        if len(parts) > 1:
            return np.concatenate(parts)
        return parts[0] if parts else empty  # one kind of row: no copy

    def points(self) -> np.ndarray:
        return self._joined(self._pts, _EMPTY3)

    def owners(self) -> np.ndarray:
        return self._joined(self._bones, _NONE)

    def errors(self) -> np.ndarray:
        return np.concatenate(self._err)

    def masks(self) -> np.ndarray:
        return np.concatenate(self._mask)


def travel_root(skeleton: Skeleton, layout: DofLayout, motion: Motion,
                travel: bool = True) -> tuple[int | None, np.ndarray | None]:
    """The location DOFs that carry the body's travel: ``(index among layout.loc_bones,
    (3, 3) world frame of those DOFs)``, or ``(None, None)`` when there are none.

    That is the bone nearest the root whose location the capture moves, below bones the
    capture holds still (a ground-projected root that stays at the origin, as Bandai
    Namco's ``joint_Root``, above the ``Hips`` that travel): moving a bone the capture
    never moves would change the motion where nothing asks for it, and a physics check
    takes the first moving bone as the body's root. A capture that moves no such bone
    uses its root bone's location DOFs, if it has them (as does ``travel`` False)."""
    loc_bones = np.asarray(layout.loc_bones, dtype=np.int64)
    if not len(loc_bones):
        return None, None
    tol = STILL * skeleton.size()
    bones = np.arange(skeleton.bone_count)
    loc_moves = np.ptp(motion.locs, axis=0).max(axis=-1) > tol  # (B,)
    turns = np.ptp(motion.quats, axis=0).max(axis=-1) > STILL  # (B,)
    moving = loc_moves | turns
    above = skeleton.ancestor & (bones[:, None] != bones[None, :])  # above[a, c]: a is an ancestor of c
    still_above = ~(above & moving[:, None]).any(axis=0)  # (B,) every ancestor held still
    ok = loc_moves[loc_bones] & still_above[loc_bones] & travel
    if ok.any():
        r = int(np.flatnonzero(ok)[np.argmin(skeleton.depth[loc_bones[ok]])])
    else:
        rooted = np.flatnonzero(skeleton.parents[loc_bones] < 0)
        if not len(rooted):
            return None, None
        r = int(rooted[0])
    bone = int(loc_bones[r])
    frame = skeleton.rest_rotation[bone]
    parent = int(skeleton.parents[bone])
    if parent >= 0:  # the still parents' world rotation, from the capture's first frame
        frame = skeleton.world_transforms(motion.quats[:1], motion.locs[:1])[0, parent, :3, :3] @ frame
    return r, frame


class Environment:
    def __init__(
        self,
        skeleton: Skeleton,
        layout: DofLayout,
        motion: Motion,
        settings: ConstraintSettings,
        obstacles=None,
        weights: np.ndarray | None = None,
        capture: CaptureInfo | None = None,
    ) -> None:
        """``capture``: what :func:`capture.analyse` found in ``motion`` (analysed here if not given)."""
        self.sk, self.layout, self.settings = skeleton, layout, settings
        self.capture = capture = capture if capture is not None else analyse(skeleton, motion)
        self.kin = PoseKinematics(skeleton, layout, motion, ignored=capture.helpers)
        self.size = skeleton.size()
        self.fps = motion.fps
        self.dt = 1.0 / motion.fps
        self.up = skeleton.up_axis
        self.obstacles = obstacles if obstacles is not None and getattr(obstacles, "triangle_count", 0) else None
        n = layout.size
        self.mean_weight = float(np.mean(weights)) if weights is not None and len(weights) else 1.0
        self.release = float(np.exp(-self.dt / RELEASE_SECONDS))
        self.root_release = float(np.exp(-self.dt / ROOT_RETURN_SECONDS))
        names = skeleton.names

        def bone(name: str, what: str) -> int:
            if name not in names:
                raise ConstraintError(f"{what} names unknown bone {name!r}")
            return names.index(name)

        self.jac_mult = np.ones(skeleton.bone_count)
        for name, value in settings.jacobian_weights.items():
            self.jac_mult[bone(name, "a Jacobian weight")] = value
        # Rotation columns are divided by size^2 so a force in weight * length / s^2
        # gives a DOF acceleration in rad / s^2 (translations: length / s^2).
        self.column_scale = np.where(layout.is_rotation, 1.0 / self.size**2, 1.0)

        # Root translation DOFs: the ground lift and the planted-feet drift move these. An
        # environment that answers the bundles (obstacles, pushes) keeps the root bone's:
        # its collision chains reach into the travelling bone (a spine's chain ends at the
        # hips), whose corrections there fade as every chain's do.
        answers = bool(settings.pushes) or self.obstacles is not None
        r, self.root_frame = travel_root(skeleton, layout, motion, travel=not answers)  # world = frame @ loc
        if r is not None:
            first = 3 * len(layout.rot_bones) + 3 * r
            self._root = slice(first, first + 3)
            self.root_up = self.root_frame[self.up]  # root DOF change that lifts by one unit
        else:
            self._root = None

        # Contacts and ground, from the capture. Detected contacts leave out the bones
        # that are not body parts (a footsteps helper is named like a foot).
        need_contacts = settings.footskate or settings.ground == "auto"
        excluded = contact_exclusions(skeleton, settings.contacts, settings.excluded_contacts, capture.helpers)
        bones = contact_bones(skeleton, settings.contacts, excluded) if need_contacts else []
        points = capture_points(skeleton, motion, bones, capture.points) if bones else None
        # The heights of the contact points in the capture: a planted point keeps its own.
        self._contact_heights = points[..., skeleton.up_axis].copy() if points is not None else None
        # ... and of the contact bones' heads (a foot's ankle): a planted foot's heel stays as low.
        self._head_heights = capture_points(skeleton, motion, bones, capture.points, heads=True)[..., skeleton.up_axis] \
            if bones and settings.footskate else None
        self.contacts = detect(skeleton, points, bones, motion.fps, settings.contact_ranges,
                               posed_size(skeleton, motion, capture.helpers)) if bones else \
            Contacts(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((motion.frame_count, 0), bool), [])
        self.ground_note = ""
        if settings.ground == "auto":
            # The capture's own floor; a body that touches nothing (a hand) has none.
            self.ground = capture.floor() if self.contacts.count else None
            self.ground_note = "the capture's own floor" if self.contacts.count else "no contact bones: no ground"
        elif settings.ground == "height":
            self.ground = float(settings.ground_height)
        else:
            self.ground = None
        self._excused = capture.breaks.excused()
        self._lift_plan = self._plan_lift()
        self._plan_x = np.arange(motion.frame_count, dtype=np.float64)
        # Contact points as homogeneous points in their bones' frames (one matmul per query).
        self._contact_h = np.concatenate((self.contacts.offsets, np.ones((self.contacts.count, 1))), axis=1)[:, :, None]
        # The DOFs an IK step may move for a constraint on each bone, once for every bone.
        self._bone_masks = np.array([self._chain_mask(b) for b in range(skeleton.bone_count)]).reshape(-1, n)
        # A limb the floor lifts turns its joints too: it never stretches a bone or shifts a
        # body under a still ground-projected root (a location DOF below the root).
        self._floor_masks = self._bone_masks & layout.is_rotation
        self._rootless = ~self._floor_masks.any(axis=1)  # (B,) bones no floor row can move
        self.chain_masks = np.array([self._chain_mask(b, leg=True) for b in self.contacts.bones]).reshape(-1, n)
        if self.contacts.count:
            self.chain_masks = self.chain_masks * self._range_weights(motion)

        # The body's collision balls against the obstacles, and the whole take's clearance of them.
        for name in settings.capsule_radii:
            bone(name, "a collision radius")
        self.balls = self.clearance = None
        # Obstacles answered frame by frame (the live preview); a bake clears the whole
        # result after its loop instead (:meth:`clear`) and turns this off.
        self.collide_per_frame = self.obstacles is not None
        if self.obstacles is not None:
            # A helper with the body below it (a ground-projected root at the origin) is not
            # body: it stays where it is. One at the end of a chain (a footsteps bone) is
            # seen like a joint and kept out like one, by its own location where the
            # capture moves it.
            helper = np.isin(np.arange(skeleton.bone_count), capture.helpers)
            body_below = (skeleton.ancestor & ~helper[None, :]).sum(axis=1) > 0
            loose = helper & ~body_below & np.isin(np.arange(skeleton.bone_count), layout.loc_bones)
            self.balls = CollisionBalls(skeleton, self.obstacles, self.size, settings.capsule_radii,
                                        np.flatnonzero(helper & body_below))
            self.ball_masks = self._bone_masks[self.balls.bones]
            # A correction turns joints and moves the travelling root: it never changes a
            # bone's length (a location below the root, which a capture holds).
            travel, _ = travel_root(skeleton, layout, motion)
            movable = layout.is_rotation | loose[layout.bone_of_dof] & ~layout.is_rotation
            travel_dofs = None
            if travel is not None:
                first = 3 * len(layout.rot_bones) + 3 * travel
                travel_dofs = np.arange(first, first + 3)
                movable[travel_dofs] = True
            self.clearance = Clearance(self.kin, self.balls, motion.fps, movable, travel_dofs)

        self.pushes = [PushState(bone(p.bone, "a push"), int(p.frame), max(1, int(p.frames)),
                                 np.asarray(p.force, dtype=np.float64)) for p in settings.pushes]
        # The root's horizontal offset per output frame (world), when a second pass
        # prescribes it (``corrections``); None: it follows the planted feet.
        self.root_path: np.ndarray | None = None
        # Running state.
        self.offset = np.zeros(n)
        self.lift = 0.0
        self.anchors = np.full((self.contacts.count, 3), np.nan)
        self.geometry: FrameGeometry | None = None
        self.max_frames_waited = int(MAX_WAIT_SECONDS * motion.fps)
        self._decayed: tuple[np.ndarray, np.ndarray] | None = None  # (transition, Environment._decay of it)

    def _plan_lift(self) -> np.ndarray | None:
        """``(F,)`` root lift per capture frame that keeps the capture above the ground,
        rising and falling smoothly over ``LIFT_SECONDS`` around every frame that needs
        it (the bake knows what is coming), so a lift never pops; None if none is needed.
        Pops and tracking loss are not lifted: they are not the body."""
        if self.ground is None:
            return None
        need = np.maximum(0.0, self.ground - self.capture.lowest)
        need[self._excused] = 0.0
        if not need.any():
            return None
        width = max(1, int(round(LIFT_SECONDS * self.fps)))
        kernel = 0.5 * (1.0 + np.cos(np.pi * np.arange(-width, width + 1) / (width + 1)))
        padded = np.pad(need, width)
        # Largest raised-cosine bump over every frame's need: >= the need, smooth either side.
        return (np.lib.stride_tricks.sliding_window_view(padded, 2 * width + 1) * kernel).max(axis=1)

    def reset(self) -> None:
        """Forget the running corrections, as at the first frame (a live preview that
        re-seeds elsewhere in the clip)."""
        self.offset[:] = 0.0
        self.lift = 0.0
        self.anchors[:] = np.nan
        self.geometry = None

    # --- setup helpers -------------------------------------------------------------
    def _chain_mask(self, bone: int, leg: bool = False) -> np.ndarray:
        """DOFs an IK step may move for a constraint on ``bone``: its own and a few parents',
        not the root's (``Skeleton.chain``). A planted contact's (``leg``) stops below the
        pelvis (a bone with several children), so holding a foot never swings the hips,
        and with them the whole upper body: accelerations no ground can supply; and it
        turns the leg's joints only: a leg reaches by bending, never by stretching a bone
        (a location DOF below the root, which a capture holds at the bone's length)."""
        mask = self.sk.in_chain(bone, CHAIN_LEVELS, below_branch=leg)[self.kin.dof_bone]
        return mask & self.layout.is_rotation if leg else mask

    def _range_weights(self, motion: Motion) -> np.ndarray:
        """``(n,)`` how freely a planted leg's IK may move each DOF: the square of the DOF's
        spread over the capture relative to the median spread of the legs' DOFs, at most 1
        and at least ``STIFF_FLOOR``. A leg reaches with the joints the motion itself
        turns (a hip's swing, a knee's bend), not with one the capture hardly moves (a
        knee's twist or sideways swing): turning that one is a change the motion never
        makes, and near a straight knee the step flips it from frame to frame, a jolt of
        the leg's mass the ground would have to answer."""
        spread = self.layout.encode(motion).std(axis=0)
        legs = self.chain_masks.any(axis=0)
        scale = float(np.median(spread[legs])) if legs.any() else 0.0
        if scale <= 0.0:
            return np.ones(self.layout.size)
        return np.clip((spread / scale) ** 2, STIFF_FLOOR, 1.0)

    def obstacle_depths(self, world: np.ndarray) -> np.ndarray:
        """Penetration depth ``(F, K)`` of every collision ball in every frame of ``world`` (with obstacles)."""
        return self.balls.depths(world)

    # --- the per-frame interface ---------------------------------------------------
    def _collisions(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Collision balls inside an obstacle in the pose ``world``: indices (h,), push-out normals,
        depths and deepest axis points."""
        return self.balls.contacts(world)

    def _ik_step(self, jac: np.ndarray, falloff: np.ndarray, err: np.ndarray, masks: np.ndarray,
                 d: np.ndarray | None = None, vertical: int = 0, weights: np.ndarray | None = None) -> np.ndarray:
        """One damped least-squares step ``(n,)`` moving the points of rows ``jac`` ``(k, 3, n)``
        by ``err`` ``(k, 3)`` with the DOFs their chains ``masks`` ``(k, n)`` allow (``d``:
        the DOF weights ``(falloff * masks).max(axis=0)``, if the caller has them). The last
        ``vertical`` rows hold only their height (a heel): they leave their point free to slide."""
        # Rows keep their full Jacobian: a DOF one constraint may move still moves
        # every other constrained point. The chains only choose which DOFs move.
        if d is None:
            d = (falloff * masks).max(axis=0)
        flat, rhs = jac.reshape(-1, jac.shape[-1]), err.reshape(-1)
        if vertical:
            keep = np.ones(jac.shape[:2], dtype=bool)
            keep[len(jac) - vertical:] = False
            keep[len(jac) - vertical:, self.up] = True
            flat, rhs = flat[keep.reshape(-1)], rhs[keep.reshape(-1)]
            if weights is not None:
                flat[-vertical:] *= weights[:, None]
                rhs[-vertical:] *= weights
        lhs = (flat * d) @ flat.T
        lhs.flat[:: len(flat) + 1] += (DAMPING * self.size) ** 2
        # Cholesky: the damped system is symmetric positive definite.
        factor, info = _POTRF(lhs, lower=False, overwrite_a=True, clean=False)
        if info:
            raise np.linalg.LinAlgError("IK system not positive definite")
        x, info = _POTRS(factor, rhs, lower=False, overwrite_b=False)
        return d * (flat.T @ x)

    def _contact_points(self, world: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """World positions ``(k, 3)`` of the contacts ``idx`` in the pose ``world`` ``(B, 4, 4)``."""
        return (world[self.contacts.bones[idx], :3, :] @ self._contact_h[idx])[..., 0]

    def _planted_points(self, world: np.ndarray, plant_idx: np.ndarray, floor: float | None = None,
                        heights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The planted contact points of ``world`` and their drift from where they belong:
        horizontally their anchors; vertically, a point below ``floor`` (the ground, in
        ``world``'s heights) or above ``heights`` (the capture's own, likewise) is brought
        back. The leg's IK keeps a planted foot out of the floor, so the ground never has
        to lift the whole body, in one frame, for a foot the other corrections moved, and
        no higher than the capture has it: a foot the corrections raised would leave the
        body hanging in the air, needing a lift no ground gives (the physics check)."""
        cp = self._contact_points(world, plant_idx)
        drift = self.anchors[plant_idx] - cp
        height = cp[:, self.up]
        goal = height if heights is None else np.minimum(height, heights)
        if floor is not None:
            goal = np.maximum(goal, floor if heights is None else np.minimum(floor, np.maximum(heights, floor)))
        drift[:, self.up] = goal - height
        return cp, drift

    def _raised_heads(self, world: np.ndarray, plant_idx: np.ndarray, heights: np.ndarray | None,
                      floor: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Heads of the planted contact bones ``plant_idx`` that are above the capture's
        ``heights`` (as ``world`` has them) or below ``floor``: their points ``(k, 3)``, how
        far they are from where they belong ``(k, 3)``, vertically, which contacts they are
        ``(k,)`` and the weights of their rows ``(k,)`` (``HEEL_WEIGHT``; 1 out of the floor).

        Holding a planted point (a foot's ball) lets the leg's IK turn the foot about it;
        turned so the heel rises, the foot stands on a point higher than the capture's,
        and the body needs support no ground gives there (the physics check's lift)."""
        if heights is None:
            return _EMPTY3, _EMPTY3, _NONE, _EMPTY
        bones = self.contacts.bones[plant_idx]
        head = world[bones, :3, 3]
        height = head[:, self.up]
        goal = np.minimum(height, heights)
        if floor is not None:  # and never into the floor (the floor's rows leave planted bones to theirs)
            goal = np.maximum(goal, floor + HEEL_FLOOR_MARGIN * self.size)
        off = np.abs(goal - height) > 1e-4 * self.size
        if not off.any():
            return _EMPTY3, _EMPTY3, _NONE, _EMPTY
        err = np.zeros((int(off.sum()), 3))
        err[:, self.up] = goal[off] - height[off]
        low = height[off] < (floor if floor is not None else -np.inf)
        return head[off], err, plant_idx[off], np.where(low, 1.0, HEEL_WEIGHT)

    @staticmethod
    def _capture_heights(xi: float, plant_idx: np.ndarray, table: np.ndarray | None) -> np.ndarray | None:
        """The capture's heights ``(k,)`` of the contacts ``plant_idx`` at time stamp ``xi``
        from ``table`` ``(F, K)`` (``_contact_heights``: their points; ``_head_heights``:
        their bones' heads); None without a table."""
        if table is None:
            return None
        i0 = min(max(int(xi), 0), len(table) - 2)
        frac = min(max(xi - i0, 0.0), 1.0)
        return table[i0, plant_idx] * (1.0 - frac) + table[i0 + 1, plant_idx] * frac

    def target(self, t: int, xi: float, obs: np.ndarray, rough: bool = False) -> np.ndarray:
        """The observation ``(2, n)`` at time stamp ``xi``, corrected for the constraints.

        Each constraint adds its IK rows (:class:`_Rows`) for this frame's pose: planted
        contacts (:meth:`_plant_rows`), balls inside obstacles (:meth:`_obstacle_rows`),
        limbs below the floor (:meth:`_floor_rows`) and raised heels (:meth:`_heel_rows`);
        the ground's lift (:meth:`_ground_lift`) and the root's return
        (:meth:`_root_return`) move the root directly. One damped step solves the rows
        together (:meth:`_solve`), what no row holds fades (:meth:`_fade`), and a few
        more steps finish what one linearised step leaves (:meth:`_finish`; not when
        ``rough``: a first pass that only finds where planted feet take the root)."""
        before = self.offset.copy()
        pos = obs[0] + self.offset
        world, _, _ = self.kin.frame(pos, directions=False)  # directions only if a row needs them
        delta = np.zeros_like(pos)
        frame = min(max(int(round(xi)), 0), len(self._excused) - 1)  # the capture frame shown
        plant_idx = self._anchor_plants(world, frame)
        plant_floor, lifted = self._ground_lift(xi, delta)
        back = self._root_return(t, delta)

        rows, geometry = _Rows(), FrameGeometry()
        margin = 1e-3 * self.size  # aim just outside so the residual lands under tolerance
        heights = self._plant_rows(rows, world, xi, plant_idx, plant_floor, lifted, back, delta)
        hit = self._obstacle_rows(rows, world, geometry, margin)
        floors = self._floor_rows(rows, world, frame, plant_idx, plant_floor, margin)
        head_heights, heels, heel_w = self._heel_rows(rows, world, xi, plant_idx, lifted, plant_floor)
        floors += heels
        pushed = self._pushed(t)
        pts, bones, jac, falloff, active_dofs = self._solve(rows, world, pushed, delta, heels, heel_w,
                                                            len(plant_idx) + len(hit) + floors)
        released = self._fade(active_dofs, delta)
        if (len(hit) or len(plant_idx) or released) and not rough:
            self._finish(obs, plant_idx, heights, head_heights, lifted, margin)

        if len(hit):
            # The force answers what is left after the correction: the target no longer
            # penetrates (to first order), so the reaction only resists what the bundles'
            # perturbation adds. Reacting to the depth the correction already removed
            # would count it twice, and the unwanted half throws the whole body (root
            # translation included) off the capture.
            moved = jac[len(plant_idx):len(plant_idx) + len(hit)] @ (self.offset - before)
            geometry.depths = geometry.depths - np.einsum("ki,ki->k", geometry.normals, moved)
        if len(pts):
            geometry.jac, geometry.falloff = jac, falloff
            geometry.plants, geometry.hits, geometry.pushed = len(plant_idx), len(hit), pushed
            geometry.floors = floors
        starting = self.geometry is None  # the first frame after a (re)start: the correction is where it starts
        self.geometry = geometry
        corrected = obs.copy()
        corrected[0] += self.offset
        if not starting:  # later, the correction's change is motion
            corrected[1] += (self.offset - before) * self.fps
        return corrected

    def _anchor_plants(self, world: np.ndarray, frame: int) -> np.ndarray:
        """Footskate: the contacts planted at capture ``frame`` ``(k,)``; a fresh plant keeps
        its point where the contact began (its anchor, from the pose ``world``)."""
        if not (self.settings.footskate and self.contacts.count):
            return _NONE
        planted = self.contacts.planted[frame]
        fresh = planted & np.isnan(self.anchors[:, 0])
        if fresh.any():
            self.anchors[fresh] = self._contact_points(world, np.flatnonzero(fresh))
        self.anchors[~planted] = np.nan
        return np.flatnonzero(planted)

    def _ground_lift(self, xi: float, delta: np.ndarray) -> tuple[float | None, float]:
        """Ground: lift the root by the planned lift, which keeps the capture itself above
        the floor (what the other corrections take below it, limbs lift: :meth:`_floor_rows`).
        Adds the root's move to ``delta``; returns the ground in the heights of this frame's
        pose before the lift (None without a ground) and the lift that pose has."""
        lifted = self.lift
        if self.ground is None or self._root is None:
            return None, lifted
        planned = 0.0 if self._lift_plan is None else float(np.interp(xi, self._plan_x, self._lift_plan))
        lift = max(planned, self.lift * self.release)
        delta[self._root] += self.root_up * (lift - self.lift)
        self.lift = lift
        return self.ground - (lift - lifted), lifted

    def _root_return(self, t: int, delta: np.ndarray) -> np.ndarray:
        """The root's horizontal offset from the capture (what planted feet made it travel)
        returns to the capture's path; planted legs absorb the return (:meth:`_plant_rows`),
        so feet stay put while the body drifts back, and the drift stays bounded over a
        walk. Adds the move to ``delta``; returns it, in world axes."""
        back = np.zeros(3)
        if self._root is None:
            return back
        back = self.root_frame @ self.offset[self._root]
        back[self.up] = 0.0
        if self.root_path is not None:
            # A second pass of the whole take: the root travels its smoothed path of the
            # first (planted feet, return and all); the planted legs reach for the rest.
            back = self.root_path[min(t, len(self.root_path) - 1)] - back
        else:
            back *= -(1.0 - self.root_release)
        delta[self._root] += self.root_frame.T @ back
        return back

    def _plant_rows(self, rows: "_Rows", world: np.ndarray, xi: float, plant_idx: np.ndarray,
                    plant_floor: float | None, lifted: float, back: np.ndarray, delta: np.ndarray) -> np.ndarray | None:
        """Rows holding the planted contacts at their anchors (no higher than the capture,
        out of the floor); without a prescribed root path the body follows its planted feet
        (exact for one), which ``delta`` takes. Returns the planted points' capture heights
        as this frame's pose has them (None without plants)."""
        if not len(plant_idx):
            return None
        heights = self._capture_heights(xi, plant_idx, self._contact_heights)
        heights = None if heights is None else heights + lifted
        cp, drift = self._planted_points(world, plant_idx, plant_floor, heights)
        if self._root is not None and self.root_path is not None:
            drift = drift - back  # the root's move moves every point: the legs reach back
        elif self._root is not None:
            mean = drift.sum(axis=0) / len(drift)  # drift.mean(axis=0), without its overhead
            mean[self.up] = 0.0  # only the travel: the legs, not the body, lift a foot out of the floor
            delta[self._root] += self.root_frame.T @ mean
            drift = drift - mean - back  # the root's return moves every point: the legs reach back
        rows.add(cp, self.contacts.bones[plant_idx], drift, self.chain_masks[plant_idx])
        return heights

    def _obstacle_rows(self, rows: "_Rows", world: np.ndarray, geometry: FrameGeometry, margin: float) -> np.ndarray:
        """Rows pushing the balls inside obstacles out along the contact normal, ``margin`` beyond
        the surface; the balls inside ``(h,)`` (their normals and depths go to
        ``geometry``, for the reaction force)."""
        if not self.collide_per_frame:
            return _NONE
        hit, normal, depth, point = self._collisions(world)
        if len(hit):
            rows.add(point, self.balls.bones[hit], normal * (depth + margin)[:, None], self.ball_masks[hit])
            geometry.normals, geometry.depths = normal, depth
        return hit

    def _floor_rows(self, rows: "_Rows", world: np.ndarray, frame: int, plant_idx: np.ndarray,
                    plant_floor: float | None, margin: float) -> int:
        """The floor: a limb the other corrections took below it (a landing foot still bent
        by the last plant's reach) is lifted by its own chain's IK, not the whole body.
        Returns how many rows it added."""
        if plant_floor is None or self._excused[frame]:
            return 0
        skip = self._rootless  # bones no chain moves, and the planted feet (their own rows)
        if len(plant_idx):
            skip = skip.copy()
            skip[self.contacts.bones[plant_idx]] = True
        low_pts, low_bones = self.kin.below(world, self.up, plant_floor - 1e-4 * self.size, skip)
        if not len(low_bones):
            return 0
        err = np.zeros((len(low_bones), 3))
        err[:, self.up] = plant_floor + margin - low_pts[:, self.up]
        rows.add(low_pts, low_bones, err, self._floor_masks[low_bones])
        return len(low_bones)

    def _heel_rows(self, rows: "_Rows", world: np.ndarray, xi: float, plant_idx: np.ndarray, lifted: float,
                   plant_floor: float | None) -> tuple[np.ndarray | None, int, np.ndarray]:
        """A planted foot's heel stays as low as the capture's: height-only rows, last, that
        take no force. Returns the heads' capture heights as this frame's pose has them,
        how many rows it added and their weights."""
        if not len(plant_idx):
            return None, 0, _EMPTY
        head_heights = self._capture_heights(xi, plant_idx, self._head_heights)
        head_heights = None if head_heights is None else head_heights + lifted
        heel_pts, heel_err, heel_idx, heel_w = self._raised_heads(world, plant_idx, head_heights, plant_floor)
        if len(heel_idx):
            rows.add(heel_pts, self.contacts.bones[heel_idx], heel_err, self.chain_masks[heel_idx])
        return head_heights, len(heel_idx), heel_w

    def _pushed(self, t: int) -> list[int]:
        """The pushes whose point is watched at frame ``t``: acting, or not yet recovered (in
        the result, or in the baseline for as long as a push may hold the clock)."""
        if not self.pushes:
            return []
        return [i for i, p in enumerate(self.pushes)
                if t >= p.start and (p.active(t) or p.recovered_at is None
                                     or p.baseline_recovered_at is None and t - p.start <= self.max_frames_waited)]

    def _solve(self, rows: "_Rows", world: np.ndarray, pushed: list[int], delta: np.ndarray, heels: int,
               heel_w: np.ndarray, count: int):
        """One damped step for the ``count`` constraint rows, added to ``delta``. The push
        points join the rows' points: one Jacobian serves the IK rows and the force map.
        Returns the points and bones of every row (pushes last), their Jacobian and
        falloff, and the DOFs the step moved."""
        pts, bones = rows.points(), rows.owners()
        if pushed:
            push_bones = np.array([self.pushes[i].bone for i in pushed], dtype=np.int64)
            pts, bones = np.concatenate((pts, world[push_bones, :3, 3])), np.concatenate((bones, push_bones))
        active_dofs = np.zeros(len(delta), dtype=bool)
        jac = falloff = None
        if len(pts):
            axes, pivots = self.kin.directions(world)
            jac = self.kin.jacobian(pts, bones, axes, pivots)
            falloff = self.kin.falloff(bones, self.jac_mult)
        if rows:
            masks = rows.masks()
            d = (falloff[:count] * masks).max(axis=0)
            delta += self._ik_step(jac[:count], falloff[:count], rows.errors(), masks, d, vertical=heels,
                                   weights=heel_w if heels else None)
            active_dofs = d > 0.0
        return pts, bones, jac, falloff, active_dofs

    def _fade(self, active_dofs: np.ndarray, delta: np.ndarray) -> bool:
        """Corrections nobody needs any more fade out (root translation: see
        :meth:`_root_return`), then this frame's ``delta`` is added. Returns whether
        something was let go of that may sink back (a few thousandths of a radian or
        length unit, with obstacles)."""
        fade = ~active_dofs
        if self._root is not None:
            fade[self._root] = False
        released = self.collide_per_frame and bool(np.abs(self.offset[fade]).max(initial=0.0) > 1e-3)
        self.offset *= np.where(fade, self.release, 1.0)  # x * 1.0 is x: the same as scaling offset[fade]
        self.offset += delta
        self._snap(fade)
        return released

    def _finish(self, obs: np.ndarray, plant_idx: np.ndarray, heights: np.ndarray | None,
                head_heights: np.ndarray | None, lifted: float, margin: float) -> None:
        """A fast limb swept into an obstacle is not cleared by one linearised step (the
        contact moves along a curved surface), and a limb let go of may sink back into
        what it held (a finger into a ball); a few more steps from the corrected pose,
        holding the planted points, finish both within the frame."""
        kin, size = self.kin, self.size
        for _ in range(COLLISION_PASSES - 1):
            pose = kin.frame(obs[0] + self.offset, directions=False)[0]
            extra, normal2, depth2, point2 = self._collisions(pose) if self.collide_per_frame else _NO_HITS
            p_floor = self.ground if self._root is not None else None
            p_pts, p_err = (self._planted_points(pose, plant_idx, p_floor,
                                                 None if heights is None else heights + (self.lift - lifted))
                            if len(plant_idx) else (_EMPTY3, _EMPTY3))
            h_pts, h_err, h_idx, h_w = self._raised_heads(pose, plant_idx, None if head_heights is None else
                                                          head_heights + (self.lift - lifted), p_floor) \
                if len(plant_idx) else (_EMPTY3, _EMPTY3, _NONE, _EMPTY)
            # A soft heel row is never quite met: while one is there, every pass is taken.
            if not len(extra) and not len(h_idx) and np.abs(p_err).max(initial=0.0) < PLANT_TOLERANCE * size:
                break
            axes2, pivots2 = kin.directions(pose)
            hit_bones = self.balls.bones[extra] if len(extra) else _NONE
            bones2 = np.concatenate((self.contacts.bones[plant_idx], hit_bones, self.contacts.bones[h_idx]))
            jac2 = kin.jacobian(np.concatenate((p_pts, point2, h_pts)), bones2, axes2, pivots2)
            hit_masks = self.ball_masks[extra] if len(extra) else np.zeros((0, self.layout.size), dtype=bool)
            masks2 = np.concatenate((self.chain_masks[plant_idx], hit_masks, self.chain_masks[h_idx]))
            err2 = np.concatenate((p_err, normal2 * (depth2 + margin)[:, None], h_err))
            self.offset += self._ik_step(jac2, kin.falloff(bones2, self.jac_mult), err2, masks2, vertical=len(h_idx),
                                         weights=h_w)

    def _snap(self, faded: np.ndarray) -> None:
        """Let go of what a fade has all but removed: faded DOFs below ``SNAP``, and a root
        drift below ``SNAP`` body sizes, are zero again, so the state can be clean
        (:meth:`_clean`) and the whole-take path (:meth:`corrections`) take over again."""
        gone = faded & (np.abs(self.offset) < SNAP)
        if gone.any():
            self.offset[gone] = 0.0
        if self._root is not None:
            drift = self.root_frame @ self.offset[self._root]
            lift = drift[self.up]
            drift[self.up] = 0.0
            if drift.any() and np.abs(drift).max() < SNAP * self.size:
                self.offset[self._root] = self.root_up * lift

    # --- the whole take at once ----------------------------------------------------
    @property
    def answers_bundles(self) -> bool:
        """Whether the environment reacts to the bundles frame by frame: pushes (they push,
        and hold the time stamp while a pushed chain recovers), and with them obstacles
        (their reaction answers the pushed bundles). Without pushes nothing moves the
        bundles off their targets, so :meth:`corrections` computes the corrections for
        the whole take before the bundles run, and :meth:`clear` takes what the bundles
        reach out of the obstacles after."""
        return bool(self.pushes)

    def _clean(self) -> bool:
        """Nothing but the ground's lift is held: no anchor, no IK offset, no root drift."""
        if not np.isnan(self.anchors).all():
            return False
        if self._root is None:
            return not self.offset.any()
        rest = self.offset.copy()
        rest[self._root] -= self.root_up * self.lift
        return np.abs(rest).max(initial=0.0) <= SNAP * self.size

    def corrections(self, stamps: np.ndarray, obs: np.ndarray, restarts: np.ndarray | None = None,
                    own_frames: bool = False, central: bool = False) -> Generator[float, None, None]:
        """Correct the observations ``obs`` ``(T, 2, n)`` at time stamps ``stamps`` for the
        constraints, in place, as :meth:`target` does frame by frame, starting again at
        the output frames ``restarts`` marks (cuts). Only for an environment that does
        not answer the bundles (:attr:`answers_bundles`). Yields the fraction done.

        ``central``: with footskate clearing, the corrections' velocities are then their
        central differences, as the capture's own velocities are (``provider``:
        ``np.gradient``), rather than :meth:`target`'s backward ones (a frame-by-frame
        target cannot see the next frame). The matchers fit position and velocity at once;
        a velocity half a frame behind the position it comes with is a miss they share
        out between the two, and on a planted leg the chain's DOFs miss differently (their
        bundles differ), so the foot the targets hold still slides.

        Stretches where nothing needs correcting but the planned lift (no planted
        contact held, nothing below the floor) are done as arrays, their poses checked
        ``FK_CHUNK`` frames at a time by one batched FK; the rest (planted feet, a limb
        kept out of the floor, and the fade after it) goes frame by frame through
        :meth:`target`. ``own_frames``: ``obs`` is the capture itself at its own frames
        (speed 1, no smoothing), so the capture's lowest points tell what is below the
        floor without the FK (when one lift moves the whole body: a single root).
        """
        frames = len(stamps)
        footskate = self.settings.footskate and self.contacts.count
        raw = obs.copy() if footskate and (central or self._root is not None) else None
        if footskate and self._root is not None and self.root_path is None:
            # Two passes: the first finds where planted feet take the root; its path,
            # smoothed zero phase, is what the second makes the root travel (the legs pin
            # the feet). Following the feet frame by frame jitters the root where they
            # switch (heel, toe, the other foot), accelerations no ground can supply.
            for done in self._pass(stamps, obs, restarts, own_frames, rough=True):
                yield 0.5 * done
            moved = (obs[:, 0, self._root] - raw[:, 0, self._root]) @ self.root_frame.T  # world offsets
            moved[:, self.up] = 0.0
            cuts = None if restarts is None else np.asarray(restarts[:frames], dtype=bool)
            self.root_path = smooth(moved, ROOT_PATH_SMOOTHING, self.fps, cuts)
            obs[:] = raw
            try:
                for done in self._pass(stamps, obs, restarts, own_frames):
                    yield 0.5 + 0.5 * done
            finally:
                self.root_path = None
        else:
            yield from self._pass(stamps, obs, restarts, own_frames)
        if central and raw is not None:
            obs[:, 1] = raw[:, 1] + self._rates(obs[:, 0] - raw[:, 0], restarts)

    def _rates(self, values: np.ndarray, restarts: np.ndarray | None) -> np.ndarray:
        """``(T, n)`` the rate of change per second of ``values`` ``(T, n)`` over the output
        frames: central differences (``np.gradient``, one-sided at the ends) within each
        stretch between ``restarts``, never across one (a cut)."""
        frames = len(values)
        starts = np.flatnonzero(restarts[:frames]) if restarts is not None else _NONE
        bounds = np.unique(np.concatenate(([0], starts, [frames])))
        out = np.zeros_like(values)
        for a, b in zip(bounds[:-1], bounds[1:]):  # the few stretches between cuts
            if b - a >= 2:
                out[a:b] = np.gradient(values[a:b], axis=0) * self.fps
        return out

    def settle(self, stamps: np.ndarray, obs: np.ndarray, respond, restarts: np.ndarray | None = None,
               passes: int = SETTLE_PASSES) -> Generator[float, None, None]:
        """Hold the planted points in what the bundles make of the corrected observations
        ``obs`` ``(T, 2, n)`` (:meth:`corrections`, at time stamps ``stamps``), in place;
        ``respond(obs)``: the positions ``(T, n)`` the bundles reach for them (the result's
        stepper over the whole take, no forces: nothing here answers the bundles).
        Yields the fraction done.

        The corrected targets hold a planted point still, but the bundles reach them with a
        lag, and each DOF of a planted leg with its own (root, hip, knee and ankle bundles
        differ): where a foot lands, decelerating hard, and stays down for a few frames
        only (a 30 fps run's plants are 2-4 frames long), the chain's lags do not cancel
        and the foot the targets hold slides. The bake knows the whole take and the bundles
        are linear, so each pass measures the response's planted points against the
        targets' (horizontally: heights and the floor stay the corrections'), and moves
        the targets of the planted legs by the IK step that takes the response there
        (the plants' own chains and weights, the root left on its path); the change's
        velocity is its central difference, as in :meth:`corrections` with ``central``."""
        if not (self.settings.footskate and self.contacts.count) or passes <= 0:
            return
        shown = np.clip(np.rint(stamps).astype(np.int64), 0, len(self.contacts.planted) - 1)
        planted = self.contacts.planted[shown]  # (T, K)
        held = np.flatnonzero(planted.any(axis=1))
        if not len(held):
            return
        kin, up = self.kin, self.up
        point_h = self._contact_h[:, :, 0]  # (K, 4)
        anchors = np.empty((len(held), self.contacts.count, 3))  # the targets' contact points
        for s in range(0, len(held), FK_CHUNK):
            rows = held[s:s + FK_CHUNK]
            world = kin.world_many(obs[rows, 0])[:, self.contacts.bones, :3, :]  # (f, K, 3, 4)
            anchors[s:s + FK_CHUNK] = np.einsum("fkij,kj->fki", world, point_h)
        for done in range(passes):
            reached = respond(obs)
            change = np.zeros((len(obs), obs.shape[-1]))
            for i, t in enumerate(held):  # the planted frames, one IK step each
                idx = np.flatnonzero(planted[t])
                world, axes, pivots = kin.frame(reached[t])
                cp = self._contact_points(world, idx)
                err = anchors[i, idx] - cp
                err[:, up] = 0.0
                bones = self.contacts.bones[idx]
                jac = kin.jacobian(cp, bones, axes, pivots)
                change[t] = self._ik_step(jac, kin.falloff(bones, self.jac_mult), err, self.chain_masks[idx])
            change = self._eased(change, planted.any(axis=1), restarts)
            obs[:, 0] += change
            obs[:, 1] += self._rates(change, restarts)
            yield (done + 1) / passes

    def clear(self, track: np.ndarray, restarts: np.ndarray | None = None,
              passes: int = CLEAR_PASSES) -> Generator[float, None, None]:
        """Take the result's positions ``track`` ``(T, n)`` (what the bundles reached) out of
        the obstacles, in place, starting again at the output frames ``restarts`` marks
        (cuts). Yields the fraction done.

        Each pass adds the least-joint-motion correction that takes every frame's pose
        out (:meth:`Clearance.plan`, eased in before a contact and out after it); a
        second finishes what the first's linearisation left. Nothing else changes: the
        frames near no obstacle keep the bundles' motion exactly. This is the exact
        correction that bounds eq. 15-17's reaction (stiffness from depth, along the
        normal): the result no longer penetrates, so the reaction has nothing left to
        answer, and no force throws the bundles (and with them the whole body, root
        included) beyond what the contact calls for. The frame-by-frame loop (pushes,
        the live preview) keeps the reaction force."""
        if self.clearance is None:
            return
        allowed = self.clearance.allowances(track)  # a helper inside stays as it was, and no further
        for done in range(passes):
            change = self.clearance.plan(track, restarts, allowed, ease=done == 0)
            if not change.any():
                break
            track += change
            yield (done + 1) / passes

    def _eased(self, change: np.ndarray, held: np.ndarray, restarts: np.ndarray | None) -> np.ndarray:
        """``change`` ``(T, n)``, given on the ``held`` frames ``(T,)`` (zero elsewhere), carried
        on past the end of each plant fading with ``RELEASE_SECONDS``, as the corrections
        fade: a leg that let go of its plant in one frame would swing its foot off the
        ground faster than it lifts it, a take-off the ground must still carry. Not eased
        in before a plant: the foot would come down shifted from where the capture's
        lands (on the 30 fps run that adds frames needing a lift). Never carried across a
        cut; a fade below ``SNAP`` is gone."""
        cut = np.zeros(len(change), dtype=bool) if restarts is None else np.asarray(restarts[:len(change)], bool)
        out = change.copy()
        fading = np.flatnonzero(~held & ~cut)
        live = False  # whether the frame before carries a fade
        for t in fading[fading > 0]:  # a recursion over frames, all DOFs at once
            if held[t - 1] or live:
                out[t] = self.release * out[t - 1]
                live = bool(np.abs(out[t]).max(initial=0.0) >= SNAP)
                if not live:
                    out[t] = 0.0
        return out

    def _pass(self, stamps: np.ndarray, obs: np.ndarray, restarts: np.ndarray | None,
              own_frames: bool, rough: bool = False) -> Generator[float, None, None]:
        """One pass of :meth:`corrections` over the whole take."""
        frames = len(stamps)
        starts = [0] + [int(f) for f in np.flatnonzero(restarts[:frames])] if restarts is not None else [0]
        bounds = sorted(set(starts)) + [frames]
        shown = np.clip(np.rint(stamps).astype(np.int64), 0, len(self._excused) - 1)  # capture frame shown
        held = self.contacts.planted[shown].any(axis=1) if self.settings.footskate and self.contacts.count \
            else np.zeros(frames, bool)
        chunk = max(1, frames // 100)
        lowest = self.capture.lowest if own_frames and int((self.sk.parents < 0).sum()) == 1 else None
        for a, b in zip(bounds[:-1], bounds[1:]):
            self.reset()
            t = a
            while t < b:
                t = self._quiet_stretch(t, b, stamps, obs, shown, held, lowest)
                if t < b:
                    obs[t] = self.target(t, float(stamps[t]), obs[t], rough)
                    t += 1
                    if t % chunk == 0:
                        yield t / frames
            yield b / frames

    def _quiet_stretch(self, t: int, stop: int, stamps: np.ndarray, obs: np.ndarray, shown: np.ndarray,
                       held: np.ndarray, lowest: np.ndarray | None = None) -> int:
        """Correct frames ``t, t+1, ...`` (before ``stop``) that need nothing but the
        planned lift, in place, while the state is clean; returns the first frame that
        needs :meth:`target` (or ``stop``). ``lowest``: the lowest body point of each
        output frame's pose before any lift, where known (no FK then)."""
        if not self._clean() or held[t] or self.root_path is not None:  # a prescribed root path: frame by frame
            return t
        later = np.flatnonzero(held[t:stop])
        stop = t + int(later[0]) if len(later) else stop  # a planted contact ends the stretch
        floors = self.ground is not None and self._root is not None
        while t < stop:
            end = min(stop, t + FK_CHUNK)
            starting = self.geometry is None
            lifts = self._lifts(stamps[t:end]) if floors else None
            if floors:
                # The pose target() sees: the capture with the last frame's lift; it needs
                # a floor row where a body point is below the ground less this frame's rise.
                before = np.concatenate(([self.lift], lifts[:-1]))
                floor = self.ground - (lifts - before) - 1e-4 * self.size
                if lowest is not None:
                    # The lift moves every body point up by itself; the root's own head, which
                    # no IK moves, counts here too: a frame it flags goes through target().
                    low = lowest[t:end] + before < floor
                else:
                    x = obs[t:end, 0].copy()
                    x[:, self._root] += before[:, None] * self.root_up
                    heights = self.kin.heights_many(self.kin.world_many(x), self.up)
                    low = ((heights < floor[:, None]) & ~self._rootless[self.kin.point_bones]).any(axis=1)
                low &= ~self._excused[shown[t:end]]
                need = np.flatnonzero(low)
                if len(need):
                    end = t + int(need[0])
                    lifts, before = lifts[:end - t], before[:end - t]
                if end > t:
                    obs[t:end, 0, self._root] += lifts[:, None] * self.root_up
                    rise = (lifts - before) * self.fps
                    if starting:
                        rise[0] = 0.0  # the first frame after a (re)start: the correction is where it starts
                    obs[t:end, 1, self._root] += rise[:, None] * self.root_up
                    self.lift = float(lifts[-1])
                    self.offset[self._root] = self.root_up * self.lift
            if end > t:
                self.geometry = FrameGeometry()
            if floors and len(need):
                return end
            t = end
        return stop

    def _lifts(self, stamps: np.ndarray) -> np.ndarray:
        """The running lift at each of ``stamps`` after ``self.lift``:
        ``lift_k = max(planned_k, release * lift_(k-1))`` (:meth:`target`), in closed
        form: ``lift_k = r^k max(lift r, max_(j <= k) planned_j r^-j)``, in logs."""
        planned = np.zeros(len(stamps)) if self._lift_plan is None else np.interp(stamps, self._plan_x, self._lift_plan)
        log_r = np.log(self.release)
        k = np.arange(len(stamps))
        with np.errstate(divide="ignore"):
            scaled = np.log(planned) - k * log_r
            scaled[0] = max(scaled[0], np.log(self.lift * self.release))
        return np.exp(np.maximum.accumulate(scaled) + k * log_r)

    @property
    def reaction_frequencies(self) -> tuple[float, float]:
        """Angular frequencies (rad/s) of the collision and footskate reaction springs
        (``COLLISION_HZ``; ``FOOTSKATE_HZ``, at most ``STABLE_STEP`` per frame)."""
        return 2 * np.pi * COLLISION_HZ, min(2 * np.pi * FOOTSKATE_HZ, STABLE_STEP * self.fps)

    def forces(self, t: int, perturbations: list[np.ndarray],
               lags: list[np.ndarray] | None = None) -> list[np.ndarray | None]:
        """DOF forces ``(n,)`` for the coming frame, one per stepper.

        The corrected target already satisfies the constraints, so the reaction forces
        answer what the bundles' perturbation (``(2, n)``, their response to forces)
        does to the constrained points: a push that would drag a planted foot or
        drive a hand into an obstacle is resisted there. The collision reaction also
        answers each stepper's ``lags`` (``(2, n)``, :meth:`OnlineStepper.lag`): the
        bundles reach a target that was just pushed out of an obstacle a frame or two
        late, and the obstacle pushes back on what would still be inside it.
        """
        g = self.geometry
        if g is None or not g.rows:
            return [None for _ in perturbations]
        # The rows come in order: planted points, balls inside obstacles, pushed bones.
        plant, collide = slice(0, g.plants), slice(g.plants, g.plants + g.hits)
        push = slice(g.plants + g.hits + g.floors, g.rows)
        quiet = g.rows == g.plants + g.floors  # points kept out of the floor take no force
        if quiet and not any(p.any() for p in perturbations):
            return [None for _ in perturbations]  # planted feet and nothing moving them
        m = self.mean_weight
        w_col, w_fs = self.reaction_frequencies
        k_col, k_fs = m * w_col ** 2, m * w_fs ** 2
        c_fs = 2.0 * m * w_fs
        pushing = bool(g.pushed)
        if pushing:
            push_force = np.array([self.pushes[i].force if self.pushes[i].active(t) else np.zeros(3)
                                   for i in g.pushed]).reshape(-1, 3)
        out = []
        for j, pert in enumerate(perturbations):
            moved = g.jac @ pert[0]  # (k, 3) displacement of each point by the perturbation
            f = np.zeros_like(moved)
            if g.plants:
                vel = g.jac[plant] @ pert[1]
                fp = -k_fs * moved[plant] - c_fs * vel
                fp[:, self.up] = 0.0
                f[plant] = fp
            if g.hits:
                short = moved[collide] if lags is None else moved[collide] + g.jac[collide] @ lags[j][0]
                depth = g.depths - np.einsum("ki,ki->k", g.normals, short)
                f[collide] = k_col * np.maximum(depth, 0.0)[:, None] * g.normals
            if pushing:
                f[push] = push_force
            out.append(self.dof_forces(g.jac, f, g.falloff))
        return out

    def dof_forces(self, jac: np.ndarray, forces: np.ndarray, falloff: np.ndarray) -> np.ndarray:
        """DOF forces ``(n,)`` of Cartesian ``forces`` ``(k, 3)`` at points with Jacobian
        ``jac`` ``(k, 3, n)``: the weighted Jacobian transpose, ``falloff`` ``(k, n)``."""
        return np.einsum("kin,ki,kn->n", jac, forces, falloff) * self.column_scale

    def push_forces(self, pos: np.ndarray, bones: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """DOF forces ``(n,)`` of pushes ``forces`` ``(k, 3)`` on the heads of ``bones`` ``(k,)``
        in the pose of DOF values ``pos`` ``(n,)``: the batch bake's push path, for callers
        that push outside its loop (the live preview)."""
        world, axes, pivots = self.kin.frame(pos)
        jac = self.kin.jacobian(world[bones, :3, 3], bones, axes, pivots)
        return self.dof_forces(jac, forces, self.kin.falloff(bones, self.jac_mult))

    def _decay(self, phi: np.ndarray) -> np.ndarray:
        """``(K, 2, n)``: the first row of ``Phi^k``, ``k = 0 .. K - 1``, for the bundles'
        one-frame transition ``phi`` ``(2, 2, n)``: the position a perturbation ``p`` has
        ``k`` frames on, left to itself, is ``rows[k, 0] p[0] + rows[k, 1] p[1]``. ``K``
        reaches until the slowest bundle's response has died to ``DECAYED`` (at most the
        longest wait). Computed once for each transition (the steppers share theirs)."""
        if self._decayed is not None and self._decayed[0] is phi:
            return self._decayed[1]
        # The slowest mode of any bundle: the spectral radius of its 2x2 block.
        tr, det = phi[0, 0] + phi[1, 1], phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]
        disc = np.sqrt((tr * tr / 4.0 - det).astype(np.complex128))
        rho = float(np.max(np.maximum(np.abs(tr / 2.0 + disc), np.abs(tr / 2.0 - disc)), initial=0.0))
        horizon = self.max_frames_waited if rho >= 1.0 else int(np.ceil(np.log(DECAYED) / np.log(max(rho, 1e-300))))
        horizon = max(2, min(horizon, self.max_frames_waited))
        rows = np.empty((horizon, 2, phi.shape[-1]))
        rows[0, 0], rows[0, 1] = 1.0, 0.0
        for k in range(1, horizon):  # a few hundred frames, once: row_k = row_(k-1) @ Phi per DOF
            rows[k, 0] = rows[k - 1, 0] * phi[0, 0] + rows[k - 1, 1] * phi[1, 0]
            rows[k, 1] = rows[k - 1, 0] * phi[0, 1] + rows[k - 1, 1] * phi[1, 1]
        self._decayed = (phi, rows)
        return rows

    def _excursions(self, perturbation: np.ndarray, phi: np.ndarray, rows: list[int]) -> np.ndarray:
        """How far ``(k,)`` each pushed point of the push ``rows`` is off the capture, now or
        at any later frame, as the perturbation ``(2, n)`` (position and velocity) evolves
        by itself from now on (``phi``: the bundles' one-frame transition). A point just
        pushed has barely moved, but its velocity carries it out to its peak: this sees
        the peak coming, and an overshoot past the capture too."""
        decay = self._decay(phi)
        future = decay[:, 0] * perturbation[0] + decay[:, 1] * perturbation[1]  # (K, n) positions
        moved = np.einsum("rin,kn->rki", self.geometry.jac[rows], future)  # (k, K, 3) offsets of the points
        return np.sqrt(np.einsum("rki,rki->rk", moved, moved).max(axis=1))

    def _recovery(self, t: int, perturbation: np.ndarray, phi: np.ndarray, baseline: bool) -> Iterator[tuple[int, float]]:
        """The recovery rule, the same for the result and the baseline: a push has recovered
        once it has ended and its pushed point is within the recovery threshold and stays
        there (:meth:`_excursions`: the bundles bring it back with their own dynamics), or
        once it has waited ``MAX_WAIT_SECONDS``. Marks each push that recovers at ``t``;
        yields ``(push index, excursion)`` of every push still out."""
        g = self.geometry
        if g is None:
            return
        watched = [(row, k) for row, k in g.push_rows()
                   if (self.pushes[k].baseline_recovered_at if baseline else self.pushes[k].recovered_at) is None]
        if not watched:
            return
        thr = self.settings.recovery_threshold * self.size
        far = self._excursions(perturbation, phi, [row for row, _ in watched])
        for (_, k), excursion in zip(watched, far):  # the few pushes
            push = self.pushes[k]
            if not push.active(t) and (excursion < thr or t - push.start > self.max_frames_waited):
                if baseline:
                    push.baseline_recovered_at = t
                else:
                    push.recovered_at = t
            else:
                yield k, float(excursion)

    def rate(self, t: int, perturbation: np.ndarray, phi: np.ndarray) -> float:
        """Time-stamp speed factor in [0, 1] for the result's ``perturbation`` ``(2, n)``
        under the bundles' one-frame transition ``phi`` ``(2, 2, n)``: the clock slows
        while a pushed point is, or is still going to be, more than the recovery threshold
        off the capture, stands still beyond twice that, and runs again once it is back."""
        thr = self.settings.recovery_threshold * self.size
        rate = 1.0
        for _, excursion in self._recovery(t, perturbation, phi, baseline=False):
            rate = min(rate, float(np.clip((2.0 * thr - excursion) / thr, 0.0, 1.0)))
        return rate

    def watch_baseline(self, t: int, perturbation: np.ndarray, phi: np.ndarray) -> None:
        """Record when the baseline's pushed points come back, by :meth:`rate`'s rule (the
        baseline does not hold the time stamp)."""
        for _ in self._recovery(t, perturbation, phi, baseline=True):
            pass

    @property
    def waiting(self) -> bool:
        return any(p.recovered_at is None for p in self.pushes)

    def recovery_frames(self, baseline: bool = False) -> list[int | None]:
        """Frames from each push's start until the result (or baseline) was back; None: never."""
        ends = [p.baseline_recovered_at if baseline else p.recovered_at for p in self.pushes]
        return [None if end is None else end - p.start for end, p in zip(ends, self.pushes)]


def track_constraint_figures(env: Environment, pose, pts: np.ndarray, stamps: np.ndarray,
                             series: dict[str, np.ndarray] | None = None) -> dict:
    """Foot slide, ground and obstacle penetration of one track, in body sizes, from its
    joint positions ``pts`` ``(F, P, 3)`` (:meth:`Skeleton.points` in body sizes: the
    contact points are among them) and, for the obstacles, its poses ``pose``.

    Contacts are the ones detected on the capture, at each output frame's time stamp:
    the same planted frames judge the input, the baseline and the result. If given,
    ``series`` receives the per-frame ground and obstacle depths (where there is a
    ground or there are obstacles), for the worst-frame report.
    """
    up = env.up
    frames_src = np.clip(np.rint(stamps).astype(np.int64), 0, len(env.contacts.planted) - 1)
    planted = env.contacts.planted[frames_src]  # (T, K)
    both = planted[1:] & planted[:-1]
    slide = np.zeros(env.contacts.count)
    if env.contacts.count:
        step = np.diff(pts[:, point_index(env.sk, env.contacts.bones)], axis=0)
        step[..., up] = 0.0
        slide = (np.linalg.norm(step, axis=-1) * both[:len(step)]).sum(axis=0)
    body = env.capture.body_points
    lowest = pts[:, body, up].min(axis=1) if body.any() else np.full(len(pts), np.inf)
    depth_max = []
    if env.obstacles is not None:
        for s in range(0, pose.frame_count, FK_CHUNK):
            depth_max.append(env.obstacle_depths(env.sk.world_transforms(*pose.chunk(s, s + FK_CHUNK))).max(axis=1))
    per_bone: dict[str, float] = {}
    for k, bone_name in enumerate(env.contacts.names):
        per_bone[bone_name] = per_bone.get(bone_name, 0.0) + float(slide[k])
    ground_pen = np.maximum(0.0, env.ground / env.size - lowest) if env.ground is not None else np.zeros(1)
    obstacle = np.concatenate(depth_max) / env.size if depth_max else np.zeros(1)
    if series is not None:
        if env.ground is not None:
            series["ground_penetration"] = ground_pen
        if depth_max:
            series["obstacle_penetration"] = obstacle
    return {
        "foot_slide": float(slide.sum()),
        "foot_slide_per_bone": per_bone,
        "ground_penetration_max": float(ground_pen.max()),
        "ground_penetration_mean": float(ground_pen.mean()),
        "obstacle_penetration_max": float(obstacle.max()),
        "obstacle_penetration_mean": float(obstacle.mean()),
    }
