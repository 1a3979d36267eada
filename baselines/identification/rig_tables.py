"""The rig's calibration tables: EHA-Physical-v1 against the paper's model H.

The paper's identification experiment (:func:`run_identification_experiment`: a
random binary input held 2 samples, 30 V/m position feedback, 50 s at 50 ms) on
``gym.make("EHA-Physical-v1", schedule=params, measurement_noise_std=noise)``, the
position as its deviation from the start, ``y - y(0)`` (an ARX model without an
intercept cannot carry the 75 mm offset), the input as its deviation from the
input offset (:func:`input_offset`). Each function returns the lines of a
markdown table; ``scripts/calibrate_physical.py`` writes them into
``docs/PHYSICAL.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from baselines.identification.experiments import run_identification_experiment
from baselines.identification.instrumental import fit_model
from eha_gym.core.arx_fit import arx_least_squares
from eha_gym.core.hydraulics import (
    FAULT_SEVERITIES,
    SCENARIO_FAMILIES,
    HydraulicParams,
    HydraulicPlant,
    model_change,
    reference_arx,
)

__all__ = [
    "family_lines",
    "poles_lines",
    "sensor_lines",
    "severity_lines",
    "sweep_lines",
    "table1_lines",
]

H_POLES = (0.9976, 0.7185, 0.1249)  # the paper's H (Table 2, a3 = -0.08952)
H_GAIN = 0.245  # m/s per V: B(1) / ((1 - 0.7185)(1 - 0.1249)) / 50 ms
PAPER_FIT = {2: 79.36, 3: 84.63, 4: 84.15, 5: 83.90}  # Table 1, % of fit
ORDERS = (1, 2, 3, 4, 5)
_Method = Literal["arx", "iv"]  # fit_model's methods


def experiment(params: Any, amplitude: float, noise: float, seed: int) -> Any:
    """(u, y - y(0)) of the identification experiment on EHA-Physical-v1."""
    env = gym.make("EHA-Physical-v1", schedule=params, measurement_noise_std=noise)
    u, y = run_identification_experiment(env, seed=seed, amplitude=amplitude)
    return u, y - y[0]


def input_offset(y: Any, u: Any, order: int = 3) -> float:
    """The command at which the rod holds still on average, V (MATLAB's input offset).

    An unbalanced load makes a single-rod cylinder extend and retract at different
    speeds; under the experiment's binary input (``|u| ~ amplitude``) that acts as
    an offset ``u0`` of the input. It is ``-c0 / B(1)`` of the least-squares ARX fit
    with an intercept ``c0`` (:func:`~eha_gym.core.arx_fit.arx_least_squares`).
    """
    th = arx_least_squares(y, u, order, order, 1, order, intercept=True).theta
    return float(-th[-1] / np.sum(th[order : 2 * order]))


def fits(
    params: Any,
    amplitude: float,
    noise: float,
    seed: int,
    method: _Method,
    offset: bool = True,
) -> tuple[float, list[Any]]:
    """Input offset and ``(order, fit, validation fit %)`` of orders 1-5.

    Estimated on seed ``seed``, validated on ``seed + 1``, both on ``u - u0`` with
    the estimation run's :func:`input_offset` (``offset=False``: ``u0 = 0``).
    """
    u, y = experiment(params, amplitude, noise, seed)
    uv, yv = experiment(params, amplitude, noise, seed + 1)
    u0 = input_offset(y, u) if offset else 0.0
    k0 = max(ORDERS)  # every order on the same rows
    out = []
    for n in ORDERS:
        f = fit_model(y, u - u0, n, n, 1, method=method, start=k0)
        out.append((n, f, f.fit_percent(yv, uv - u0)))
    return u0, out


def poles_and_gain(theta: Any) -> tuple[np.ndarray, float]:
    """Poles (largest real part first) and velocity gain (m/s per V) of an ARX3."""
    th = np.asarray(theta, dtype=np.float64)
    poles = np.roots(np.r_[1.0, th[:3]])
    poles = poles[np.argsort(-poles.real)]
    lag = np.prod(1.0 - poles[1:]).real
    return poles, float(th[3:6].sum() / lag / 0.05)


def fmt_poles(poles: np.ndarray) -> str:
    return ", ".join(
        f"{p.real:.3f}" if abs(p.imag) < 1e-9 else f"{p.real:.3f}{p.imag:+.3f}j"
        for p in poles
    )


def fmt_fit(value: float) -> str:
    """A fit in %; a diverging simulation and fits below -999 % by name."""
    if not math.isfinite(value):
        return "diverges"
    return "< -999" if value < -999.0 else f"{value:.1f}"


def table1_lines(amplitude: float, noise: float, seed: int) -> list[str]:
    """Table 1 of the nominal rig: loss, validation fit and FPE by order."""
    nominal = HydraulicParams()
    u0, iv = fits(nominal, amplitude, noise, seed, "iv")
    _, ls = fits(nominal, amplitude, noise, seed, "arx")
    lines = [
        f"Seeds {seed}/{seed + 1}, {amplitude:g} V, {noise * 1e6:g} um noise, "
        f"input offset {u0:+.4f} V.",
        "",
        "| Model order | " + " | ".join(str(n) for n in ORDERS) + " |",
        "|---" + "|---:" * len(ORDERS) + "|",
    ]
    for name, rows in (("IV", iv), ("least squares", ls)):
        for label, cell in (
            ("loss", lambda f, _: f"{f.loss:.3g}"),
            ("% of fit (validation)", lambda _, v: fmt_fit(v)),
            ("FPE", lambda f, _: f"{f.fpe:.3g}"),
        ):
            cells = " | ".join(cell(f, v) for _, f, v in rows)
            lines.append(f"| {name}: {label} | {cells} |")
    paper = " | ".join(str(PAPER_FIT.get(n, "")) for n in ORDERS)
    lines.append(f"| paper: % of fit | {paper} |")
    return lines


def poles_lines(amplitude: float, noise: float) -> list[str]:
    """The order-3 poles of seeds 0-9 against H's and the rig's elements."""
    p = HydraulicParams()
    by_hand = (
        1.0,
        math.exp(-0.05 / p.valve_time_constant),
        math.exp(-0.05 / p.sensor_time_constant),
    )
    lines = [
        "| model | poles | velocity gain (m/s per V) |",
        "|---|---|---:|",
        f"| H (paper) | {fmt_poles(np.array(H_POLES))} | {H_GAIN:.3f} |",
        f"| the rig's elements: integrator, exp(-dt/tau_v), exp(-dt/tau_f) | "
        f"{fmt_poles(np.array(by_hand))} | |",
    ]
    ref_poles, ref_gain = poles_and_gain(reference_arx(p))
    lines.append(
        f"| `reference_arx` (noise-free, least squares) | {fmt_poles(ref_poles)} | "
        f"{ref_gain:.4f} |"
    )
    method: _Method
    for method, name in (("iv", "IV"), ("arx", "least squares")):
        found = []
        for seed in range(10):
            u, y = experiment(p, amplitude, noise, seed)
            found.append(poles_and_gain(fit_model(y, u, 3, 3, 1, method=method).theta))
        P = np.array([f[0] for f in found])
        real = np.all(np.abs(P.imag) < 1e-9, axis=1)
        spans = [
            f"{P[:, i].real.min():.3f} to {P[:, i].real.max():.3f}" for i in range(3)
        ]
        gains = [f[1] for f in found]
        lines.append(
            f"| {name}, seeds 0-9 ({int(real.sum())}/10 real) | "
            f"{'; '.join(spans)} | {min(gains):.4f}-{max(gains):.4f} |"
        )
    return lines


def speed_ratio(params: Any, u: float) -> float:
    """Steady extension over retraction speed at ``+-u`` volts (0.8 s from rest)."""
    speeds = []
    for sign in (1.0, -1.0):
        plant = HydraulicPlant(params, initial_position=0.075 - 0.05 * sign)
        plant.reset()
        for _ in range(16):
            plant.step(sign * u)
        speeds.append(plant.state_info()["velocity"])
    return -speeds[0] / speeds[1]


def sweep_lines(
    amplitude: float,
    noise: float,
    masses: Sequence[float],
    supplies: Sequence[float],
    pairs: Sequence[int],
) -> list[str]:
    """Validation fits of orders 2-5 against load (kg), supply (bar), seed pair."""
    cases: list[tuple[int, _Method, bool]]
    cases = [(s, "arx", True) for s in pairs] + [(s, "iv", True) for s in pairs]
    cases.append((pairs[0], "arx", False))
    name = {"arx": "least squares", "iv": "IV"}
    head = [
        f"{name[m]}{'' if off else ' without u0'}, seeds {s}/{s + 1}"
        for s, m, off in cases
    ]
    lines = [
        f"| load (kg) | supply (bar) | extension / retraction speed at "
        f"{amplitude:g} V | u0 (V) | " + " | ".join(head) + " |",
        "|---:|---:|---:|---:|" + "---|" * len(cases),
    ]
    met: dict[_Method, list[int]]
    met = {"arx": [0, 0, 0], "iv": [0, 0, 0]}  # cells, order 3 >= 70 %, and 4, 5
    for m in masses:
        for ps in supplies:
            params = replace(HydraulicParams(), mass=m, supply_pressure=ps * 1e5)
            cells, offsets = [], []
            for seed, method, off in cases:
                u0, rows = fits(params, amplitude, noise, seed, method, off)
                offsets.append(u0)
                cells.append(" / ".join(fmt_fit(v) for n, _, v in rows if n >= 2))
                f3, f4, f5 = (v for n, _, v in rows if n >= 3)
                if off:
                    count = met[method]
                    count[0] += 1
                    count[1] += f3 >= 70.0
                    count[2] += f3 >= 70.0 and min(f4, f5) >= f3 - 3.0
            ratio = speed_ratio(params, amplitude)
            lines.append(
                f"| {m:g} | {ps:g} | {ratio:.3f} | {offsets[0]:+.3f} | "
                + " | ".join(cells)
                + " |"
            )
    lines.append("")
    for method, (n, third, all_) in met.items():
        lines.append(
            f"{name[method]} (with u0): order 3 >= 70 % in {third} of {n} cells, "
            f"and orders 4 and 5 within 3 points of it in {all_} of {n}."
        )
    return lines


def sensor_lines() -> list[str]:
    """The true and the measured position under the paper's fixed controller."""
    from baselines.control.fixed import FixedPolePlacementController

    lines = [
        "| seed | max abs(y - y_m) (mm) | rms (y - y_m) (mm) | rms (r - y) (mm) "
        "| rms (r - y_m) (mm) | end |",
        "|---:|---:|---:|---:|---:|---|",
    ]
    for seed in range(3):
        env = gym.make("EHA-Physical-v1")
        ctrl = FixedPolePlacementController(env=env)
        obs, info = env.reset(seed=seed)
        ctrl.reset()
        y, ym, r, end = [], [], [], "truncated at 50 s"
        while True:
            action, _ = ctrl.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            y.append(info["position"])
            ym.append(info["measured_position"])
            r.append(info["reference"])
            if terminated:
                end = f"terminated: {info.get('termination_reason')}"
            if terminated or truncated:
                break
        Y, YM, R = (1e3 * np.array(a) for a in (y, ym, r))

        def rms(a: np.ndarray) -> float:
            return float(np.sqrt(np.mean(a**2)))

        lines.append(
            f"| {seed} | {np.max(np.abs(Y - YM)):.3f} | {rms(Y - YM):.3f} | "
            f"{rms(R - Y):.2f} | {rms(R - YM):.2f} | {end} |"
        )
    return lines


def _change(params: HydraulicParams) -> float:
    """The identified model's change from the nominal rig's (``model_change``), %."""
    return 100 * model_change(reference_arx(HydraulicParams()), reference_arx(params))


def family_lines() -> list[str]:
    """The identified model's change under each change family (noise-free)."""
    nominal = HydraulicParams()
    poles0 = fmt_poles(poles_and_gain(reference_arx(nominal))[0])
    lines = [
        "| family | change | step response | identified poles |",
        "|---|---|---:|---|",
    ]
    lines.append(f"| (nominal) | | | {poles0} |")
    for name, (what, make) in SCENARIO_FAMILIES.items():
        params = make(nominal)
        poles = fmt_poles(poles_and_gain(reference_arx(params))[0])
        lines.append(f"| `{name}` | {what} | {_change(params):.1f} % | {poles} |")
    return lines


def severity_lines() -> list[str]:
    """The identified model's change at both ends of each severity range."""
    nominal = HydraulicParams()
    lines = ["| family | range | severity | model change at its two ends |"]
    lines.append("|---|---|---|---:|")
    for name, ranges in FAULT_SEVERITIES.items():
        for sev in ranges:
            mild, severe = (
                _change(replace(nominal, **e)) for e in (sev.mild, sev.severe)
            )
            lines.append(
                f"| `{name}` | {sev.label} | {sev.what} | {mild:.1f} - {severe:.1f} % |"
            )
    return lines
