"""Obstacles placed from a clip's own motion."""

from __future__ import annotations


def punch_box(skeleton, motion, depth: float = 0.10):
    """A box in the way of the right hand's furthest reach, entered by ``depth`` body sizes.

    Returns ``(box, world)``: the engine obstacle and the capture's world transforms.
    """
    import numpy as np

    from mpcm_addon.obstacles import MeshObstacle
    from sample_scenes.shapes import box_mesh

    size = skeleton.size()
    world = skeleton.world_transforms(motion.quats, motion.locs)
    hand = world[:, skeleton.index("rHand"), :3, 3]
    reach = hand - world[:, 0, :3, 3]
    reach[:, 1] = 0.0
    far = int(np.argmax(np.linalg.norm(reach, axis=1)))
    direction = reach[far] / np.linalg.norm(reach[far])
    half = 0.15 * size
    centre = hand[far] + direction * (half - depth * size)
    return MeshObstacle(*box_mesh(centre - half, centre + half), "box"), world


class OrientedBox:
    """A box of half extents ``half`` ``(3,)`` about ``centre`` along the columns of ``axes``
    ``(3, 3)``: its mesh for the engine, and the depth of points inside it computed here,
    from its planes (the tests' own measure, not the engine's)."""

    FACES = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]

    def __init__(self, centre, axes, half) -> None:
        import numpy as np

        self.centre, self.axes, self.half = np.asarray(centre, float), np.asarray(axes, float), np.asarray(half, float)

    def obstacle(self, name: str = "box"):
        import numpy as np

        from mpcm_addon.obstacles import MeshObstacle

        corners = (np.array(list(np.ndindex(2, 2, 2)), dtype=float) * 2 - 1) * self.half
        vertices = corners @ self.axes.T + self.centre
        triangles = [(a, b, c) for a, b, c, d in self.FACES] + [(a, c, d) for a, b, c, d in self.FACES]
        return MeshObstacle(vertices, np.array(triangles), name)

    def depth(self, points):
        """``(...)`` how far each point ``(..., 3)`` is inside (0 outside)."""
        import numpy as np

        local = (np.asarray(points) - self.centre) @ self.axes
        inside = np.all(np.abs(local) < self.half, axis=-1)
        return np.where(inside, np.min(self.half - np.abs(local), axis=-1), 0.0)

    def below_top(self, points, up: int):
        """``(...)`` how far each point ``(..., 3)`` inside is below the box's top along the
        ``up`` axis (0 outside): what stepping over an obstacle on the floor calls for."""
        import numpy as np

        top = self.centre[up] + np.abs(self.axes[up]) @ self.half
        return np.where(self.depth(points) > 0.0, top - np.asarray(points)[..., up], 0.0)


def _frame_of(direction, up: int):
    """A right-handed frame ``(3, 3)`` whose first column is ``direction`` (unit) and whose
    last is as near the ``up`` axis as it can be."""
    import numpy as np

    n = direction / np.linalg.norm(direction)
    up_vec = np.eye(3)[up]
    side = np.cross(up_vec, n)
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.eye(3)[(up + 1) % 3]
    return np.stack([n, side, np.cross(n, side)], axis=1)


def clip_joints(bvh):
    """The joints of a parsed clip as the engine's BVH reader has them: ``(points (F, P, 3),
    body size, up axis, floor height)`` (the floor: the lowest joint's height, 2nd percentile)."""
    import numpy as np

    sk, motion = bvh.skeleton(), bvh.motion()
    points = sk.points(motion.quats, motion.locs)
    up = sk.up_axis
    floor = float(np.percentile(points[:, :, up].min(axis=1), 2))
    return points, sk.size(), up, floor


def _steady_speed(points):
    """Per-frame step of every joint ``(F, P)`` (frame f: from f - 1), with cuts and pops (a
    frame whose largest step is over 10x the 90th percentile) and the clip's first tenth
    and last twentieth left out."""
    import numpy as np

    step = np.zeros(points.shape[:2])
    step[1:] = np.linalg.norm(np.diff(points, axis=0), axis=2)
    largest = step.max(axis=1)
    step[largest > 10 * np.percentile(largest[1:], 90)] = 0.0
    step[: len(step) // 10] = 0.0
    step[-(len(step) // 20 or 1):] = 0.0
    return step


def passage_box(points, size, up, floor, depth: float = 0.10):
    """A box of 30% of body size where the clip's fastest joint above the floor passes,
    entered by ``depth`` body sizes along the joint's motion and off the floor; None if
    no joint passes high enough. Returns ``(box, joint, frame)``."""
    import numpy as np

    half = 0.15 * size
    speed = _steady_speed(points)
    order = np.argsort(-speed, axis=None)[:4000]
    for flat in order:
        f, j = np.unravel_index(flat, speed.shape)
        if f == 0 or speed[f, j] <= 0.0:
            break
        move = points[f, j] - points[f - 1, j]
        axes = _frame_of(move, up)
        centre = points[f, j] + (half - depth * size) * axes[:, 0]
        box = OrientedBox(centre, axes, np.full(3, half))
        corners = (np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1) * half @ axes.T + centre
        if corners[:, up].min() > floor + 0.02 * size:
            return box, int(j), int(f)
    return None


def foot_path_boxes(points, size, up, floor):
    """Obstacles on the floor in the way of the clip's fastest foot (the lowest joints: a
    walk's toes), where it swings low and fast: a block that the foot enters by 5% of body
    size from above, and a hurdle across the path (wider than the body, thin along it) as
    high as the foot there plus 4%, 4% of body size thick. None if no foot swings (a hand, a standing take).
    Returns ``{"block": (box, joint, frame), "hurdle": (box, joint, frame)}``."""
    import numpy as np

    mean_height = points[:, :, up].mean(axis=0) - floor
    feet = np.flatnonzero(mean_height < 0.08 * size)
    if not len(feet):
        return None
    speed = _steady_speed(points)[:, feet]
    height = points[:, feet, up] - floor
    horizontal = points.copy()
    horizontal[..., up] = 0.0
    swing = (height > 0.015 * size) & (height < 0.08 * size) & (speed > 0.5 * np.percentile(speed[speed > 0], 99)) \
        if (speed > 0).any() else np.zeros_like(speed, dtype=bool)
    if not swing.any():
        return None
    f, k = np.unravel_index(np.argmax(np.where(swing, speed, 0.0)), speed.shape)
    j = int(feet[k])
    move = horizontal[f, j] - horizontal[f - 1, j]
    if np.linalg.norm(move) < 1e-9:
        return None
    axes = _frame_of(move, up)
    top = height[f, k] + 0.05 * size
    lift = np.eye(3)[up]
    block = OrientedBox(points[f, j] - (height[f, k] - 0.5 * top + 0.01 * size) * lift, axes,
                        np.array([0.06 * size, 0.06 * size, 0.5 * top + 0.01 * size]))
    bar_top = height[f, k] + 0.04 * size
    hurdle = OrientedBox(points[f, j] - (height[f, k] - 0.5 * bar_top + 0.01 * size) * lift, axes,
                         np.array([0.02 * size, 0.4 * size, 0.5 * bar_top + 0.01 * size]))
    return {"block": (block, j, int(f)), "hurdle": (hurdle, j, int(f))}
