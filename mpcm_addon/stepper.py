"""Online stepper: one observation in, one pose out, O(DOFs) per frame.

The batch bake drives this same object frame by frame, so environmental forces and
a live mode plug into one loop.

For the baseline and for the ``exact`` matcher the whole frame is linear in
``z = [x, y_now, y_next]``, so it is precomputed as one ``(2, 6)`` matrix per DOF
and a frame is a single batched product (a few microseconds for 100 DOFs). The
iterative ``gd``/``cg`` matchers run their iterations explicitly.

Environmental forces (paper eq. 15) act on the bundles through a separate
perturbation state, ``p+ = Phi p + g f``: the bundles are linear, so their response
to the forces adds to their tracking motion, and the matchers, which do not model
the forces, keep tracking the capture while the perturbation rises and decays with
the bundles' own mass, spring and LQR feedback. A push therefore deflects a heavy
chain further and for longer than a light one, and the recovery is smooth.
"""

from __future__ import annotations

import numpy as np

from .bundles import DiscreteBundles
from .matchers import Matcher

MODES = ("mpcm", "baseline")


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-DOF product of ``(i, j, n)`` and ``(j, k, n)`` blocks."""
    return np.einsum("ijn,jkn->ikn", a, b)


class OnlineStepper:
    def __init__(self, bundles: DiscreteBundles, matcher: Matcher | None, mode: str = "mpcm") -> None:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; use one of {', '.join(MODES)}")
        if mode == "mpcm" and matcher is None:
            raise ValueError("mpcm mode needs a matcher")
        self.bundles = bundles
        self.matcher = matcher
        self.mode = mode
        n = bundles.size
        self.state = np.zeros((2, n))
        self.nominal = np.zeros((2, n))  # the tracking motion the matcher sees
        self.perturbation = np.zeros((2, n))  # the response to environmental forces
        self._perturbed = False  # the perturbation is still alive (stepping it costs)
        self._z = np.zeros((6, n))
        self._linear = self._linear_map()
        # The iterative matchers converge to the exact one: its map predicts them.
        self._prediction = self._linear if self._linear is not None else self._linear_map(exact=True)

    def _linear_map(self, exact: bool = False) -> np.ndarray | None:
        """``(2, 6, n)`` map from ``[x, y_now, y_next]`` to the next state, if linear
        (with ``exact``: the exact matcher's map, whatever the solver)."""
        b = self.bundles
        n = b.size
        if self.mode == "baseline":
            # Desired state = the observation itself.
            return np.concatenate((b.phi, np.zeros((2, 2, n)), b.gamma), axis=1)
        if self.matcher.solver != "exact" and not exact:
            return None
        # delta = P (y_next - free), free = Phi x + Gamma y_now; x+ = free + Gamma delta.
        g = _matmul(b.gamma, self.matcher.exact_map)
        keep = np.eye(2)[:, :, None] - g
        return np.concatenate((_matmul(keep, b.phi), _matmul(keep, b.gamma), g), axis=1)

    def reset(self, observation: np.ndarray, dofs: np.ndarray | None = None) -> None:
        """Start on the capture: state = observation ``(2, n)``, no perturbation; with
        ``dofs`` (``(n,)`` bool), only those DOFs start again and the others go on."""
        if dofs is not None:
            self.nominal[:, dofs] = observation[:, dofs]
            self.perturbation[:, dofs] = 0.0
            self.state = self.nominal + self.perturbation
            if self.matcher is not None:
                self.matcher.offset[:, dofs] = 0.0
            return
        self.nominal = np.array(observation, dtype=np.float64)
        self.perturbation = np.zeros_like(self.nominal)
        self.state = self.nominal.copy()
        self._perturbed = False
        if self.matcher is not None:
            self.matcher.reset()

    def lag(self, now: np.ndarray, target: np.ndarray) -> np.ndarray:
        """How far ``(2, n)`` the coming :meth:`step` from ``now`` to ``target`` will leave the
        tracking motion short of ``target``, before any force: a target that jumps (a
        correction) is reached over a few frames, not at once."""
        return np.einsum("ijn,jn->in", self._prediction, self._inputs(now, target)) - target

    def _inputs(self, now: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``z = [x, y_now, y_next]`` ``(6, n)`` of the linear maps, in a reused buffer."""
        z = self._z
        z[0:2] = self.nominal
        z[2:4] = now
        z[4:6] = target
        return z

    def step(self, now: np.ndarray, target: np.ndarray, force: np.ndarray | None = None) -> np.ndarray:
        """Advance one frame and return the new state ``(2, n)``.

        ``now`` is the observation at the current time stamp, ``target`` the one at the
        next; ``force`` (n,) is the environmental force on each DOF for this frame.
        In ``mpcm`` mode the matcher offsets the desired state so that the predicted
        next state meets ``target``; in ``baseline`` mode the bundles chase ``target``
        directly. The force acts on the bundles in both modes; the matcher's
        prediction leaves it out.
        """
        if self._linear is not None:
            self.nominal = np.einsum("ijn,jn->in", self._linear, self._inputs(now, target))
        else:
            free = self.bundles.predict(self.nominal, now)
            desired = now + self.matcher.solve(target - free)
            self.nominal = self.bundles.predict(self.nominal, desired)
        if force is not None or self._perturbed:
            p = self.perturbation = self.bundles.respond(self.perturbation, force)
            # A response that has died away stops costing anything (and stops being one).
            self._perturbed = force is not None or bool(np.abs(p).max() > 1e-12 * (1.0 + np.abs(self.nominal).max()))
            if not self._perturbed:
                p[:] = 0.0
            self.state = self.nominal + p
        else:
            self.state = self.nominal
        return self.state
