"""Side-by-side comparison of the ARX, IV and OE fits of one record."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from baselines.identification._validation import FloatArray, as_signal
from baselines.identification.arx import ARXFit
from baselines.identification.output_error import METHODS, fit_model
from baselines.identification.residuals import ResidualAnalysis

__all__ = [
    "MethodRow",
    "compare_methods",
    "format_comparison",
    "method_comparison_report",
]


@dataclass(frozen=True, eq=False)
class MethodRow:
    """One estimator's result in :func:`compare_methods`.

    Attributes
    ----------
    method : str
        ``"arx"``, ``"iv"`` or ``"oe"``.
    fit : ARXFit
        The fit on the estimation data.
    fit_percent : float
        Simulation fit in percent on the validation data (initial conditions from
        the data, :meth:`ARXFit.fit_percent`).
    prediction_fit_percent : float
        One-step-ahead prediction fit in percent on the validation data (the
        predictor ``(1 - A) y + B u`` of each estimate).
    residuals : ResidualAnalysis
        Tests of ``fit.residuals`` (the equation error for ARX, the simulation
        error for IV and OE) against the estimation input.
    parameter_error : float or None
        ``||theta - theta_ref|| / ||theta_ref||`` when a reference was given.
    """

    method: str
    fit: ARXFit
    fit_percent: float
    prediction_fit_percent: float
    residuals: ResidualAnalysis
    parameter_error: float | None


def compare_methods(
    y: ArrayLike,
    u: ArrayLike,
    y_val: ArrayLike,
    u_val: ArrayLike,
    order: int = 3,
    *,
    nk: int = 1,
    methods: Sequence[str] = METHODS,
    reference: ArrayLike | None = None,
) -> list[MethodRow]:
    """Fit one order by several methods and validate each.

    Parameters
    ----------
    y, u : array_like, shape (N,)
        Estimation data.
    y_val, u_val : array_like, shape (N_val,)
        Validation data.
    order : int, default 3
        ``na = nb = order``.
    nk : int, default 1
        Input delay.
    methods : sequence of str, default ("arx", "iv", "oe")
        Estimators (see :func:`~baselines.identification.fit_model`).
    reference : array_like, shape (2 order,), optional
        Parameters to measure each estimate against (e.g. a fit on noise-free
        data).

    Returns
    -------
    list of MethodRow
        In the order of ``methods``.

    Raises
    ------
    ValueError
        If a method is unknown, ``reference`` has the wrong length, or a fit fails.
    """
    ref: FloatArray | None = None
    if reference is not None:
        ref = as_signal(reference, "reference")
        if ref.size != 2 * order:
            raise ValueError(
                f"reference must hold 2 order = {2 * order} parameters, got {ref.size}"
            )
    ua = as_signal(u, "u")
    rows = []
    for m in methods:
        f = fit_model(y, ua, order, order, nk, method=m)  # type: ignore[arg-type]
        err = None
        if ref is not None:
            err = float(np.linalg.norm(f.theta - ref) / np.linalg.norm(ref))
        rows.append(
            MethodRow(
                method=m,
                fit=f,
                fit_percent=f.fit_percent(y_val, u_val),
                prediction_fit_percent=f.fit_percent(y_val, u_val, kind="prediction"),
                residuals=f.residual_analysis(ua),
                parameter_error=err,
            )
        )
    return rows


def format_comparison(rows: Sequence[MethodRow]) -> str:
    """Markdown table: poles, loss, validation fit, parameter error, residual tests.

    Parameters
    ----------
    rows : sequence of MethodRow
        The result of :func:`compare_methods`.

    Returns
    -------
    str
        One line per method; poles sorted by decreasing modulus (``%.4f``), the
        loss in ``%.3e``, the fits in ``%.2f``, test verdicts with their p-values.
    """
    lines = [
        "| method | poles | loss | validation fit [%] | 1-step fit [%] | "
        "parameter error | whiteness (p) | independence (p) |",
        "|---|---|---:|---:|---:|---:|---|---|",
    ]
    for r in rows:
        poles = sorted(r.fit.poles(), key=lambda p: -abs(p))
        fz = ", ".join(
            f"{p.real:.4f}" if abs(p.imag) < 1e-12 else f"{p:.4f}" for p in poles
        )
        err = "-" if r.parameter_error is None else f"{r.parameter_error:.3f}"
        ra = r.residuals
        white = (
            f"{'pass' if ra.whiteness_passed else 'fail'} ({ra.portmanteau_pvalue:.2g})"
        )
        indep = (
            f"{'pass' if ra.independence_passed else 'fail'} ({ra.cross_pvalue:.2g})"
        )
        lines.append(
            f"| {r.method.upper()} | {fz} | {r.fit.loss:.3e} | {r.fit_percent:.2f} | "
            f"{r.prediction_fit_percent:.2f} | {err} | {white} | {indep} |"
        )
    return "\n".join(lines)


def method_comparison_report(
    seed: int,
    estimation: tuple[ArrayLike, ArrayLike],
    validation: tuple[ArrayLike, ArrayLike],
    env_id: str = "EHA-Physical-v1",
    order: int = 3,
) -> str:
    """Markdown report of the ARX, IV and OE fits of an env's identification data.

    Parameters
    ----------
    seed : int
        Seed of the estimation experiment; the reference experiment (the same
        design on the noise-free position, ``measurement_noise_std=0``) uses it too.
    estimation, validation : (u, y) pairs of array_like, shape (N,)
        Records of :func:`~baselines.identification.run_identification_experiment`.
    env_id : str, default "EHA-Physical-v1"
        The env the records come from.
    order : int, default 3
        Order of the side-by-side comparison.

    Returns
    -------
    str
        The comparison table, then an order table (orders 2..5) per method.
    """
    import gymnasium as gym

    import eha_gym  # noqa: F401
    from baselines.identification.arx import fit_arx
    from baselines.identification.experiments import run_identification_experiment
    from baselines.identification.order import select_order

    env0 = gym.make(env_id, change_time=None, measurement_noise_std=0.0)
    u0, y0 = run_identification_experiment(env0, seed=seed)
    ref = fit_arx(y0, u0, order, order).theta
    (u, y), (uv, yv) = estimation, validation
    rows = compare_methods(y, u, yv, uv, order, reference=ref)
    lines = [
        f"# ARX, IV and OE fits on {env_id}",
        "",
        f"Order {order}; estimation data: the 50 s experiment of seed {seed}, "
        f"validation: seed {seed + 1} (measured position, 50 um sensor noise). "
        "Parameter error: relative norm against the ARX fit of the same experiment "
        "on the noise-free position. Loss: equation error for ARX, simulation error "
        "for IV and OE [m^2]; residual tests on those errors (99 %, lags -25..25).",
        "",
        format_comparison(rows),
    ]
    for m in METHODS:
        t = select_order(y, u, (2, 3, 4, 5), y_val=yv, u_val=uv, method=m)  # type: ignore[arg-type]
        picks = {c: t.best_by(c).order for c in ("fpe", "aic", "mdl", "fit_percent")}
        lines += [
            "",
            f"## Order table, {m.upper()}",
            "",
            t.to_markdown(),
            "",
            "Orders picked: " + ", ".join(f"{c} {n}" for c, n in picks.items()) + ".",
        ]
    return "\n".join(lines) + "\n"
