"""Keeping the body out of obstacles over a whole take, changing it only as much as it must.

The body meets obstacles through balls (:class:`CollisionBalls`): one at every joint and
end of a body bone (helper bones, a ground-projected ``joint_Root`` at the origin or a
footsteps bone, are not body), of a small radius by default. A skeleton has no skin, so
its joints are what it has; a bone given a radius (``ConstraintSettings.capsule_radii``:
a limb's thickness) is a capsule, balls of that radius along its whole length.

Where a pose's balls are inside an obstacle, :meth:`Clearance.solve` finds the least
motion of the body's joints that takes them out: the DOF change that minimises the sum of
every joint's squared displacement subject to every ball's signed distance being at
least its radius. Least joint motion, not least DOF change: a DOF near the root moves
everything below it, so it is spent only where nothing nearer the contact will do, and
each joint leaves by the way that is nearest for it and for the joints it moves with.
The solve is a sequential quadratic programme: each round linearises the joints'
displacement and the signed distances (their normals) at the pose so far, solves the
quadratic programme (:func:`_least_behind`) and takes as much of the step as lowers the
displacement plus a penalty on what is still inside (a line search), so rounds converge
where a ball near an obstacle's middle changes its nearest face.

A frame starts from the frame before's correction (the limb stays on the side it was
on: a box it swings into pushes it back the way it came), and also from nothing when
that costs markedly more than the contacts ask, so a limb that passes right through (a
hand swinging past a box as the body walks on) is not dragged along behind it.
:meth:`Clearance.plan` solves every frame of a whole take where something is inside, and
eases each stretch of corrections in before it and out after it.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from .kinematics import PoseKinematics
from .skeleton import FK_CHUNK, Skeleton

# The proxy.
BALL_RADIUS = 0.005  # body sizes: a joint's ball, where its bone is given no radius
CAPSULE_SAMPLES = 5  # balls along a bone given a radius, its ends included
CLEAR_MARGIN = 1e-3  # body sizes: a ball is taken this far beyond its radius
CONTACT_TOLERANCE = 1e-4  # body sizes: a shallower contact is none
# The solve of one pose.
NEAR_BAND = 0.02  # body sizes: balls this near an obstacle join a round's rows (a step does not push them in)
SOLVE_ROUNDS = 8  # rounds of the quadratic programme per pose at most
SETTLED = 1e-3  # radians (or body sizes): a round that changes no DOF more than this ends it, once out
LINE_STEPS = 5  # halvings of a round's step the line search tries
PENALTY = 10.0  # the line search's price of a body size inside, per joint of the body
GN_DAMPING = 1e-3  # damping of a round, relative to the mean of its normal matrix's diagonal
SLACK_COST = 1e4  # how much more a row's shortfall costs than the motion that would meet it
STEP_LIMIT = 1.0  # radians (or body sizes): the largest DOF change of one round
# Regularisation of the least-motion solve, relative to moving every joint point: a DOF
# that moves no point (a twist about a bone's own axis, at its tip) costs this much.
REGULARISATION = 1e-4
ROOT_COST = 0.5  # moving the travelling root costs this many times what it moves the joints, on top
# The objective's norm of the joints' displacements (2: least squares), its floor and its
# least scale (body sizes): a higher norm leans to the least largest displacement.
MOTION_NORM, NORM_FLOOR, NORM_SCALE = 2, 0.05, 0.01
POLISH_NORM = 8  # the norm a hard frame's answers are polished with
# The choice among starts, frame by frame.
COLD_GAIN = 0.9  # another start replaces the frame before's answer when it moves the joints at most this share
# An answer that leaves a ball no deeper than this (body sizes; its joint is still out)
# will do: a finishing pass takes up the rest.
LEFT_INSIDE = 0.004
# A frame is hard when its best answer moves a joint more than HARD_SHARE times as far as
# its deepest ball is in, and EASY body sizes: it also tries the whole body stepped aside.
HARD_SHARE, EASY = 1.3, 0.01
SHIFT_MOST, SHIFT_STEPS = 0.6, 60  # the shift starts' longest move (body sizes), in as many steps
SHIFT_WAYS, SHIFT_SHARES = 6, (0.5, 1.0)  # the shift starts' ways out at most, and the shares of the move
REACH_WEIGHT, REACH_ROUNDS = 10.0, 4  # the reach start's weight of an inside joint, and its rounds
EASE_SECONDS = 0.15  # a correction rises this long before a limb reaches an obstacle, and falls after


class CollisionBalls:
    """The body's collision proxies against an obstacle set (``obstacles.ObstacleSet``):
    the first :attr:`joint_count` balls are the joints (every bone's head, then the tips
    of those with one), then the balls along the bones given a radius."""

    def __init__(self, skeleton: Skeleton, obstacles, size: float, radii: dict[str, float] | None = None,
                 helpers=()) -> None:
        self.obstacles, self.size = obstacles, size
        body = ~np.isin(np.arange(skeleton.bone_count), np.asarray(helpers, dtype=np.int64))
        heads = np.arange(skeleton.bone_count)
        tipped = np.flatnonzero(skeleton.has_tip)
        radius_of = np.full(skeleton.bone_count, BALL_RADIUS * size)
        given = np.zeros(skeleton.bone_count, dtype=bool)
        for name, value in (radii or {}).items():
            bone = skeleton.names.index(name)
            radius_of[bone], given[bone] = float(value), True
        # A capsule from a bone given a radius to each of its body children's heads (and to its tip).
        links = np.flatnonzero(body & (skeleton.parents >= 0) & given[np.maximum(skeleton.parents, 0)]
                               & (np.linalg.norm(skeleton.rest_offset, axis=1) > 1e-9))
        inner = np.linspace(0.0, 1.0, CAPSULE_SAMPLES)[1:-1]
        self._heads, self._tipped = heads, tipped
        self._tip_h = np.concatenate((skeleton.tips[tipped], np.ones((len(tipped), 1))), axis=1)[:, :, None]
        given_tips = tipped[given[tipped]]
        self._link_child = np.repeat(links, len(inner))
        self._link_along = np.tile(inner, len(links))
        self._link_tip = np.repeat(given_tips, len(inner))
        self._tip_along = np.tile(inner, len(given_tips))
        self._link_tip_h = self._tip_h[np.searchsorted(tipped, self._link_tip)]
        link_owner = skeleton.parents[self._link_child]
        self.joint_count = len(heads) + len(tipped)
        self.bones = np.concatenate((heads, tipped, link_owner, self._link_tip)).astype(np.int64)
        self.radius = radius_of[self.bones]
        # A helper's balls (a footsteps bone on the floor) are not body: never pushed out,
        # only kept from being pushed in by a correction of the body.
        self.helper = ~body[self.bones]
        lo, hi = obstacles.bounds
        self._lo, self._hi = lo, hi
        self._reach = float(self.radius.max(initial=0.0))

    def __len__(self) -> int:
        return len(self.bones)

    def positions(self, world: np.ndarray) -> np.ndarray:
        """Ball centres ``(..., K, 3)`` for world transforms ``(..., B, 4, 4)``."""
        heads = world[..., self._heads, :, :][..., :3, 3]  # (two steps: mixed indices would reorder axes)
        tips = (world[..., self._tipped, :3, :] @ self._tip_h)[..., 0]
        parts = [heads, tips]
        if len(self._link_child):
            a = world[..., self.bones[self.joint_count:self.joint_count + len(self._link_child)], :, :][..., :3, 3]
            b = world[..., self._link_child, :, :][..., :3, 3]
            parts.append(a + self._link_along[:, None] * (b - a))
        if len(self._link_tip):
            a = world[..., self._link_tip, :, :][..., :3, 3]
            end = (world[..., self._link_tip, :3, :] @ self._link_tip_h)[..., 0]
            parts.append(a + self._tip_along[:, None] * (end - a))
        return np.concatenate(parts, axis=-2)

    def signed(self, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance less radius ``(..., K)`` (negative: inside by that much) and the
        outward normals ``(..., K, 3)`` of the balls at ``centres`` ``(..., K, 3)`` (all of
        them, in :meth:`positions`' order); balls far
        from every obstacle (beyond the obstacles' box grown by the largest radius and
        ``NEAR_BAND``) are not queried (+inf)."""
        flat = centres.reshape(-1, 3)
        grow = self._reach + NEAR_BAND * self.size
        near = np.flatnonzero(((flat >= self._lo - grow) & (flat <= self._hi + grow)).all(axis=1))
        clear = np.full(len(flat), np.inf)
        normal = np.zeros((len(flat), 3))
        if len(near):
            d, n = self.obstacles.signed_distance(flat[near])
            clear[near] = d - self.radius[near % len(self.radius)]
            normal[near] = n
        return clear.reshape(centres.shape[:-1]), normal.reshape(centres.shape)

    def depths(self, world: np.ndarray) -> np.ndarray:
        """Penetration depth ``(F, K)`` of every ball in every frame of ``world`` ``(F, B, 4, 4)``
        (zero for a helper's: not body)."""
        return np.where(self.helper, 0.0, np.maximum(0.0, -self.signed(self.positions(world))[0]))

    def contacts(self, world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Balls inside an obstacle in one pose ``world`` ``(B, 4, 4)``: indices ``(h,)``,
        push-out normals ``(h, 3)``, depths ``(h,)`` and centres ``(h, 3)``."""
        centres = self.positions(world)
        clear, normal = self.signed(centres)
        hit = np.flatnonzero((clear < -CONTACT_TOLERANCE * self.size) & ~self.helper)
        return hit, normal[hit], -clear[hit], centres[hit]


class Clearance:
    """Least-joint-motion corrections that keep a body's balls out of obstacles."""

    def __init__(self, kin: PoseKinematics, balls: CollisionBalls, fps: float, movable: np.ndarray,
                 travel: np.ndarray | None = None) -> None:
        """``movable`` ``(n,)``: the DOFs a correction may change (the joints' rotations and
        the travelling root's location: never a bone's length, which a capture holds);
        ``travel``: the travelling root's three location DOFs, if it has them."""
        self.kin, self.balls, self.fps, self.movable, self._travel = kin, balls, fps, movable, travel
        self.size = balls.size
        layout = kin.layout
        # A rotation DOF turns points a body size away by its own value; a location DOF moves them by it.
        self._reg = np.where(layout.is_rotation, self.size ** 2, 1.0) * REGULARISATION * balls.joint_count
        self._scale = np.where(layout.is_rotation, 1.0, 1.0 / self.size)
        if travel is not None:
            # The root carries the whole body, planted feet and all: moving it costs as much
            # again as the joints it moves, so a limb clears an obstacle by itself where it can.
            self._reg[travel] += ROOT_COST * balls.joint_count

    def allowances(self, x: np.ndarray) -> np.ndarray:
        """``(T, K)`` how far in each ball of the poses of DOF values ``x`` ``(T, n)`` may stay:
        a helper's as far as it is there (it is not body: never pushed out, only kept
        from being pushed in), a body ball not at all."""
        out = np.zeros((len(x), len(self.balls)))
        if not self.balls.helper.any():
            return out
        for s in range(0, len(x), FK_CHUNK):
            clear = self.balls.signed(self.balls.positions(self.kin.world_many(x[s:s + FK_CHUNK])))[0]
            out[s:s + FK_CHUNK] = np.where(self.balls.helper, np.maximum(0.0, -clear), 0.0)
        return out

    def inside(self, x: np.ndarray, allowed: np.ndarray, tol: float | None = None) -> np.ndarray:
        """``(T,)`` which poses of DOF values ``x`` ``(T, n)`` have a ball further inside an
        obstacle than ``allowed`` ``(T, K)`` (by more than ``tol``, by default ``CONTACT_TOLERANCE``)."""
        out = np.zeros(len(x), dtype=bool)
        tol = CONTACT_TOLERANCE * self.size if tol is None else tol
        for s in range(0, len(x), FK_CHUNK):
            clear = self.balls.signed(self.balls.positions(self.kin.world_many(x[s:s + FK_CHUNK])))[0]
            out[s:s + FK_CHUNK] = (clear + allowed[s:s + FK_CHUNK] < -tol).any(axis=1)
        return out

    def _state(self, x: np.ndarray, delta: np.ndarray, allowance: np.ndarray, directions: bool = True):
        """The pose ``x + delta``: its transforms, DOF axes and pivots (None without
        ``directions``: :meth:`PoseKinematics.directions` adds them while this is the last
        pose computed), ball centres, their clearances (negative inside; ``allowance``
        added: how far in a ball may stay) and normals."""
        world, axes, pivots = self.kin.frame(x + delta, directions=directions)
        centres = self.balls.positions(world)
        clear, normal = self.balls.signed(centres)
        return world, axes, pivots, centres, clear - CLEAR_MARGIN * self.size + allowance, normal

    def _weights(self, joints: np.ndarray, origin: np.ndarray, scale: float, norm: float) -> np.ndarray:
        """``(J,)`` each joint's weight in the least-motion objective: ``(|d / s|^2 + f)^((p-2)/2)``
        of its displacement ``d``, ``s`` the ``scale`` the contacts ask (the deepest ball)
        and ``f = NORM_FLOOR``, so the objective leans to the ``p``-norm (``MOTION_NORM``) of
        the displacements, their largest: what a viewer sees is the joint that moves most,
        and a whole limb moved a little is less than one joint thrown."""
        d2 = np.sum((joints - origin) ** 2, axis=1) / scale ** 2
        return (d2 + NORM_FLOOR) ** (0.5 * (norm - 2))

    def _merit(self, centres: np.ndarray, clear: np.ndarray, origin: np.ndarray, scale: float, norm: float) -> float:
        """What the line search lowers: the joints' squared displacement from ``origin`` and
        a penalty on what is still inside (body sizes)."""
        joints = centres[:self.balls.joint_count]
        squared = np.sum((joints - origin) ** 2, axis=1)
        moved = float(np.sum(self._weights(joints, origin, scale, norm) * squared)) / self.size ** 2
        inside = float(np.maximum(0.0, -clear).sum()) / self.size
        return moved + PENALTY * self.balls.joint_count * inside

    def solve(self, x: np.ndarray, allowance: np.ndarray, start: np.ndarray | None = None,
              norm: float = MOTION_NORM, costs: list | None = None) -> np.ndarray:
        """The least-joint-motion DOF change ``(n,)`` that takes every ball of the pose ``x``
        ``(n,)`` out of the obstacles (``CLEAR_MARGIN`` beyond its radius; ``allowance``
        ``(K,)``: how far in a ball may stay, :meth:`allowances`), from ``start`` (a
        neighbouring frame's answer) or from nothing. ``costs``: receives the answer's
        :meth:`_cost` (from the solve's last pose, no second look)."""
        kin, balls = self.kin, self.balls
        tol = CONTACT_TOLERANCE * self.size
        band = NEAR_BAND * self.size
        origin = balls.positions(kin.frame(x, directions=False)[0])
        raw = balls.signed(origin)[0] - CLEAR_MARGIN * self.size
        # What the contacts ask: the deepest ball of x, the scale of the objective's norm.
        scale = max(float(-(raw + allowance).min(initial=0.0)), NORM_SCALE * self.size)
        origin = origin[:balls.joint_count]
        delta = np.zeros_like(x) if start is None else start.copy()
        world, axes, pivots, centres, clear, normal = self._state(x, delta, allowance)
        merit = self._merit(centres, clear, origin, scale, norm)
        for _ in range(SOLVE_ROUNDS):
            rows = np.flatnonzero(clear < band)
            if not len(rows) and not delta.any():
                break
            bones = balls.bones[rows]
            sub = np.flatnonzero((kin.dofs_moving(bones) & self.movable) | (delta != 0.0))
            joints = centres[:balls.joint_count]
            weight = np.sqrt(self._weights(joints, origin, scale, norm))
            jp = kin.jacobian(joints, balls.bones[:balls.joint_count], axes, pivots)[:, :, sub] * weight[:, None, None]
            jp = jp.reshape(-1, len(sub))
            w = jp.T @ jp
            w.flat[:: len(sub) + 1] += self._reg[sub] + GN_DAMPING * np.trace(w) / len(sub)
            pull = -(jp.T @ ((joints - origin) * weight[:, None]).reshape(-1)) - self._reg[sub] * delta[sub]
            if len(rows):
                jr = kin.jacobian(centres[rows], bones, axes, pivots)[:, :, sub]
                a_rows = np.einsum("ki,kin->kn", normal[rows], jr)
                step = _least_behind(w, a_rows, -clear[rows], pull)
            else:
                step = np.linalg.solve(w, pull)
            longest = np.abs(step * self._scale[sub]).max(initial=0.0)
            if longest > STEP_LIMIT:
                step = step * (STEP_LIMIT / longest)
            # Line search: as much of the step as lowers the merit.
            for _ in range(LINE_STEPS):
                trial = delta.copy()
                trial[sub] += step
                state = self._state(x, trial, allowance, directions=False)
                trial_merit = self._merit(state[3], state[4], origin, scale, norm)
                if trial_merit < merit:
                    break
                step = 0.5 * step
            else:
                break  # no step lowers it: as good as it gets from here
            delta, merit = trial, trial_merit
            world, _, _, centres, clear, normal = state
            axes, pivots = kin.directions(world)  # the accepted pose is the last one computed
            if clear.min(initial=np.inf) > -tol and np.abs(step * self._scale[sub]).max(initial=0.0) < SETTLED:
                break
        if costs is not None:
            moved = float(np.linalg.norm(centres[:balls.joint_count] - origin, axis=1).max(initial=0.0)) \
                + self._root_move(delta)
            costs[:] = [moved, float(np.maximum(0.0, -(clear + CLEAR_MARGIN * self.size)).max(initial=0.0))]
        return delta

    def reach_start(self, x: np.ndarray) -> np.ndarray:
        """A start for :meth:`solve`: the DOF change that brings every joint inside an
        obstacle to the nearest point out of it and keeps the others where they are, as
        nearly as the skeleton allows (damped least squares, the inside joints weighing
        ``REACH_WEIGHT`` times as much): each joint's own least way out, which the solve
        then reconciles where a bone joins two that leave by different ways."""
        kin, balls = self.kin, self.balls
        jc = balls.joint_count
        world, axes, pivots = kin.frame(x)
        centres = balls.positions(world)
        clear, normal = balls.signed(centres)
        centres, normal = centres[:jc], normal[:jc]  # the joints are the first balls
        clear = clear[:jc] - CLEAR_MARGIN * self.size
        inside = (clear < 0.0) & ~balls.helper[:jc]
        delta = np.zeros_like(x)
        if not inside.any():
            return delta
        target = centres + np.where(inside, -clear, 0.0)[:, None] * normal
        weight = np.sqrt(np.where(inside, REACH_WEIGHT, 1.0))
        sub = np.flatnonzero(kin.dofs_moving(balls.bones[:jc][inside]) & self.movable)
        for _ in range(REACH_ROUNDS):
            jp = kin.jacobian(centres, balls.bones[:jc], axes, pivots)[:, :, sub] * weight[:, None, None]
            jp = jp.reshape(-1, len(sub))
            w = jp.T @ jp
            w.flat[:: len(sub) + 1] += self._reg[sub] + 0.01 * np.trace(w) / len(sub)
            step = np.linalg.solve(w, jp.T @ ((target - centres) * weight[:, None]).reshape(-1))
            longest = np.abs(step * self._scale[sub]).max(initial=0.0)
            if longest > STEP_LIMIT:
                step = step * (STEP_LIMIT / longest)
            delta[sub] += step
            world, axes, pivots = kin.frame(x + delta)
            centres = balls.positions(world)[:jc]
        return delta

    def shift_starts(self, x: np.ndarray, allowance: np.ndarray) -> list[np.ndarray]:
        """Starts for :meth:`solve`: the whole body moved by the travelling root along each
        way out the inside balls' normals give, by all and by half of the least move that
        way that takes every ball out (``SHIFT_SHARES``; a body that walks into an
        obstacle with its whole front steps aside, or part of the way, rather than each
        limb leaving by its own face). None without a root that travels, nor along a way
        with no such move within ``SHIFT_MOST`` body sizes."""
        loc = self._travel
        if loc is None:
            return []
        balls = self.balls
        world, axes, _ = self.kin.frame(x)
        centres = balls.positions(world)
        clear, normal = balls.signed(centres)
        inside = (clear < 0.0) & ~balls.helper
        if not inside.any():
            return []
        ways, count = np.unique(np.round(normal[inside], 1), axis=0, return_counts=True)
        ways = ways[np.argsort(-count, kind="stable")[:SHIFT_WAYS]]  # the ways most balls give
        ways = ways[np.linalg.norm(ways, axis=1) > 0.5]
        steps = np.linspace(0.0, SHIFT_MOST * self.size, SHIFT_STEPS + 1)[1:]  # (S,)
        starts = []
        for n in ways / np.linalg.norm(ways, axis=1, keepdims=True):  # a handful of ways
            moved = centres[None, :, :] + steps[:, None, None] * n  # (S, K, 3): every move at once
            free = (balls.signed(moved)[0] + allowance >= CLEAR_MARGIN * self.size).all(axis=1)
            if not free.any():
                continue
            for share in SHIFT_SHARES:
                delta = np.zeros_like(x)
                delta[loc] = np.linalg.solve(axes[loc].T, n * (steps[np.argmax(free)] * share))
                starts.append(delta)
        return starts

    def _best(self, x: np.ndarray, allowance: np.ndarray, starts: list, warm: bool, delta: np.ndarray | None = None,
              cost: tuple[float, float] = (np.inf, np.inf), norm: float = MOTION_NORM) -> tuple[np.ndarray, tuple]:
        """Of ``delta`` (its ``cost``) and the answers of :meth:`solve` from each of ``starts``
        (None: from nothing), the one that moves the joints least among those that leave
        at most ``LEFT_INSIDE`` inside (else the one that leaves least); ``warm``: the
        first start is the frame before's answer, which another must beat by ``COLD_GAIN``."""
        ok = LEFT_INSIDE * self.size
        for k, start in enumerate(starts):
            costs: list = []
            answer = self.solve(x, allowance, start, norm, costs)
            moved, left = costs
            gain = COLD_GAIN if warm and delta is not None else 1.0
            better = left <= max(cost[1], ok) and moved < gain * cost[0]
            if delta is None or better or (cost[1] > ok and left < cost[1]):
                delta, cost = answer, (moved, left)
        return delta, cost

    def _root_move(self, delta: np.ndarray) -> float:
        """What moving the travelling root by ``delta`` adds to an answer's cost: ``ROOT_COST``
        times the distance (the whole body, planted feet and all, slides that far)."""
        if self._travel is None:
            return 0.0
        return ROOT_COST * float(np.linalg.norm(delta[self._travel]))

    def _cost(self, x: np.ndarray, delta: np.ndarray, allowance: np.ndarray) -> tuple[float, float]:
        """The largest joint displacement of ``x + delta`` from ``x`` (and what moving the root
        adds, :meth:`_root_move`) and the deepest ball left inside."""
        kin, balls = self.kin, self.balls
        before = balls.positions(kin.frame(x, directions=False)[0])
        world = kin.frame(x + delta, directions=False)[0]
        after = balls.positions(world)
        moved = float(np.linalg.norm(after[:balls.joint_count] - before[:balls.joint_count], axis=1).max())
        left = float(np.maximum(0.0, -(balls.signed(after)[0] + allowance)).max(initial=0.0))
        return moved + self._root_move(delta), left

    def plan(self, x: np.ndarray, restarts: np.ndarray | None = None, allowed: np.ndarray | None = None,
             ease: bool = True) -> np.ndarray:
        """``(T, n)`` the correction of each pose of DOF values ``x`` ``(T, n)`` that takes it
        out of the obstacles (zero where nothing is inside), eased in before each stretch
        of corrections and out after it; ``restarts``: the frames where the take starts
        anew (cuts), across which no correction carries; ``allowed`` ``(T, K)``: how far in
        each ball may stay (:meth:`allowances`, of the poses before any correction; by
        default those of ``x``); ``ease``: False for a pass that finishes what one before
        left (a few frames a little inside, among frames already corrected and eased).

        Each frame is solved from the frame before's answer, from nothing and from each
        joint's own way out (:meth:`reach_start`); a hard frame, whose best answer moves
        a joint ``HARD_SHARE`` times as far as its deepest ball is in, also from the whole
        body stepped aside (:meth:`shift_starts`), the best so far and nothing again
        toward the least largest motion (``POLISH_NORM``), and then from the frame
        after's answer (a second sweep, backwards). The answer kept moves the joints least and leaves
        nothing inside (the frame before's unless another is markedly better: a limb
        keeps to its side)."""
        out = np.zeros_like(x)
        allowed = self.allowances(x) if allowed is None else allowed
        # A finishing pass takes up only what a pass before left deeper than will do.
        inside = self.inside(x, allowed, None if ease else LEFT_INSIDE * self.size)
        cut = np.zeros(len(x) + 1, dtype=bool)
        if restarts is not None:
            cut[:min(len(restarts), len(x))] = np.asarray(restarts[:len(x)], dtype=bool)
        costs = np.full((len(x), 2), np.inf)  # (largest joint motion, deepest left) of each frame's answer
        hard = np.zeros(len(x), dtype=bool)
        previous = None
        for t in np.flatnonzero(inside):
            if t == 0 or not inside[t - 1] or cut[t]:
                previous = None
            deepest = float(-(self.balls.signed(self.balls.positions(self.kin.frame(x[t], directions=False)[0]))[0]
                              + allowed[t]).min())
            # The frame before's answer first; where it will do (as good as a plain frame's),
            # nothing else is tried.
            delta, cost = None, (np.inf, np.inf)
            if previous is not None:
                delta, cost = self._best(x[t], allowed[t], [previous], True)
            if delta is None or cost[1] > LEFT_INSIDE * self.size or cost[0] > deepest * HARD_SHARE + EASY * self.size:
                starts = [None, self.reach_start(x[t])]
                delta, cost = self._best(x[t], allowed[t], starts, previous is not None, delta, cost)
            if ease and cost[0] > deepest * HARD_SHARE:  # (a finishing pass only tops up, near where it is)
                hard[t] = True
                shifts = self.shift_starts(x[t], allowed[t])
                delta, cost = self._best(x[t], allowed[t], shifts, False, delta, cost)
                delta, cost = self._best(x[t], allowed[t], [delta, None], False, delta, cost, POLISH_NORM)
            out[t], costs[t] = delta, cost
            previous = delta
        for t in np.flatnonzero(hard)[::-1]:  # backwards: from the frame after's answer
            if t + 1 < len(x) and inside[t + 1] and not cut[t + 1]:
                for norm in (MOTION_NORM, POLISH_NORM):
                    out[t], costs[t] = self._best(x[t], allowed[t], [out[t + 1]], False, out[t], tuple(costs[t]), norm)
        if not ease:
            return out
        eased = _eased_in_and_out(out, max(1, int(round(EASE_SECONDS * self.fps))), restarts)
        return self._bounded_ease(x, out, eased)

    def _bounded_ease(self, x: np.ndarray, solved: np.ndarray, eased: np.ndarray) -> np.ndarray:
        """``eased`` with each frame eased into (not solved itself) scaled so no joint moves
        more than it does on the solved frames next to it: a limb that swings fast turns
        the same DOF change into a larger motion elsewhere on its arc, and an ease must
        never move the body more than the contact it leads to."""
        added = np.flatnonzero(np.abs(eased - solved).max(axis=1) > 0.0)
        if not len(added):
            return eased
        solved_rows = np.flatnonzero(np.abs(solved).max(axis=1) > 0.0)
        reach = np.zeros(len(x))  # each solved frame's largest joint motion
        for t in solved_rows:
            reach[t] = self._cost(x[t], solved[t], np.zeros(len(self.balls)))[0]
        out = eased.copy()
        for t in added:  # the eased frames, a few around each stretch
            nearest = solved_rows[np.argmin(np.abs(solved_rows - t))]
            moved = self._cost(x[t], eased[t], np.zeros(len(self.balls)))[0]
            if moved > reach[nearest] > 0.0:
                out[t] = eased[t] * (reach[nearest] / moved)
        return out


def _eased_in_and_out(change: np.ndarray, width: int, restarts: np.ndarray | None) -> np.ndarray:
    """``change`` ``(T, n)``, given on the frames that need it (zero elsewhere), eased in over
    ``width`` frames before each stretch that needs it and out over as many after it
    (raised cosines of its first and last frames), never across a restart: a limb
    starts to go round an obstacle before it gets there, and comes back after. Where an
    ease meets another stretch, per DOF the larger in magnitude is kept."""
    frames = len(change)
    needed = np.abs(change).max(axis=1) > 0.0
    if not needed.any():
        return change
    cut = np.zeros(frames + 1, dtype=bool)
    if restarts is not None:
        n = min(len(restarts), frames)
        cut[:n] = np.asarray(restarts[:n], dtype=bool)
    out = change.copy()
    weights = 0.5 * (1.0 + np.cos(np.pi * np.arange(1, width + 1) / (width + 1)))  # (width,) from near 1 to near 0
    edges = np.diff(np.concatenate(([0], needed.astype(np.int8), [0])))
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):  # the stretches
        for k, w in enumerate(weights, start=1):
            before, after = start - k, stop - 1 + k
            if before >= 0 and not cut[before + 1:start + 1].any():
                out[before] = _larger(out[before], w * change[start])
            if after < frames and not cut[stop:after + 1].any():
                out[after] = _larger(out[after], w * change[stop - 1])
    return out


