"""Offline identification: ARX and IV fits, the experiment on an env.

Everything here is pure numpy/scipy. Polynomials follow the project
convention: 1-D float arrays of coefficients in ascending powers of ``z^-1``, ``A``
monic, ``B`` carrying its delay, so that the model is

.. math:: A(z^{-1}) y(k) = B(z^{-1}) u(k) + e(k)

with ``theta = [a_1..a_na, b_1..b_nb]`` and
``phi(k) = [-y(k-1)..-y(k-na), u(k-nk)..u(k-nk-nb+1)]`` (MATLAB's ordering).

The loss, FPE and fit are defined exactly as MATLAB's System Identification Toolbox
defines them.

References
----------
.. [1] L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice
   Hall, 1999, chs. 7, 13, 16.
.. [2] T. Soderstrom and P. Stoica, *System Identification*, Prentice Hall, 1989,
   chs. 4, 5, 11.
.. [3] R. Ghazali et al., "Self-tuning control of an electro-hydraulic actuator
   system", IJSSIS 4(2), 2011 (Table 1: model order analysis, see
   :mod:`~baselines.identification.rig_tables`; Figure 5: the 50 s identification
   experiment).

Everything public is re-exported here.
"""

from __future__ import annotations

from baselines.identification.arx import ARXFit, fit_arx
from baselines.identification.criteria import fit_percent, fpe
from baselines.identification.experiments import (
    identify_offline_model,
    run_identification_experiment,
)
from baselines.identification.instrumental import METHODS, fit_iv, fit_model

__all__ = [
    "METHODS",
    "ARXFit",
    "fit_arx",
    "fit_iv",
    "fit_model",
    "fit_percent",
    "fpe",
    "identify_offline_model",
    "run_identification_experiment",
]
