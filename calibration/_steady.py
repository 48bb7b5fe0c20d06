"""Automatic selection of quasi-static (hover) samples.

Eqs. 8.4-8.11 hold only in steady state: a frame is kept when, for every drone,

* the reference is constant (no change above ``ref_tol_m`` to the neighbouring frames) and at
  least ``settle_s`` has passed since it last changed,
* the position is not a spike (deviation above ``spike_sigma`` noise standard deviations from
  a robust local level: block medians, or a 7-sample running median at low rates),
* the velocity and acceleration (quadratic Savitzky-Golay derivatives over ``window_s``,
  computed on means of blocks of ``~window / 11`` samples, which is 10 x cheaper at 100 Hz and
  loses nothing at these time scales) are below ``k_sigma`` times their noise standard
  deviation (or the user's ``max_speed`` / ``max_accel``), with floors ``min_speed`` /
  ``min_accel`` so noiseless logs still pass,

and the frame lies in a contiguous run of such frames, after dropping the run's first ``trim_s``
(where the tail of the transient is), lasting at least ``min_window_s``; spikes inside a run
are dropped without splitting it.
The noise standard deviation of each drone and axis is estimated from the data: the median
absolute deviation of second differences, ``sigma = 1.4826 MAD(d2 x) / sqrt(6)`` (a hover
signal's own second difference is far below the noise at usual log rates). The velocity and
acceleration noise follow exactly from the filter coefficients.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import savgol_coeffs, savgol_filter

from ._log import HoverLog

REASONS = ("alignment_gap", "reference_changing", "settling", "spike", "moving",
           "accelerating", "short_window")


@dataclass(frozen=True, eq=False)
class SteadySelection:
    """Which frames are quasi-static, and why the others were dropped.

    Attributes
    ----------
    mask : ndarray of bool, shape (N,)
    window_id : ndarray of int, shape (N,)
        Index of the hover window (contiguous run of kept frames), -1 when dropped.
    n_windows : int
    dropped : dict
        Frames dropped per reason (each frame counted once, under its first reason in
        :data:`REASONS` order).
    noise_m : ndarray, shape (n, 3)
        Estimated position noise standard deviation per drone and axis.
    speed_threshold, accel_threshold : ndarray, shape (n, 3)
        Thresholds used (m/s, m/s^2).
    period_s : float
        Median sampling period.
    """

    mask: np.ndarray
    window_id: np.ndarray
    n_windows: int
    dropped: dict = field(default_factory=dict)
    noise_m: np.ndarray | None = None
    speed_threshold: np.ndarray | None = None
    accel_threshold: np.ndarray | None = None
    period_s: float = 0.0

    @property
    def kept(self) -> int:
        return int(self.mask.sum())

    @property
    def total(self) -> int:
        return int(self.mask.size)

    def describe(self) -> str:
        """One line: kept frames and the drop reasons."""
        parts = [f"{k} {v}" for k, v in self.dropped.items() if v]
        why = f"; dropped: {', '.join(parts)}" if parts else ""
        return (f"kept {self.kept} of {self.total} frames in {self.n_windows} hover window(s){why}")

    def as_dict(self) -> dict:
        return {"frames_total": self.total, "frames_kept": self.kept, "windows": self.n_windows,
                "dropped": dict(self.dropped), "period_s": self.period_s,
                "noise_m_max": float(np.max(self.noise_m)) if self.noise_m is not None else None,
                "speed_threshold_m_s": float(np.max(self.speed_threshold)),
                "accel_threshold_m_s2": float(np.max(self.accel_threshold))}


def estimate_noise(x: np.ndarray) -> np.ndarray:
    """Robust white-noise standard deviation along axis 0.

    Parameters
    ----------
    x : ndarray, shape (N, ...)

    Returns
    -------
    ndarray, shape x.shape[1:]
    """
    if x.shape[0] < 4:
        return np.zeros(x.shape[1:])
    d2 = np.diff(x, n=2, axis=0)
    d2 = d2[::max(1, len(d2) // 200_000)]     # a strided subset is plenty for a median
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(6.0)


def _robust_baseline(x: np.ndarray, blk: int) -> np.ndarray:
    """Spike-insensitive local level of ``x`` (M, m), M a multiple of ``blk``: a 7-sample running
    median when ``blk == 1``, else block medians linearly interpolated between block centres."""
    if blk == 1:
        return median_filter(x, size=(7, 1), mode="nearest")
    med = np.median(x.reshape(-1, blk, x.shape[1]), axis=1)
    centres = blk * np.arange(len(med)) + (blk - 1) / 2.0
    t = np.arange(x.shape[0], dtype=float)
    return np.column_stack([np.interp(t, centres, med[:, c]) for c in range(x.shape[1])])


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of True runs."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def select_steady(log: HoverLog, *, window_s: float = 1.0, k_sigma: float = 5.0,
                  spike_sigma: float = 8.0, min_speed: float = 1e-3, min_accel: float = 1e-2,
                  max_speed: float | None = None, max_accel: float | None = None,
                  ref_tol_m: float = 1e-4, settle_s: float = 0.5, trim_s: float = 1.0,
                  min_window_s: float = 1.0) -> SteadySelection:
    """Detect the quasi-static frames of a log (see the module docstring for the tests).

    Parameters
    ----------
    log : HoverLog
    window_s : float
        Savitzky-Golay window in seconds (at least 5 samples).
    k_sigma, spike_sigma : float
        Thresholds in noise standard deviations.
    min_speed, min_accel : float
        Floors on the noise-derived thresholds (m/s, m/s^2).
    max_speed, max_accel : float, optional
        Fixed thresholds replacing the noise-derived ones.
    ref_tol_m : float
        A reference step larger than this between frames counts as a change.
    settle_s : float
        Frames within this time after a reference change are dropped.
    trim_s : float
        Time dropped at the start of every quiet run (the tail of the transient is there).
    min_window_s : float
        Shortest accepted hover window (after trimming).

    Returns
    -------
    SteadySelection
    """
    t = log.t_s
    N, n, _ = log.positions_m.shape
    q = log.positions_m.reshape(N, 3 * n)
    r = log.references_m.reshape(N, 3 * n)
    dt_all = np.diff(t)
    period = float(np.median(dt_all)) if N > 1 else 1.0
    reason = np.full(N, -1, dtype=np.int8)

    def flag(code: int, m: np.ndarray) -> None:
        reason[(reason < 0) & m] = code

    flag(0, ~log.valid)
    # reference changes, and settling after them
    step = np.abs(np.diff(r, axis=0)).max(axis=1) > ref_tol_m
    changing = np.zeros(N, bool)
    changing[1:] |= step
    changing[:-1] |= step
    flag(1, changing)
    idx = np.where(changing, np.arange(N), -1)
    last = np.maximum.accumulate(idx)
    t_last = np.where(last >= 0, t[np.maximum(last, 0)], -np.inf)
    flag(2, (t - t_last) < settle_s)

    # segments split at gaps; filters run per segment (a loop over segments, not samples)
    gaps = np.flatnonzero(dt_all > 3 * period)
    starts = np.concatenate([[0], gaps + 1])
    stops = np.concatenate([gaps + 1, [N]])
    noise = estimate_noise(q)
    w = max(5, int(round(window_s / period)) | 1)
    blk = max(1, w // 11)                     # derivatives on means of blk-sample blocks
    wb = max(5, int(round(w / blk)) | 1)
    pb = blk * period
    cv = savgol_coeffs(wb, 2, deriv=1, delta=pb, use="dot")
    ca = savgol_coeffs(wb, 2, deriv=2, delta=pb, use="dot")
    nb = noise / np.sqrt(blk)                 # noise of a block mean
    vthr = np.maximum(k_sigma * nb * np.linalg.norm(cv), min_speed) if max_speed is None \
        else np.full(3 * n, float(max_speed))
    athr = np.maximum(k_sigma * nb * np.linalg.norm(ca), min_accel) if max_accel is None \
        else np.full(3 * n, float(max_accel))
    spike = np.zeros(N, bool)
    moving = np.zeros(N, bool)
    accel = np.zeros(N, bool)
    short_seg = np.zeros(N, bool)
    for a, b in zip(starts, stops):
        M = b - a
        if M < w or M // blk < wb:
            short_seg[a:b] = True
            continue
        seg = q[a:b]
        pad = (-M) % blk
        segp = np.concatenate([seg, np.repeat(seg[-1:], pad, axis=0)]) if pad else seg
        base = _robust_baseline(segp, blk)[:M]
        sp = np.abs(seg - base) > np.maximum(spike_sigma * 1.2 * noise, 5e-4)
        spike[a:b] = sp.any(axis=1)
        clean = np.where(sp, base, seg)
        if pad:
            clean = np.concatenate([clean, np.repeat(clean[-1:], pad, axis=0)])
        means = clean.reshape(-1, blk, 3 * n).mean(axis=1)
        v = savgol_filter(means, wb, 2, deriv=1, delta=pb, axis=0, mode="interp")
        acc = savgol_filter(means, wb, 2, deriv=2, delta=pb, axis=0, mode="interp")
        moving[a:b] = np.repeat((np.abs(v) > vthr).any(axis=1), blk)[:M]
        accel[a:b] = np.repeat((np.abs(acc) > athr).any(axis=1), blk)[:M]
    flag(4, moving)
    flag(5, accel)
    flag(6, short_seg)
    ok = reason < 0          # spikes do not break a hover window: they are removed afterwards
    # contiguous runs, split at gaps, at least min_window_s long
    brk = np.zeros(N, bool)
    brk[gaps + 1] = True
    run_start, run_stop = _runs(ok)
    window_id = np.full(N, -1, dtype=np.int64)
    wid = 0
    for s0, s1 in zip(run_start, run_stop):  # loop over runs (hover windows)
        inner = np.flatnonzero(brk[s0 + 1:s1]) + s0 + 1
        for u0, u1 in zip(np.concatenate([[s0], inner]), np.concatenate([inner, [s1]])):
            if trim_s > 0:
                cut = int(np.searchsorted(t[u0:u1], t[u0] + trim_s))
                reason[u0:u0 + cut] = 2
                u0 += cut
                if u0 >= u1:
                    continue
            if t[u1 - 1] - t[u0] + period < min_window_s:
                reason[u0:u1] = 6
            else:
                window_id[u0:u1] = wid
                wid += 1
    sp = spike & (window_id >= 0)
    reason[sp] = 3
    window_id[sp] = -1
    mask = reason < 0
    dropped = {name: int((reason == code).sum()) for code, name in enumerate(REASONS)}
    return SteadySelection(mask=mask, window_id=window_id, n_windows=wid, dropped=dropped,
                           noise_m=noise.reshape(n, 3), speed_threshold=vthr.reshape(n, 3),
                           accel_threshold=athr.reshape(n, 3), period_s=period)


def smooth_in_windows(x: np.ndarray, window_id: np.ndarray, half_width: int) -> np.ndarray:
    """Centred moving average of ``x`` that never crosses a hover-window boundary.

    Averaging within a steady window removes most of the position noise before the nonlinear
    steps (force direction, eq. 8.7 rotation) and so the errors-in-variables bias of the
    moment rows, which grows with the noise variance.

    Parameters
    ----------
    x : ndarray, shape (N, ...)
        Samples in time order.
    window_id : ndarray of int, shape (N,)
        Non-decreasing window index per sample (samples of one window are contiguous).
    half_width : int
        Samples on each side (0: no smoothing).

    Returns
    -------
    ndarray, shape x.shape
    """
    if half_width <= 0 or len(x) == 0:
        return np.array(x, dtype=float, copy=True)
    N = len(x)
    k = np.arange(N)
    change = np.r_[True, window_id[1:] != window_id[:-1]]
    start = np.maximum.accumulate(np.where(change, k, 0))
    end_change = np.r_[window_id[1:] != window_id[:-1], True]
    end = np.minimum.accumulate(np.where(end_change, k, N - 1)[::-1])[::-1]
    lo = np.maximum(k - half_width, start)
    hi = np.minimum(k + half_width, end)
    flat = x.reshape(N, -1)
    C = np.vstack([np.zeros((1, flat.shape[1])), np.cumsum(flat, axis=0)])
    out = (C[hi + 1] - C[lo]) / (hi - lo + 1)[:, None]
    return out.reshape(x.shape)
