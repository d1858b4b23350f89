"""Bundles: one mass-spring-damper per DOF, driven by an LQR tracking controller.

Continuous dynamics per DOF, state ``x = [theta, theta_dot]``::

    M theta'' = -k theta - c theta' + u + f_env,   u = -K (x - x_desired)

with ``K`` the LQR gain for ``Q = diag(q_pos, q_vel)``, ``R = r``. The closed loop is
``x' = C x + D x_desired + b f_env`` (paper eq. 15 with ``b = [0, 1/M]``) and is
discretised exactly with a zero-order hold at the clip's frame time, so light
bundles (weight 0.05 at 120 fps) stay stable where explicit Euler would not.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import expm, solve_continuous_are


@dataclass(frozen=True)
class BundleParams:
    spring: float = 1.0
    damping: float = 0.3
    q_pos: float = 10000.0
    q_vel: float = 0.01
    r: float = 1.0


def lqr_gain(weight: float, params: BundleParams) -> np.ndarray:
    """LQR gain ``K`` (shape ``(2,)``) of one bundle of the given weight."""
    a = np.array([[0.0, 1.0], [-params.spring / weight, -params.damping / weight]])
    b = np.array([[0.0], [1.0 / weight]])
    p = solve_continuous_are(a, b, np.diag([params.q_pos, params.q_vel]), np.array([[params.r]]))
    return (b.T @ p / params.r)[0]


@lru_cache(maxsize=256)
def _closed_loop(weight: float, dt: float, params: BundleParams) -> tuple[np.ndarray, np.ndarray]:
    """LQR gain ``(2,)`` and the exact one-frame transition ``(5, 5)`` of the closed loop
    (state, desired state, force) of one bundle; cached (read-only arrays)."""
    k = lqr_gain(weight, params)
    a = np.array([[0.0, 1.0], [-params.spring / weight, -params.damping / weight]])
    b = np.array([0.0, 1.0 / weight])
    block = np.zeros((5, 5))
    block[:2, :2] = a - np.outer(b, k)
    block[:2, 2:4] = np.outer(b, k)
    block[:2, 4] = b
    trans = expm(block * dt)
    k.flags.writeable = trans.flags.writeable = False
    return k, trans


@dataclass
class DiscreteBundles:
    """Exact one-frame transition of all bundles: ``x+ = Phi x + Gamma x_d + g f``."""

    phi: np.ndarray  # (2, 2, n)
    gamma: np.ndarray  # (2, 2, n)
    force: np.ndarray  # (2, n) response to a unit force held for one frame
    weights: np.ndarray  # (n,)
    gains: np.ndarray  # (2, n)

    @classmethod
    def build(cls, weights: np.ndarray, dt: float, params: BundleParams = BundleParams()) -> "DiscreteBundles":
        weights = np.asarray(weights, dtype=np.float64)
        if np.any(weights <= 0.0) or not np.all(np.isfinite(weights)):
            raise ValueError("bundle weights must be positive and finite")
        unique, inverse = np.unique(weights, return_inverse=True)
        # One ARE and one matrix exponential per distinct weight, not per DOF, and none for
        # a weight baked before: a session bakes take after take with the same bundles.
        parts = [_closed_loop(float(w), float(dt), params) for w in unique]
        gains = np.array([gain for gain, _ in parts])
        trans = np.array([block for _, block in parts])
        phi = trans[:, :2, :2][inverse]
        gamma = trans[:, :2, 2:4][inverse]
        force = trans[:, :2, 4][inverse]
        return cls(
            np.moveaxis(phi, 0, -1).copy(),
            np.moveaxis(gamma, 0, -1).copy(),
            force.T.copy(),
            weights,
            gains[inverse].T.copy(),
        )

    @property
    def size(self) -> int:
        return self.phi.shape[-1]

    def predict(self, x: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Next state ``(2, n)`` from state ``x`` and desired state ``desired`` (both ``(2, n)``)."""
        return (self.phi * x[None]).sum(axis=1) + (self.gamma * desired[None]).sum(axis=1)

    def respond(self, p: np.ndarray, force: np.ndarray | None = None) -> np.ndarray:
        """Next response ``Phi p + g f`` ``(2, n)`` to environmental forces ``force`` ``(n,)``
        (none: the response decays), with no desired state of its own."""
        nxt = (self.phi * p[None]).sum(axis=1)
        if force is not None:
            nxt += self.force * force
        return nxt
