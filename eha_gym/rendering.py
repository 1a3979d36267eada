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


def _new_figure(plt: Any, change_times: Sequence[float], duration: float, u_max: float):
    fig, (ax_y, ax_u) = plt.subplots(2, 1, figsize=(6.4, 4.8), dpi=80, sharex=True)
    lines = {
        "reference": ax_y.plot([], [], "k--", lw=1, label="reference")[0],
        "position": ax_y.plot([], [], "C0", lw=1.2, label="position")[0],
        "now": ax_y.plot([], [], "C0o", ms=4)[0],
        "valve": ax_u.step([], [], "C1", where="post", lw=1)[0],
        "valve_now": ax_u.plot([], [], "C1o", ms=4)[0],
    }
    for level in (u_max, -u_max):
        ax_u.axhline(level, color="0.6", lw=0.8, ls=":")
    for tc in change_times:
        for ax in (ax_y, ax_u):
            ax.axvline(tc, color="C3", lw=1, ls="-.")
    ax_y.set_ylabel("position [mm]")
    ax_u.set_ylabel("valve [V]")
    ax_u.set_xlabel("time [s]")
    ax_u.set_xlim(0.0, duration)
    ax_u.set_ylim(-1.1 * u_max, 1.1 * u_max)
    # Above the data, never on it.
    ax_y.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, fontsize=8,
                frameon=False)  # fmt: skip
    title = "EHA position loop" + ("  (red: plant change)" if change_times else "")
    ax_y.set_title(title, loc="left", fontsize=10)
    fig.tight_layout()
    fig._eha_lines = lines
    return fig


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

    The figure is built on the first call and its lines updated afterwards (pass
    the returned figure back); the latest sample is a dot, so the first frame shows
    the initial state.

    Returns the RGB frame, shape (height, width, 3), uint8, and the figure.
    """
    plt = require_matplotlib()
    if fig is None or not hasattr(fig, "_eha_lines"):
        fig = _new_figure(plt, change_times, duration, u_max)
    lines = fig._eha_lines
    t = log["time"]
    ref, pos, u = 1e3 * log["reference"], 1e3 * log["position"], log["valve_voltage"]
    lines["reference"].set_data(t, ref)
    lines["position"].set_data(t, pos)
    lines["now"].set_data(t[-1:], pos[-1:])
    lines["valve"].set_data(t[: u.size], u)
    lines["valve_now"].set_data(t[u.size - 1 : u.size], u[-1:])
    ax_y = fig.axes[0]
    finite = np.concatenate((ref[np.isfinite(ref)], pos[np.isfinite(pos)]))
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    pad = max(0.05 * (hi - lo), 1.0)
    ax_y.set_ylim(lo - pad, hi + pad)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    if human:
        plt.pause(0.001)
    return frame, fig


def close_figure(fig: Any) -> None:
    """Close a figure made by :func:`render_episode`."""
    import matplotlib.pyplot as plt

    plt.close(fig)
