"""Small, fast, picklable stand-ins used to test and demonstrate :mod:`shearseg.pipeline`
(``analyze`` and its stages).

- :class:`BlobMovie`: a frame source of Gaussian blobs on a small image, sheared along x
  (``u`` decays with height), with chosen unreadable frames and an optional delay per frame;
- :class:`BlobDetect`: a threshold + centre-of-mass detector for it, which can crash its own
  worker process once (to test that Dask retries a task whose worker died);
- :class:`NearestLink`: trackpy linking per size plus a centred windowed linear fit of the
  velocity, with the same output columns as :func:`shearseg.imaging.track.link_tracks`.

They are deterministic functions of their parameters, so two runs give identical tables.
"""

from __future__ import annotations

import errno
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy import ndimage

from ..errors import InputError
from ..imaging.io import FrameReadError, FrameSource

__all__ = ["BlobMovie", "BlobDetect", "NearestLink", "windowed_velocity"]


class BlobMovie(FrameSource):
    """Blobs moving along +x with speed ``u0_px_fr * exp(-(rows - y) / decay_px)``.

    Parameters
    ----------
    n_frames : int
        Number of frames.
    shape : (int, int)
        Frame shape (rows, cols), px.
    n_blobs : int
        Number of blobs (half small, sigma 1.5 px; half large, sigma 3 px).
    u0_px_fr : float
        Speed at the bottom edge, px/frame.
    seed : int
        Seed of the initial positions.
    bad_frames : tuple of int
        Positions whose read raises :class:`~shearseg.imaging.io.FrameReadError`.
    delay_s : float
        Sleep per frame read, s (to make a run slow enough to interrupt in a test).
    """

    def __init__(self, n_frames: int = 40, shape: tuple[int, int] = (64, 160), n_blobs: int = 6,
                 u0_px_fr: float = 1.5, seed: int = 0, bad_frames: tuple[int, ...] = (),
                 delay_s: float = 0.0, fps: float = 100.0, px_per_mm: float = 4.0) -> None:
        self.n_frames = int(n_frames)
        self.shape = (int(shape[0]), int(shape[1]))
        self.n_blobs = int(n_blobs)
        self.u0_px_fr = float(u0_px_fr)
        self.seed = int(seed)
        self.bad_frames = tuple(int(b) for b in bad_frames)
        self.delay_s = float(delay_s)
        self.fps = float(fps)
        self.px_per_mm = float(px_per_mm)
        self.name = f"blobs(seed={seed})"
        rows, cols = self.shape
        rng = np.random.default_rng(self.seed)
        # rows spread evenly so that blobs never overlap; x random
        self._y = np.linspace(5.0, rows - 6.0, self.n_blobs) + rng.uniform(-0.3, 0.3, self.n_blobs)
        self._x0 = rng.uniform(0, cols, self.n_blobs)
        self._sigma = np.where(np.arange(self.n_blobs) % 2 == 0, 1.5, 3.0)
        self._u = self.u0_px_fr * np.exp(-(rows - 0.5 - self._y) / (rows / 3.0))

    def __len__(self) -> int:
        return self.n_frames

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.n_frames, self.shape, self.n_blobs, self.u0_px_fr, self.seed,
                             self.bad_frames, self.delay_s, self.fps, self.px_per_mm))

    def positions(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """True blob centres (x_px, y_px) in frame ``k`` (x wraps around the width)."""
        return (self._x0 + self._u * k) % self.shape[1], self._y

    def _read(self, k: int) -> NDArray[np.float32]:
        if self.delay_s:
            time.sleep(self.delay_s)
        if k in self.bad_frames:
            raise FrameReadError(self.name, k, "corrupt frame (test)")
        rows, cols = self.shape
        yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
        img = np.zeros(self.shape)
        x, y = self.positions(k)
        for xi, yi, s in zip(x, y, self._sigma, strict=True):
            dx = (xx - xi + cols / 2) % cols - cols / 2  # periodic in x
            r2 = (dx**2 + (yy - yi) ** 2) / (2 * s * s)
            near = r2 < 50.0  # exp(-50) ~ 2e-22: nothing visible beyond
            img[near] += 0.8 * np.exp(-r2[near])
        return np.clip(img, 0, 1).astype(np.float32)


@dataclass(frozen=True)
class BlobDetect:
    """Threshold + centre of mass per connected region; size "L" when the area exceeds ``area_px``.

    Parameters
    ----------
    on_error : {"raise", "skip"}
        Unreadable frames: raise, or skip and report them.
    threshold : float
        Intensity threshold (dimensionless).
    area_px : float
        Area separating small from large regions, px^2.
    crash_marker : str
        When set and the file does not exist, create it and kill this process (a worker crash);
        the retried task then runs normally.
    full_disk_marker : str
        When set and the file does not exist, create it and fail the first chunk from frame 20
        on with ``OSError(ENOSPC)`` (a full disk).
    cancel_marker : str
        When set (under a Dask cluster), the first ``cancel_times`` calls, counted in this file,
        have the cluster cancel their own task, as a scheduler that loses a task does.
    cancel_times : int
        How many calls ``cancel_marker`` cancels.
    """

    on_error: str = "raise"
    threshold: float = 0.2
    area_px: float = 40.0
    crash_marker: str = ""
    full_disk_marker: str = ""
    cancel_marker: str = ""
    cancel_times: int = 1

    def describe(self) -> str:
        """The parameters that determine the output (for the run's manifest)."""
        return f"BlobDetect(threshold={self.threshold!r}, area_px={self.area_px!r})"

    def __call__(self, frames: Any) -> tuple[pd.DataFrame, pd.DataFrame]:
        if self.crash_marker and not Path(self.crash_marker).exists():
            Path(self.crash_marker).write_text(str(os.getpid()))
            os._exit(17)  # the worker process dies mid-task
        if self.cancel_marker:
            _cancel_own_task(Path(self.cancel_marker), self.cancel_times)
        if self.full_disk_marker and not Path(self.full_disk_marker).exists() \
                and frames.frame_index[0] >= 20:
            Path(self.full_disk_marker).write_text("full")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        rows: list[tuple[int, float, float, str, float]] = []
        skipped: list[tuple[int, str]] = []
        for k, number in enumerate(frames.frame_index):
            try:
                img = frames[k]
            except InputError as exc:
                if self.on_error != "skip":
                    raise
                skipped.append((int(number), str(exc)))
                continue
            mask = img > self.threshold
            lab, n = ndimage.label(mask)
            if n == 0:
                continue
            idx = np.arange(1, n + 1)
            com = ndimage.center_of_mass(img, lab, idx)
            area = ndimage.sum_labels(mask, lab, idx)
            peak = ndimage.maximum(img, lab, idx)
            for (cy, cx), a, p in zip(com, area, peak, strict=True):
                rows.append((int(number), float(cx), float(cy),
                             "L" if a > self.area_px else "S", float(p)))
        df = pd.DataFrame(rows, columns=["frame", "x_px", "y_px", "size", "score"])
        df["frame"] = df["frame"].astype(np.int64)
        sk = pd.DataFrame({"frame": np.array([s[0] for s in skipped], np.int64),
                           "error": [s[1] for s in skipped]})
        return df, sk


def _cancel_own_task(marker: Path, times: int) -> None:
    """Have the cluster cancel the running task while ``marker`` counts fewer than ``times``."""
    import time

    from distributed import Future, get_client, get_worker

    done = int(marker.read_text()) if marker.exists() else 0
    if done >= times:
        return
    marker.write_text(str(done + 1))
    client = get_client()
    client.cancel([Future(get_worker().get_current_task(), client=client)], force=True)
    time.sleep(1.0)  # the cancellation reaches the driver before a result could


def windowed_velocity(tracks: pd.DataFrame, half_window: int) -> pd.DataFrame:
    """Velocity (px/frame) from a least-squares line over frames ``f - h .. f + h`` of a track.

    Readable reference: a loop over rows. NaN where fewer than 3 points are in the window.
    """
    vx = np.full(len(tracks), np.nan)
    vy = np.full(len(tracks), np.nan)
    for _, g in tracks.groupby("particle", sort=False):
        f = g["frame"].to_numpy(float)
        x = g["x_px"].to_numpy(float)
        y = g["y_px"].to_numpy(float)
        pos = tracks.index.get_indexer(g.index)
        for j in range(len(g)):
            sel = np.abs(f - f[j]) <= half_window
            if sel.sum() < 3:
                continue
            ff = f[sel] - f[sel].mean()
            vx[pos[j]] = np.dot(ff, x[sel] - x[sel].mean()) / np.dot(ff, ff)
            vy[pos[j]] = np.dot(ff, y[sel] - y[sel].mean()) / np.dot(ff, ff)
    return tracks.assign(vx_px_fr=vx, vy_px_fr=vy)


@dataclass(frozen=True)
class NearestLink:
    """trackpy linking per size (ids unique across sizes) and a windowed velocity fit.

    Parameters
    ----------
    search_range_px : float
        Largest displacement between frames, px.
    memory : int
        Frames a particle may vanish for and keep its id.
    half_window : int
        Half width of the velocity-fit window, frames.
    """

    search_range_px: float = 4.0
    memory: int = 0
    half_window: int = 3

    def __call__(self, features: pd.DataFrame) -> pd.DataFrame:
        import trackpy as tp

        tp.quiet()
        parts = []
        offset = 0
        for size in ("S", "L"):
            f = features[features["size"] == size]
            if not len(f):
                continue
            with warnings.catch_warnings():  # trackpy 0.7 uses pandas' deprecated inplace=
                warnings.simplefilter("ignore", FutureWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                t = tp.link(f.rename(columns={"x_px": "x", "y_px": "y"}).reset_index(drop=True),
                            self.search_range_px, memory=self.memory)
            t = t.rename(columns={"x": "x_px", "y": "y_px"})
            t["particle"] = t["particle"].astype(np.int64) + offset
            offset = int(t["particle"].max()) + 1
            parts.append(t)
        tracks = pd.concat(parts, ignore_index=True)
        tracks = tracks.sort_values(["frame", "x_px", "y_px", "size"], kind="mergesort")
        return windowed_velocity(tracks.reset_index(drop=True), self.half_window)
