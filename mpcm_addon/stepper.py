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

from collections.abc import Generator

import numpy as np
from scipy.signal import lfilter

from .bundles import DiscreteBundles
from .matchers import Matcher

MODES = ("mpcm", "baseline")


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-DOF product of ``(i, j, n)`` and ``(j, k, n)`` blocks."""
    return np.einsum("ijn,jkn->ikn", a, b)


TRACK_BLOCK = 8192  # frames OnlineStepper.track filters at a time at most: bounds its temporaries
TRACK_PIECES, TRACK_MIN_BLOCK = 8, 64  # and it reports progress this often, in pieces of this many frames at least


def _apply(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Per-DOF ``(2, 2, n)`` blocks ``m`` applied to states ``(T, 2, n)``, written out (faster than einsum)."""
    out = np.empty_like(v)
    out[:, 0] = m[0, 0] * v[:, 0] + m[0, 1] * v[:, 1]
    out[:, 1] = m[1, 0] * v[:, 0] + m[1, 1] * v[:, 1]
    return out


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

    @property
    def linear(self) -> bool:
        """Whether a step is one linear map of ``[x, y_now, y_next]`` (the baseline, and the
        exact matcher): then :meth:`track` steps a whole take at once."""
        return self._linear is not None

    def track(self, obs: np.ndarray, restart: np.ndarray | None = None, jumps: dict | None = None,
              ) -> Generator[float, None, np.ndarray]:
        """Positions ``(T, n)`` of the whole take ``obs`` ``(T, 2, n)`` with no forces, as
        :meth:`reset` on ``obs[0]`` then :meth:`step` frame by frame would give them
        (``restart[t]``: start again on ``obs[t]``; ``jumps`` ``{t: (n,) bool}``: those
        DOFs start again), for a :attr:`linear` stepper. Leaves it in its last state.
        A generator: yields the fraction done every ``1 / TRACK_PIECES`` of the take (a
        modal bake redraws and sees a cancel there), returns the positions.

        The step is ``x_t = A x_(t-1) + u_t`` per DOF (``A`` ``(2, 2)`` the map's state
        part, ``u_t`` its observation part). Eliminating the velocity leaves the position
        a second-order recurrence, ``p_t = tr(A) p_(t-1) - det(A) p_(t-2) + w_t``: one
        IIR filter (``scipy.signal.lfilter``, in C) per distinct bundle, run over every
        stretch between restarts and jumps at once instead of one Python step per frame.
        """
        lin = self._linear
        a, l_now, l_next = lin[:, 0:2], lin[:, 2:4], lin[:, 4:6]
        frames, n = len(obs), obs.shape[-1]
        out = np.empty((frames, n))
        self.reset(obs[0])
        x = self.nominal.copy()
        out[0] = x[0]
        starts = {int(t): np.ones(n, bool) for t in np.flatnonzero(restart[:frames])} if restart is not None else {}
        for t, mask in (jumps or {}).items():
            starts.setdefault(int(t), mask)
        trace, det = a[0, 0] + a[1, 1], a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
        groups, group = np.unique(np.stack((trace, det)), axis=1, return_inverse=True)
        group = group.reshape(-1)
        events = sorted(t for t in starts if 0 < t < frames)
        block = min(TRACK_BLOCK, max(TRACK_MIN_BLOCK, -(-frames // TRACK_PIECES)))
        pieces = []  # stretches between events, in blocks of at most ``block`` frames
        for lo, hi in zip([1] + [t + 1 for t in events], events + [frames]):
            pieces += [(p, min(hi, p + block)) for p in range(lo, hi, block)]
            if hi < frames:
                pieces.append((hi, hi + 1))  # the event frame: one step, then its DOFs start again
        for lo, hi in pieces:
            # Frame lo - 1 is known (x); frame lo is one step, then the filter runs on.
            u = _apply(l_now, obs[lo - 1:hi - 1]) + _apply(l_next, obs[lo:hi])
            first = _apply(a, x[None])[0] + u[0]
            if hi - lo == 1 and lo in starts:
                first[:, starts[lo]] = obs[lo][:, starts[lo]]
            out[lo] = first[0]
            if hi - lo > 1:
                # w_t = u0_t - a11 u0_(t-1) + a01 u1_(t-1): the input of the position's recurrence;
                # the velocity's is its mirror, filtered for the state the next stretch starts from.
                w = u[1:, 0] - a[1, 1] * u[:-1, 0] + a[0, 1] * u[:-1, 1]
                self._filter(out[lo + 1:hi], w, x[0], first[0], groups, group)
                w = u[1:, 1] - a[0, 0] * u[:-1, 1] + a[1, 0] * u[:-1, 0]
                speed = np.empty_like(w)
                self._filter(speed, w, x[1], first[1], groups, group)
                first = np.stack((out[hi - 1], speed[-1]))
            x = first
            if hi - lo > 1:
                yield (hi - 1) / frames  # below 1: the bake's metrics come after
        self.nominal = x.copy()
        self.state = self.nominal
        return out

    @staticmethod
    def _filter(out: np.ndarray, w: np.ndarray, before: np.ndarray, first: np.ndarray,
                groups: np.ndarray, group: np.ndarray) -> None:
        """Positions ``out`` ``(k, n)`` that follow ``before`` and ``first`` (the two positions
        before them) with inputs ``w`` ``(k, n)``; ``group``: each DOF's column of ``groups``
        (``trace, det`` of its ``A``)."""
        for g in range(groups.shape[1]):
            cols = group == g
            a1, a2 = -groups[0, g], groups[1, g]
            # The filter's state for the two known outputs (lfiltic for b = [1], a = [1, a1, a2]).
            zi = np.stack((-(a1 * first[cols] + a2 * before[cols]), -a2 * first[cols]))
            out[:, cols] = lfilter([1.0], [1.0, a1, a2], w[:, cols], axis=0, zi=zi)[0]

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
