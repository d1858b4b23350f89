"""Motion quality metrics: discontinuity (paper eq. 18) and delay (eq. 19).

* Discontinuity: the mean, over frames, of the norm of the second difference
  ``x[t+1] - 2 x[t] + x[t-1]`` (what a viewer sees as a pop); per-frame values are
  available for worst-frame reports.
* Delay: the time shift (frames, sub-frame by parabolic refinement) that best aligns
  a result with its reference, ``argmin_tau mean || x[t] - y[t - tau] ||^2``;
  positive means the result lags. Periodic motion (a walk cycle) has a minimum at
  every period; the one nearest zero lag is taken among those whose error is within
  10% (of the gap between the best and the median lag error) of the best.
"""

from __future__ import annotations

import numpy as np


def flat(signal: np.ndarray) -> np.ndarray:
    return signal.reshape(len(signal), -1)


def discontinuity_per_frame(signal: np.ndarray) -> np.ndarray:
    x = flat(signal)
    if len(x) < 3:
        return np.zeros(0)
    return np.linalg.norm(x[2:] - 2.0 * x[1:-1] + x[:-2], axis=1)


def discontinuity(signal: np.ndarray) -> float:
    per_frame = discontinuity_per_frame(signal)
    return float(per_frame.mean()) if len(per_frame) else 0.0


def delay(result: np.ndarray, reference: np.ndarray, max_lag: int | None = None) -> float:
    """Lag of ``result`` behind ``reference`` in frames."""
    x, y = flat(result), flat(reference)
    frames = min(len(x), len(y))
    x, y = x[:frames], y[:frames]
    if max_lag is None:
        max_lag = max(1, min(frames // 3, 240))
    lags = np.arange(-max_lag, max_lag + 1)
    err = np.empty(len(lags))
    for i, lag in enumerate(lags):
        # Lag loop, not a frame loop: each term is one vectorised comparison.
        if lag >= 0:
            d = x[lag:] - y[: frames - lag]
        else:
            d = x[: frames + lag] - y[-lag:]
        err[i] = np.mean(np.sum(d * d, axis=1))
    interior = np.flatnonzero((err[1:-1] <= err[:-2]) & (err[1:-1] <= err[2:])) + 1
    candidates = np.concatenate(([int(np.argmin(err))], interior))
    tolerance = err.min() + 0.1 * (np.median(err) - err.min())
    good = candidates[err[candidates] <= tolerance]
    best = int(good[np.argmin(np.abs(lags[good]))])
    shift = 0.0
    if 0 < best < len(lags) - 1:
        a, b, c = err[best - 1], err[best], err[best + 1]
        denom = a - 2.0 * b + c
        if denom > 0.0:
            shift = 0.5 * (a - c) / denom
    return float(lags[best] + shift)


def summary(signal: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    return {"discontinuity": discontinuity(signal), "delay_frames": delay(signal, reference)}