def _larger(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per element, whichever of ``a`` and ``b`` is larger in magnitude."""
    return np.where(np.abs(b) > np.abs(a), b, a)


def _least_behind(w: np.ndarray, a: np.ndarray, b: np.ndarray, g: np.ndarray | None = None) -> np.ndarray:
    """``argmin d' w d / 2 - g' d`` subject to ``a d >= b``: from the free minimum
    ``d0 = w^-1 g`` a least-distance problem solved by non-negative least squares (Lawson
    and Hanson's LDP): with ``u = L' e`` (``w = L L'``) it is the shortest ``u`` with
    ``G u >= b - a d0``, ``G = a L^-T``, and ``d = d0 + e``. Each row has a slack that
    costs ``SLACK_COST`` times as much as the motion, so rows that cannot all be met
    (to first order) are met as nearly as they can be instead of failing."""
    chol = np.linalg.cholesky(w)
    d0 = np.zeros(w.shape[0]) if g is None else np.linalg.solve(chol.T, np.linalg.solve(chol, g))
    short = b - a @ d0
    if short.max(initial=-np.inf) <= 0.0:
        return d0  # the free minimum meets every row
    g_rows = np.linalg.solve(chol, a.T).T  # a L^-T
    k, m = g_rows.shape
    g_rows = np.concatenate((g_rows, np.eye(k) / np.sqrt(SLACK_COST)), axis=1)  # the slacks' columns
    e = np.concatenate((g_rows.T, short[None, :]), axis=0)  # (m + k + 1, k)
    f = np.zeros(m + k + 1)
    f[-1] = 1.0
    y, _ = nnls(e, f, maxiter=50 * k)
    r = e @ y - f
    if abs(r[-1]) < 1e-12:
        return d0
    u = -r[:m] / r[-1]
    return d0 + np.linalg.solve(chol.T, u)
