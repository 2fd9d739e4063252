"""Exceptions and boundary validation shared by every part of shearseg.

Validate at the boundary (files, command line, configuration, public constructors) and name the
parameter, file or field together with what was expected; inside, trust validated data.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = [
    "ShearsegError",
    "InputError",
    "FitError",
    "check_finite",
    "check_int",
    "check_positive",
    "check_in_open_interval",
    "check_columns",
    "check_samples",
]


class ShearsegError(Exception):
    """Base class of every error raised on purpose by shearseg (command-line exit code 1)."""


class InputError(ShearsegError, ValueError):
    """Bad input from a user: a parameter, file or field (command-line exit code 2).

    The message names the parameter/file/field and states what was expected.
    """


class FitError(ShearsegError, RuntimeError):
    """A fit or calibration that did not succeed; no parameters are invented."""


def _where(where: str | None) -> str:
    return f"{where}: " if where else ""


def check_finite(name: str, value: Any, where: str | None = None) -> Any:
    """Raise :class:`InputError` unless every element of ``value`` is a finite number."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{_where(where)}{name} = {value!r}: expected a number") from exc
    bad = ~np.isfinite(arr)
    if bad.any():
        if arr.ndim == 0:
            raise InputError(f"{_where(where)}{name} = {value!r}: expected a finite number")
        # An array can be huge: name how many values are bad and where the first one is.
        first = np.argwhere(bad)[0]
        index = int(first[0]) if first.size == 1 else tuple(int(i) for i in first)
        raise InputError(
            f"{_where(where)}{name}: {int(bad.sum())} of {arr.size} values are not finite "
            f"(first at index {index}: {arr[tuple(first)]!r}); expected finite numbers"
        )
    return value


def check_int(name: str, value: Any, minimum: int | None = None,
              where: str | None = None) -> int:
    """Raise :class:`InputError` unless ``value`` is an integer (not a bool) ``>= minimum``.

    Examples
    --------
    >>> check_int("cells", 400, minimum=2)
    400
    >>> check_int("cells", 2.5)
    Traceback (most recent call last):
    ...
    shearseg.errors.InputError: cells = 2.5: expected an integer
    """
    # bool is an int subclass; True as a cell count is always a mistake.
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(f"{_where(where)}{name} = {value!r}: expected an integer")
    if minimum is not None and value < minimum:
        raise InputError(f"{_where(where)}{name} = {value!r}: must be at least {minimum}")
    return int(value)


def check_positive(name: str, value: float, where: str | None = None) -> float:
    """Raise :class:`InputError` unless ``value`` is a finite number > 0."""
    check_finite(name, value, where)
    if not float(value) > 0:
        raise InputError(f"{_where(where)}{name} = {value!r}: must be positive")
    return float(value)


def check_in_open_interval(
    name: str, value: float, lo: float, hi: float, where: str | None = None
) -> float:
    """Raise :class:`InputError` unless ``lo < value < hi``."""
    check_finite(name, value, where)
    if not (lo < float(value) < hi):
        raise InputError(f"{_where(where)}{name} = {value!r}: must lie in ({lo:g}, {hi:g})")
    return float(value)


def check_columns(columns: Iterable[str], required: Iterable[str], where: str) -> None:
    """Raise :class:`InputError` naming ``where`` (a file) and the missing columns."""
    have = list(columns)
    missing = [c for c in required if c not in have]
    if missing:
        raise InputError(
            f"{where}: missing column(s) {', '.join(missing)}; found {', '.join(map(str, have))}"
        )


def check_samples(x_name: str, x: Any, y_name: str, y: Any, *, where: str | None = None,
                  min_size: int = 2, increasing: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Validate two 1-D sample arrays ``x`` (the abscissa) and ``y`` of equal length.

    Checks, in this order: numbers, 1-D and equal length, at least ``min_size`` samples, finite
    values (naming the first bad index), and with ``increasing`` strictly increasing ``x``.

    Returns
    -------
    (ndarray, ndarray)
        ``x`` and ``y`` as 1-D float64 arrays.

    Examples
    --------
    >>> check_samples("t_s", [0, 1, 2], "H_mm", [41, 41.5, 41.2])[0].tolist()
    [0.0, 1.0, 2.0]
    >>> check_samples("z", [0, 0.5, 0.4], "u", [1, 0.5, 0])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    shearseg.errors.InputError: z must be strictly increasing; z[2] = 0.4 follows z[1] = 0.5 ...
    """
    w = _where(where)
    try:
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{w}{x_name} and {y_name} must be numbers ({exc})") from exc
    if xa.ndim != 1 or xa.shape != ya.shape:
        raise InputError(f"{w}{x_name} and {y_name} must be 1-D of equal length, "
                         f"got shapes {xa.shape} and {ya.shape}")
    if xa.size < min_size:
        raise InputError(f"{w}{x_name} has {xa.size} sample(s); expected at least {min_size}")
    for name, arr in ((x_name, xa), (y_name, ya)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise InputError(f"{w}{name}[{i}] = {float(arr[i])!r}: expected finite numbers "
                             f"({bad.size} NaN/infinite value(s), first at index {i})")
    if increasing:
        d = np.diff(xa)
        if np.any(d <= 0):
            i = int(np.flatnonzero(d <= 0)[0])
            what = "repeated" if d[i] == 0 else "unsorted"
            raise InputError(f"{w}{x_name} must be strictly increasing; {x_name}[{i + 1}] = "
                             f"{xa[i + 1]:g} follows {x_name}[{i}] = {xa[i]:g} ({what})")
    return xa, ya
