"""Matchers: each frame, the desired-state offset that best predicts the observation.

With the desired state ``x_d = y_t + delta``, the bundles' one-frame prediction is
``f(delta) = Phi x_t + Gamma (y_t + delta)`` (paper eqs. 6, 12-14). The matcher
minimises ``|| W^1/2 (f(delta) - y_t+1) ||^2`` for every DOF at once:

* ``exact``: the closed-form least-squares (minimum-norm) solution, precomputed as a
  2x2 matrix per DOF, so a frame costs a few array operations;
* ``gd``: gradient descent with step ``eta / L`` (``L`` the curvature), warm-started
  from the previous frame's offset, as in the paper;
* ``cg``: conjugate gradient on the normal equations, also warm-started.

``Gamma`` has rank one (one actuator drives two states), so the exact optimum is
reached by ``cg`` in one iteration and approached geometrically by ``gd``.

``W = diag(1, velocity_weight * dt^2)`` puts velocity errors (per second) on the
scale of position errors (per frame), without which the fit would ignore position.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bundles import DiscreteBundles

SOLVERS = ("exact", "gd", "cg")


@dataclass
class Matcher:
    bundles: DiscreteBundles
    dt: float
    solver: str = "exact"
    iterations: int = 10
    velocity_weight: float = 1.0
    step_scale: float = 0.5  # gd step as a fraction of 1/L
    offset: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"unknown solver {self.solver!r}; use one of {', '.join(SOLVERS)}")
        n = self.bundles.size
        g = np.moveaxis(self.bundles.gamma, -1, 0)  # (n, 2, 2)
        w = np.array([1.0, self.velocity_weight * self.dt * self.dt])
        sw = np.sqrt(w)
        # Normal-equation matrix H = G^T W G and the exact map delta = P r.
        self._h = np.moveaxis(np.einsum("nki,k,nkj->nij", g, w, g), 0, -1)  # (2, 2, n)
        self._gtw = np.moveaxis(g.transpose(0, 2, 1) * w[None, None, :], 0, -1)  # (2, 2, n)
        pinv = np.linalg.pinv(g * sw[None, :, None], rcond=1e-12)  # (n, 2, 2)
        self.exact_map = np.moveaxis(pinv * sw[None, None, :], 0, -1)  # (2, 2, n): delta = P r
        self._step = self.step_scale / np.maximum(np.trace(self._h), 1e-300)
        self.offset = np.zeros((2, n))

    def reset(self) -> None:
        self.offset[:] = 0.0

    def solve(self, residual: np.ndarray) -> np.ndarray:
        """Offset ``delta`` (2, n) minimising ``|| W^1/2 (residual - Gamma delta) ||^2``.

        ``residual`` is ``y_t+1 - Phi x_t - Gamma y_t`` (the miss with no offset).
        """
        if self.solver == "exact":
            self.offset = (self.exact_map * residual[None]).sum(axis=1)
            return self.offset
        b = (self._gtw * residual[None]).sum(axis=1)  # G^T W r
        d = self.offset
        grad = (self._h * d[None]).sum(axis=1) - b
        if self.solver == "gd":
            for _ in range(self.iterations):
                d = d - self._step * grad
                grad = (self._h * d[None]).sum(axis=1) - b
        else:
            r = -grad
            p = r.copy()
            rr = (r * r).sum(axis=0)
            for _ in range(self.iterations):
                hp = (self._h * p[None]).sum(axis=1)
                php = (p * hp).sum(axis=0)
                alpha = np.divide(rr, php, out=np.zeros_like(rr), where=php > 1e-300)
                d = d + alpha * p
                r = r - alpha * hp
                rr_new = (r * r).sum(axis=0)
                beta = np.divide(rr_new, rr, out=np.zeros_like(rr), where=rr > 1e-300)
                p = r + beta * p
                rr = rr_new
        self.offset = d
        return d
