"""Matplotlib figures of an episode, imported lazily by the envs."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["render_episode", "close_figure", "require_matplotlib"]


def require_matplotlib() -> Any:
    """Import matplotlib with the Agg backend, or explain which extra to install."""
    try:
        import matplotlib

        if matplotlib.get_backend().lower() not in ("agg",) and not _has_display():
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'matplotlib is not installed, run `pip install "eha-gym[plot]"`'
        ) from e
    return plt


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def render_episode(
    log: dict[str, np.ndarray],
    change_times: Sequence[float],
    duration: float,
    u_max: float,
    *,
    fig: Any = None,
    human: bool = False,
) -> tuple[np.ndarray, Any]:
    """Draw reference, position and valve voltage against time.

    Returns the RGB frame, shape (height, width, 3), uint8, and the figure (reused on
    the next call).
    """
    plt = require_matplotlib()
    if fig is None:
        fig, _ = plt.subplots(2, 1, figsize=(6.4, 4.8), dpi=80, sharex=True)
    ax_y, ax_u = fig.axes
    ax_y.clear()
    ax_u.clear()
    t = log["time"]
    ax_y.plot(t, 1e3 * log["reference"], "k--", lw=1, label="reference")
    ax_y.plot(t, 1e3 * log["position"], "C0", lw=1.2, label="position")
    ax_y.set_ylabel("position [mm]")
    ax_y.legend(loc="upper right", fontsize=8)
    ax_u.step(t, log["valve_voltage"], "C1", where="post", lw=1)
    ax_u.axhline(u_max, color="0.6", lw=0.8, ls=":")
    ax_u.axhline(-u_max, color="0.6", lw=0.8, ls=":")
    ax_u.set_ylabel("valve [V]")
    ax_u.set_xlabel("time [s]")
    ax_u.set_xlim(0.0, duration)
    for tc in change_times:
        for ax in (ax_y, ax_u):
            ax.axvline(tc, color="C3", lw=1, ls="-.")
    ax_y.set_title(
        "EHA position loop" + ("  (plant change marked)" if change_times else "")
    )
    fig.tight_layout()
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if human:
        plt.pause(0.001)
    return frame, fig


def close_figure(fig: Any) -> None:
    """Close a figure made by :func:`render_episode`."""
    import matplotlib.pyplot as plt

    plt.close(fig)
