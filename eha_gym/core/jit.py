"""``numba.njit`` where numba is, the function itself where it is not.

The rig's physics (:mod:`eha_gym.core.hydraulic_physics`) is written as plain
Python functions on floats and decorated with :func:`njit`. Where numba is
importable (``pip install eha-gym[fast]``) and the environment variable
``EHA_GYM_NUMBA`` is not ``0`` when this module is imported, :func:`njit` is
``numba.njit(cache=True, error_model="numpy")``: numba compiles the functions as
they are written, on first call, and keeps the machine code in its on-disk cache
(``__pycache__`` beside the source, else the user's cache folder, or
``NUMBA_CACHE_DIR``), so a later process loads it instead of compiling (where no
location is writable, every process compiles). Otherwise :func:`njit` returns the
function unchanged and the physics runs as Python. The choice is made once per
process.

``error_model="numpy"``: a division by zero gives inf or nan, as numpy's, where
Python's floats raise. No fast-math: the compiled functions call the C library's
``exp``, ``log``, ``tanh`` and ``pow`` as Python's ``math`` and float operators do.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

__all__ = ["ENABLED", "ENV_VAR", "njit"]

ENV_VAR = "EHA_GYM_NUMBA"
"""``EHA_GYM_NUMBA=0`` at import: the physics runs as Python even where numba is."""

F = TypeVar("F", bound=Callable[..., Any])


def _numba() -> ModuleType | None:
    if os.environ.get(ENV_VAR, "1").strip() == "0":
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_NUMBA = _numba()

ENABLED = _NUMBA is not None
"""Whether :func:`njit` compiles (numba importable, ``EHA_GYM_NUMBA`` not ``0``)."""


def njit(fn: F | None = None, *, inline: bool = False) -> Any:
    """``fn`` compiled by numba (cached on disk) where :data:`ENABLED`, else ``fn``.

    Parameters
    ----------
    fn : function
        A plain function of numbers, tuples and arrays (``@njit``), or None for
        ``@njit(inline=True)``.
    inline : bool, default False
        Have numba inline ``fn`` into the compiled functions that call it
        (``inline="always"``): for a helper that returns many values (as a
        NamedTuple) to callers that use some of them. No effect as Python.

    Examples
    --------
    >>> @njit
    ... def twice(x):
    ...     return 2.0 * x
    >>> twice(1.5)
    3.0
    """
    if fn is None:
        return lambda f: njit(f, inline=inline)
    if _NUMBA is None:
        return fn
    options = {"error_model": "numpy", "inline": "always" if inline else "never"}
    try:
        compiled: F = _NUMBA.njit(cache=True, **options)(fn)
    except RuntimeError:  # no writable cache location: compiled in every process
        compiled = _NUMBA.njit(**options)(fn)
    return compiled
