"""Smoothing that knows the future: how strongly the bake smooths, without lag.

The bake has the whole capture, so a frame's target can be chosen with the frames that
follow it in view. The smoothed target ``x`` of every DOF minimises

    sum_t (x_t - y_t)^2  +  lam * sum_t (x_{t-1} - 2 x_t + x_{t+1})^2

over the take (``y``: the observation): the least-squares trade-off between staying on
the capture and the second difference a viewer sees as jitter (Whittaker-Henderson).
Its response ``1 / (1 + lam (2 - 2 cos w)^2)`` is real and even: zero phase, no lag. The
solve is one banded (pentadiagonal) Cholesky for all DOFs at once, O(frames x DOFs).

The strength is set in time, not frames: ``smoothing`` S in [0, 1] picks the cutoff
frequency (half power), log-spaced from ``SHARPEST_HZ`` at S -> 0 to ``SMOOTHEST_HZ`` at
S = 1, and ``lam`` follows from the frame rate, so one S smooths a 30 fps and a 120 fps
take alike. S = 0 is no smoothing at all (the stage is skipped).

Frames where the capture restarts (``cuts.Breaks.restarts``) split the take: a cut is
never smoothed across.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solveh_banded

from .cuts import per_stretch

SHARPEST_HZ = 15.0  # cutoff as S -> 0: all a 30 fps take holds (its Nyquist frequency)
SMOOTHEST_HZ = 2.5  # cutoff at S = 1: a walk keeps its steps, loses its bounce


def cutoff_hz(smoothing: float) -> float:
    """Half-power frequency (Hz) of smoothing strength ``smoothing`` in (0, 1]."""
    return SHARPEST_HZ * (SMOOTHEST_HZ / SHARPEST_HZ) ** float(smoothing)


def penalty(smoothing: float, fps: float) -> float:
    """``lam`` whose response halves the power at :func:`cutoff_hz` for frames at ``fps``."""
    omega = min(2.0 * np.pi * cutoff_hz(smoothing) / fps, np.pi)  # radians per frame
    return 1.0 / (2.0 - 2.0 * np.cos(omega)) ** 2


def _banded(frames: int, lam: float) -> np.ndarray:
    """``I + lam D^T D`` (``D``: the ``(F-2, F)`` second difference) in the upper banded
    form of ``scipy.linalg.solveh_banded``: row 2 the diagonal, rows 1 and 0 the two above."""
    c = np.array([1.0, -2.0, 1.0])
    i = np.arange(frames)
    # Row r of D holds c at columns r..r+2: column i meets c[k] in row i - k, when that row exists.
    rows = np.stack([(i - k >= 0) & (i - k <= frames - 3) for k in range(3)]).astype(np.float64)
    main = (c[:, None] ** 2 * rows).sum(axis=0)
    above1 = c[0] * c[1] * rows[0] + c[1] * c[2] * rows[1]  # (i, i + 1)
    above2 = c[0] * c[2] * rows[0]  # (i, i + 2)
    out = np.zeros((3, frames))
    out[2] = 1.0 + lam * main
    out[1, 1:] = lam * above1[:-1]
    out[0, 2:] = lam * above2[:-2]
    return out


def smooth(values: np.ndarray, smoothing: float, fps: float, restarts: np.ndarray | None = None,
           bone_jumps: dict | None = None) -> np.ndarray:
    """``values`` ``(F, n)`` smoothed with strength ``smoothing`` (0: ``values`` itself).

    Each stretch between ``restarts`` (``(F,)`` bool: cuts) is smoothed on its own, and so
    is each stretch of a DOF between its own jumps (``bone_jumps``: ``{frame: (n,) bool}``,
    ``DofLayout.bone_jumps``): a jump the bundles follow is never smeared."""
    if not smoothing or len(values) < 3:
        return values
    lam = penalty(smoothing, fps)

    def solve(stretch: np.ndarray) -> np.ndarray:
        if len(stretch) < 3:
            return np.array(stretch, dtype=np.float64)
        return solveh_banded(_banded(len(stretch), lam), stretch, check_finite=False)

    return per_stretch(np.asarray(values, dtype=np.float64), restarts, bone_jumps, solve)
