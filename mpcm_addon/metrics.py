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
import scipy.fft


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


def lag_errors(result: np.ndarray, reference: np.ndarray, max_lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean squared misalignment for every lag in ``[-max_lag, max_lag]``.

    Cross-correlation by FFT plus prefix sums of the energies: O(D F log F) instead
    of one pass over the data per lag, so a 100,000-frame take is measured in seconds.
    """
    x, y = flat(result), flat(reference)
    frames = min(len(x), len(y))
    x, y = x[:frames], y[:frames]
    size = scipy.fft.next_fast_len(2 * frames, real=True)
    spectrum = np.zeros(size // 2 + 1, dtype=np.complex128)
    for start in range(0, x.shape[1], 64):  # dimension chunks bound the FFT memory
        # Transposed copies put time on the contiguous axis, where the FFT is fastest.
        fx = scipy.fft.rfft(np.ascontiguousarray(x[:, start:start + 64].T), size, axis=-1)
        fy = scipy.fft.rfft(np.ascontiguousarray(y[:, start:start + 64].T), size, axis=-1)
        spectrum += (fx * np.conj(fy)).sum(axis=0)
    corr = scipy.fft.irfft(spectrum, size)
    ex = np.concatenate(([0.0], np.cumsum(np.sum(x * x, axis=1))))
    ey = np.concatenate(([0.0], np.cumsum(np.sum(y * y, axis=1))))
    lags = np.arange(-max_lag, max_lag + 1)
    pos = np.abs(lags)
    # lag >= 0 compares x[lag:] with y[:F-lag]; lag < 0 compares x[:F+lag] with y[-lag:].
    sx = np.where(lags >= 0, ex[frames] - ex[pos], ex[frames - pos])
    sy = np.where(lags >= 0, ey[frames - pos], ey[frames] - ey[pos])
    err = (sx + sy - 2.0 * corr[lags % size]) / (frames - pos)
    return lags, np.maximum(err, 0.0)


def delay(result: np.ndarray, reference: np.ndarray, max_lag: int | None = None) -> float:
    """Lag of ``result`` behind ``reference`` in frames."""
    frames = min(len(result), len(reference))
    if max_lag is None:
        max_lag = max(1, min(frames // 3, 240))
    lags, err = lag_errors(result, reference, max_lag)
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
