"""Velocities of trajectories: centred windowed linear fits, in pixels and frames.

:func:`track_velocities` fits ``x(t)`` and ``y(t)`` by a straight line over a centred window of
an odd number of frames chosen per point from the local speed, so that the displacement over
the window is about ``target_disp_px``; the slopes are ``vx_px_fr`` and ``vy_px_fr``
(px/frame). For a trajectory linear in time the slope is exact; for a quadratic one the centred
fit returns the exact derivative at the centre. The compiled kernels :func:`windowed_slopes`
and :func:`windowed_mean` have the readable references ``windowed_slopes_py`` and
``windowed_mean_py`` they are tested against.
"""

from __future__ import annotations

import numba
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import InputError, check_columns, check_positive

__all__ = ["track_velocities", "windowed_slopes", "windowed_slopes_py", "windowed_mean",
           "windowed_mean_py"]


@numba.njit(cache=True, nogil=True, inline="always")
def _window(t: NDArray[np.float64], half: NDArray[np.int64], a: int, b: int, i: int, lo: int,
            hi: int) -> tuple[int, int]:
    """First and last index of ``|t - t_i| <= half_i`` in the track ``a:b``, moved on from the
    previous point's ``lo, hi`` (the windows of a track slide forward with ``i``)."""
    while t[lo] < t[i] - half[i]:
        lo += 1
    while lo > a and t[lo - 1] >= t[i] - half[i]:
        lo -= 1
    if hi < i:
        hi = i
    while hi + 1 < b and t[hi + 1] <= t[i] + half[i]:
        hi += 1
    while hi > i and t[hi] > t[i] + half[i]:
        hi -= 1
    return lo, hi


