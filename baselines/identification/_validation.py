"""Argument checks shared by the identification modules (private)."""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def as_signal(x: ArrayLike, name: str) -> FloatArray:
    """Return ``x`` as a finite 1-D float64 array or raise ValueError."""
    problem = None
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        problem = f"must be a 1-D array of real numbers: {e}"
    else:
        bad = np.flatnonzero(~np.isfinite(arr)) if arr.ndim == 1 else None
        if bad is None:
            problem = f"must be 1-D, got shape {arr.shape}"
        elif bad.size:
            problem = f"must be finite, got {float(arr[bad[0]])} at index {bad[0]}"
    if problem is not None:
        raise ValueError(f"{name} {problem}")
    return arr


def as_int(x: Any, name: str, minimum: int) -> int:
    """Return ``x`` as an int >= minimum or raise ValueError."""
    if isinstance(x, bool) or not isinstance(x, Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {x!r}")
    if int(x) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {x!r}")
    return int(x)


def as_positive_float(x: Any, name: str) -> float:
    """Return ``x`` as a finite float > 0 or raise ValueError."""
    if isinstance(x, bool) or not isinstance(x, Real):
        raise ValueError(f"{name} must be a finite real number > 0, got {x!r}")
    val = float(x)
    if not (math.isfinite(val) and val > 0.0):
        raise ValueError(f"{name} must be a finite real number > 0, got {x!r}")
    return val


def same_length(y: FloatArray, u: FloatArray, ny: str, nu: str) -> None:
    if y.shape != u.shape:
        raise ValueError(
            f"{ny} and {nu} must have the same length, got {y.size} and {u.size}"
        )
