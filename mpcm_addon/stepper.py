"""Online stepper: one observation in, one pose out, O(DOFs) per frame.

The batch bake drives this same object frame by frame, so environmental forces and
a live mode plug into one loop.
"""

from __future__ import annotations

import numpy as np

from .bundles import DiscreteBundles
from .matchers import Matcher

MODES = ("mpcm", "baseline")


class OnlineStepper:
    def __init__(self, bundles: DiscreteBundles, matcher: Matcher | None, mode: str = "mpcm") -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; use one of {', '.join(MODES)}")
        if mode == "mpcm" and matcher is None:
            raise ValueError("mpcm mode needs a matcher")
        self.bundles = bundles
        self.matcher = matcher
        self.mode = mode
        self.state = np.zeros((2, bundles.size))
        self.desired = np.zeros((2, bundles.size))

    def reset(self, observation: np.ndarray) -> None:
        """Start on the capture: state = observation ``(2, n)``."""
        self.state = np.array(observation, dtype=np.float64)
        if self.matcher is not None:
            self.matcher.reset()

    def step(self, now: np.ndarray, target: np.ndarray, force: np.ndarray | None = None) -> np.ndarray:
        """Advance one frame and return the new state ``(2, n)``.

        ``now`` is the observation at the current time stamp, ``target`` the one at the
        next; ``force`` (n,) is the environmental force on each DOF for this frame.
        In ``mpcm`` mode the matcher offsets the desired state so that the predicted
        next state meets ``target``; in ``baseline`` mode the bundles chase ``target``
        directly.
        """
        if self.mode == "baseline":
            self.desired = target
        else:
            free = self.bundles.predict(self.state, now, force)
            self.desired = now + self.matcher.solve(target - free)
        self.state = self.bundles.predict(self.state, self.desired, force)
        return self.state
