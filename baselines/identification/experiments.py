"""Identification experiments on an eha_gym env and the offline model."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from baselines.identification.instrumental import METHODS, fit_model
from eha_gym.core.models import ARXModel

__all__ = ["identify_offline_model", "run_identification_experiment"]


def run_identification_experiment(
    env: Any,
    *,
    seed: int = 0,
    amplitude: float = 0.7,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run the paper's identification experiment (Figure 5) on an eha_gym env.

    ``u(k) = amplitude e(k) - 30 (y_m(k) - y_m(0))`` with ``e`` a random binary
    sequence held 2 samples (``np.random.default_rng(seed)``) and ``y_m`` the
    measured position: the weak proportional feedback keeps a near-integrating rod
    inside its stroke (the paper's "regulator in the EHA system"). One full episode
    of the env (50 s at 50 ms by default).

    Returns
    -------
    u : ndarray, shape (N,)
        Applied valve voltages u(0..N-1) [V].
    y : ndarray, shape (N,)
        Measured positions y(0..N-1) [m] (y(k) precedes u(k)).
    """
    rng = np.random.default_rng(seed)
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    n = int(base.max_steps)
    e = np.repeat(rng.choice(np.array([-1.0, 1.0]), size=n // 2 + 1), 2)[:n]
    y0 = info["measured_position"]
    us, ys = [], []
    y = y0
    for k in range(n):
        u = float(np.clip(amplitude * e[k] - 30.0 * (y - y0), -base.u_max, base.u_max))
        ys.append(y)
        obs, _, terminated, truncated, info = env.step(np.array([u / base.u_max]))
        us.append(info["valve_voltage"])
        y = info["measured_position"]
        if terminated:
            raise RuntimeError(
                f"the identification experiment left the safe range at k={k}"
            )
    return np.asarray(us), np.asarray(ys)


def identify_offline_model(
    env_id: str = "EHA-Physical-v1",
    *,
    seed: int = 0,
    order: int = 3,
    method: Literal["arx", "iv"] = "iv",
    amplitude: float = 2.0,
    **env_kwargs: Any,
) -> ARXModel:
    """Offline model of an env's plant: the experiment above, then a fit.

    The fit is on the position's deviation from its start, ``y - y(0)`` (a model
    without an intercept cannot carry the 75 mm offset), by instrumental variables:
    under the sensor's white noise least squares is biased (docs/DESIGN.md).

    Parameters
    ----------
    env_id : str, default "EHA-Physical-v1"
        Gymnasium id of the env.
    seed : int, default 0
        Seed of the experiment (:func:`run_identification_experiment`).
    order : int, default 3
        ``na = nb = order``, delay 1.
    method : {"arx", "iv"}, default "iv"
        Estimator (:func:`~baselines.identification.fit_model`).
    amplitude : float, default 2.0
        Excitation amplitude of the experiment, V (docs/PHYSICAL.md).
    **env_kwargs
        Passed to ``gym.make``.

    Returns
    -------
    eha_gym.core.models.ARXModel
        What the fixed and self-tuning controllers are designed on.

    Raises
    ------
    ValueError
        If ``method`` is unknown or the fit fails.

    Notes
    -----
    The plant change is switched off for the experiment (``change_time=None``):
    the offline model describes the plant as commissioned.
    """
    import gymnasium as gym

    import eha_gym  # noqa: F401

    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    env = gym.make(env_id, change_time=None, **env_kwargs)
    u, y = run_identification_experiment(env, seed=seed, amplitude=amplitude)
    fit = fit_model(y - y[0], u, order, order, 1, method=method)
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    name = (
        f"offline {'ARX' if method == 'arx' else method.upper()}({order}) of {env_id}"
    )
    return ARXModel(fit.A, fit.B, dt, name=name)
