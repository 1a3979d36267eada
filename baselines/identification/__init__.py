"""Offline identification: ARX, IV and OE fits, order selection, residual analysis.

Everything here is pure numpy/scipy (matplotlib only inside
:func:`plot_residual_analysis`, imported lazily). Polynomials follow the project
convention: 1-D float arrays of coefficients in ascending powers of ``z^-1``, ``A``
monic, ``B`` carrying its delay, so that the model is

.. math:: A(z^{-1}) y(k) = B(z^{-1}) u(k) + e(k)

with ``theta = [a_1..a_na, b_1..b_nb]`` and
``phi(k) = [-y(k-1)..-y(k-na), u(k-nk)..u(k-nk-nb+1)]`` (MATLAB's ordering).

The criteria (loss, FPE, AIC, AICc, BIC, MDL, fit) are defined exactly as MATLAB's
System Identification Toolbox defines them (see the function docstrings).

References
----------
.. [1] L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice
   Hall, 1999, chs. 7, 13, 16.
.. [2] T. Soderstrom and P. Stoica, *System Identification*, Prentice Hall, 1989,
   chs. 4, 5, 11.
.. [3] R. Ghazali et al., "Self-tuning control of an electro-hydraulic actuator
   system", IJSSIS 4(2), 2011 (Table 1: model order analysis; Figure 5: the 50 s
   identification experiment).

The package is split by concern: :mod:`~baselines.identification.criteria`,
:mod:`~baselines.identification.arx` (the least-squares fit and the result of
every fit), :mod:`~baselines.identification.instrumental` (IV),
:mod:`~baselines.identification.output_error` (OE and :func:`fit_model`),
:mod:`~baselines.identification.order` (order tables),
:mod:`~baselines.identification.residuals`, :mod:`~baselines.identification.inputs`
(the excitation signal), :mod:`~baselines.identification.experiments` (experiments on an
env) and :mod:`~baselines.identification.plots`. Everything public is re-exported here.
"""

from __future__ import annotations

from baselines.identification.arx import ARXFit, fit_arx
from baselines.identification.criteria import (
    aic,
    aic_raw,
    aicc,
    bic,
    fit_percent,
    fpe,
    mdl,
)
from baselines.identification.experiments import (
    identify_offline_model,
    run_identification_experiment,
)
from baselines.identification.inputs import prbs
from baselines.identification.instrumental import fit_iv
from baselines.identification.order import (
    OrderRow,
    OrderTable,
    format_table,
    select_order,
)
from baselines.identification.output_error import METHODS, fit_model, fit_oe
from baselines.identification.plots import plot_residual_analysis
from baselines.identification.residuals import ResidualAnalysis, residual_analysis

__all__ = [
    "METHODS",
    "ARXFit",
    "OrderRow",
    "OrderTable",
    "ResidualAnalysis",
    "aic",
    "aic_raw",
    "aicc",
    "bic",
    "fit_arx",
    "fit_iv",
    "fit_model",
    "fit_oe",
    "fit_percent",
    "format_table",
    "fpe",
    "identify_offline_model",
    "mdl",
    "plot_residual_analysis",
    "prbs",
    "residual_analysis",
    "run_identification_experiment",
    "select_order",
]
