"""Provider: the observation (DOF values and velocities) at a time stamp.

The time stamp ``xi`` is measured in source frames. Each output frame advances it by
the speed factor (0.5-2.0). DOFs are continuous rotation vectors, so linear
interpolation between neighbouring frames is consistent with the representation.
"""

from __future__ import annotations

import numpy as np

SPEED_RANGE = (0.5, 2.0)


class Provider:
    def __init__(self, dofs: np.ndarray, fps: float, speed: float = 1.0) -> None:
        if not SPEED_RANGE[0] <= speed <= SPEED_RANGE[1]:
            raise ValueError(f"speed must be between {SPEED_RANGE[0]} and {SPEED_RANGE[1]}, got {speed}")
        if len(dofs) < 2:
            raise ValueError("a motion needs at least 2 frames")
        self.dofs = np.asarray(dofs, dtype=np.float64)
        self.fps = float(fps)
        self.speed = float(speed)
        # d(theta)/d(source frame) * fps: velocity per second at speed 1.
        self.rates = np.gradient(self.dofs, axis=0) * self.fps

    @property
    def last(self) -> float:
        return float(len(self.dofs) - 1)

    def time_stamps(self) -> np.ndarray:
        """Time stamps of every output frame for a constant speed."""
        count = int(np.floor(self.last / self.speed + 1e-9)) + 1
        return np.minimum(np.arange(count) * self.speed, self.last)

    def observe(self, xi: np.ndarray | float) -> np.ndarray:
        """Observation ``(..., 2, n)``: value and velocity (per output second) at ``xi``."""
        xi = np.clip(np.asarray(xi, dtype=np.float64), 0.0, self.last)
        i0 = np.minimum(np.floor(xi).astype(np.int64), len(self.dofs) - 2)
        frac = (xi - i0)[..., None]
        pos = self.dofs[i0] * (1.0 - frac) + self.dofs[i0 + 1] * frac
        vel = (self.rates[i0] * (1.0 - frac) + self.rates[i0 + 1] * frac) * self.speed
        return np.stack((pos, vel), axis=-2)