@numba.njit(cache=True, nogil=True)
def windowed_slopes(
    starts: NDArray[np.int64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    half: NDArray[np.int64],
) -> NDArray[np.float64]:
    """Least-squares slope of ``v`` against ``t`` over ``|t - t_i| <= half_i`` within each track.

    ``starts`` are the first indices of the tracks (plus the total length at the end); ``t``
    increases within a track. Windows are cut at the ends of the track; the slope is NaN where
    fewer than 3 points fall in the window.
    """
    n = t.shape[0]
    out = np.full(n, np.nan)
    for k in range(starts.shape[0] - 1):
        a = starts[k]
        b = starts[k + 1]
        lo = a
        hi = a
        for i in range(a, b):
            lo, hi = _window(t, half, a, b, i, lo, hi)
            m = hi - lo + 1
            if m < 3:
                continue
            st = 0.0
            sv = 0.0
            for j in range(lo, hi + 1):
                st += t[j] - t[i]
                sv += v[j]
            mt = st / m
            mv = sv / m
            num = 0.0
            den = 0.0
            for j in range(lo, hi + 1):
                dt = t[j] - t[i] - mt
                num += dt * (v[j] - mv)
                den += dt * dt
            if den > 0.0:
                out[i] = num / den
    return out


@numba.njit(cache=True, nogil=True)
def _windowed_slopes_xy(
    starts: NDArray[np.int64],
    t: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    half: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`windowed_slopes` of ``x`` and of ``y`` in one pass: the windows, the sums over
    ``t`` and the denominator are found once for both, and each sum takes its terms in the same
    order as in :func:`windowed_slopes`, so both slopes are the same bits (tested) at about the
    cost of one (the sums' chains of additions run side by side)."""
    n = t.shape[0]
    ox = np.full(n, np.nan)
    oy = np.full(n, np.nan)
    for k in range(starts.shape[0] - 1):
        a = starts[k]
        b = starts[k + 1]
        lo = a
        hi = a
        for i in range(a, b):
            lo, hi = _window(t, half, a, b, i, lo, hi)
            m = hi - lo + 1
            if m < 3:
                continue
            st = 0.0
            sx = 0.0
            sy = 0.0
            for j in range(lo, hi + 1):
                st += t[j] - t[i]
                sx += x[j]
                sy += y[j]
            mt = st / m
            mx = sx / m
            my = sy / m
            nx = 0.0
            ny = 0.0
            den = 0.0
            for j in range(lo, hi + 1):
                dt = t[j] - t[i] - mt
                nx += dt * (x[j] - mx)
                ny += dt * (y[j] - my)
                den += dt * dt
            if den > 0.0:
                ox[i] = nx / den
                oy[i] = ny / den
    return ox, oy


def windowed_slopes_py(
    starts: NDArray[np.int64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    half: NDArray[np.int64],
) -> NDArray[np.float64]:
    """Readable reference of :func:`windowed_slopes` (``np.polyfit`` per point)."""
    out = np.full(len(t), np.nan)
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        for i in range(a, b):
            sel = np.abs(t[a:b] - t[i]) <= half[i]
            if sel.sum() >= 3:
                out[i] = np.polyfit(t[a:b][sel] - t[i], v[a:b][sel], 1)[0]
    return out


def track_velocities(
    tracks: pd.DataFrame,
    target_disp_px: float = 3.0,
    min_window: int = 3,
    max_window: int = 41,
    probe_window: int = 5,
) -> pd.DataFrame:
    """Add ``vx_px_fr``, ``vy_px_fr`` (px/frame) by windowed linear fits along each trajectory.

    The window of each point is the odd number of frames ``w`` closest to
    ``1 + target_disp_px / |v|`` within ``[min_window, max_window]``, with ``|v|`` the local speed
    from a first fit over ``probe_window`` frames (then smoothed over the same window), so the
    displacement over the window is about ``target_disp_px``.

    Parameters
    ----------
    tracks : DataFrame
        ``particle``, ``frame``, ``x_px``, ``y_px``.
    target_disp_px : float
        Displacement over the window, px.
    min_window, max_window, probe_window : int
        Odd window lengths, frames.

    Returns
    -------
    DataFrame
        A copy of ``tracks`` sorted by particle and frame, with ``vx_px_fr``, ``vy_px_fr`` and
        ``window_fr`` (the window used, frames).
    """
    check_columns(tracks.columns, ("particle", "frame", "x_px", "y_px"), "tracks")
    check_positive("target_disp_px", target_disp_px)
    for name, w in (("min_window", min_window), ("max_window", max_window),
                    ("probe_window", probe_window)):
        if int(w) != w or w < 3 or w % 2 == 0:
            raise InputError(f"{name} = {w!r}: expected an odd number of frames >= 3")
    if min_window > max_window:
        raise InputError(f"min_window = {min_window} > max_window = {max_window}")
    out = tracks.sort_values(["particle", "frame"], kind="mergesort").reset_index(drop=True)
    n = len(out)
    if n == 0:
        for c in ("vx_px_fr", "vy_px_fr"):
            out[c] = np.empty(0)
        out["window_fr"] = np.empty(0, np.int64)
        return out
    pid = out["particle"].to_numpy()
    starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1], True]).astype(np.int64)
    starts[-1] = n
    t = out["frame"].to_numpy(np.float64)
    x = out["x_px"].to_numpy(np.float64)
    y = out["y_px"].to_numpy(np.float64)
    h0 = np.full(n, probe_window // 2, np.int64)
    speed = np.hypot(*_windowed_slopes_xy(starts, t, x, y, h0))
    # smooth the probe speed along the track (running mean over the probe window, NaN-aware)
    sm = windowed_mean(starts, t, np.nan_to_num(speed), np.isfinite(speed).astype(float), h0)
    with np.errstate(divide="ignore", invalid="ignore"):
        width = 1.0 + target_disp_px / sm
    width = np.where(np.isfinite(width), width, max_window)
    half = np.clip(np.round((width - 1) / 2), min_window // 2, max_window // 2).astype(np.int64)
    out["vx_px_fr"], out["vy_px_fr"] = _windowed_slopes_xy(starts, t, x, y, half)
    out["window_fr"] = (2 * half + 1).astype(np.int64)
    return out


@numba.njit(cache=True, nogil=True)
def windowed_mean(
    starts: NDArray[np.int64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    weight: NDArray[np.float64],
    half: NDArray[np.int64],
) -> NDArray[np.float64]:
    """Weighted mean of ``v`` over ``|t - t_i| <= half_i`` within each track (NaN if no weight)."""
    n = t.shape[0]
    out = np.full(n, np.nan)
    for k in range(starts.shape[0] - 1):
        a = starts[k]
        b = starts[k + 1]
        for i in range(a, b):
            s = 0.0
            ws = 0.0
            j = i
            while j >= a and t[j] >= t[i] - half[i]:
                s += v[j] * weight[j]
                ws += weight[j]
                j -= 1
            j = i + 1
            while j < b and t[j] <= t[i] + half[i]:
                s += v[j] * weight[j]
                ws += weight[j]
                j += 1
            if ws > 0.0:
                out[i] = s / ws
    return out


def windowed_mean_py(
    starts: NDArray[np.int64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    weight: NDArray[np.float64],
    half: NDArray[np.int64],
) -> NDArray[np.float64]:
    """Readable reference of :func:`windowed_mean`."""
    out = np.full(len(t), np.nan)
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        for i in range(a, b):
            sel = np.abs(t[a:b] - t[i]) <= half[i]
            ws = weight[a:b][sel].sum()
            if ws > 0:
                out[i] = (v[a:b][sel] * weight[a:b][sel]).sum() / ws
    return out
