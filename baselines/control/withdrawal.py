"""Withdrawn alarms in the self-tuning loops: back to the loop of before the alarm.

A loop whose detector withdraws a tentative alarm as a sensor outlier's
(:meth:`~baselines.estimation.change_detection.InnovationDetector.confirm`) takes
back what the alarm did: the estimate and covariance, the multiple-models
supervisor, the design in use and the error clip come back to their values of
before it (the samples since are not re-processed). :class:`_Withdrawal` does it for
:class:`~baselines.control.self_tuning.SelfTuningController`,
:class:`_BatchedWithdrawal` for its batched twin, per row, with the same operations.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from baselines.design.sylvester import BoolArray, FloatArray
from baselines.estimation.change_detection import GROSS_OUTLIER
from baselines.estimation.rls6 import rls_step6


class _Withdrawal:
    """The single loop's state at a tentative alarm, and its restore."""

    rls: Any
    detector: Any
    supervisor: Any
    _screen: Any
    _tentative: dict[str, Any] | None
    _k: int

    def _loop_state(self, rls_state: tuple[list[float], list[float]]) -> dict[str, Any]:
        """What a withdrawn alarm restores: the loop before it (RLS: ``rls_state``)."""
        return {
            "rls": rls_state,
            "supervisor": copy.deepcopy(self.supervisor),
            "design": (self._design, self._design_builder, self._coeffs, self._A_aw,
                       list(self._design_theta), self._last_theta, self._last_failure),
            "clip": (self.rls.error_clip, self._loose_left),
            "event": self.detector.events[-1],
        }  # fmt: skip

    def _confirm(self, phi: list[float], y: float) -> None:
        """Sample k against the tentative alarm's model; the loop back if withdrawn."""
        t = self._tentative
        assert t is not None
        Pu, th = t["rls"]
        eps, xi, *_ = rls_step6(Pu, th, phi, y, 1.0, math.inf)
        assert self._screen is not None
        verdict = self._screen.confirm(self._k, eps / math.sqrt(1.0 + xi))
        if verdict == "pending":
            return
        self._tentative = None
        self.saw_outlier = (
            verdict == "outliers" and self._screen.outlier_size >= GROSS_OUTLIER
        )
        if verdict == "outliers":
            self.rls.restore(t["rls"])
            self.supervisor = t["supervisor"]
            (self._design, self._design_builder, self._coeffs, self._A_aw,
             self._design_theta, self._last_theta,
             self._last_failure) = t["design"]  # fmt: skip
            self.rls.error_clip, self._loose_left = t["clip"]
            self.withdrawn = t["event"]


class _BatchedWithdrawal:
    """:class:`_Withdrawal` for N rows: the state of each row at its tentative alarm."""

    rls: Any
    detector: Any
    supervisor: Any
    n_envs: int
    _k: Any
    _F: Any
    _G: Any
    _Kf: Any
    _design_theta: Any
    _last_theta: Any
    _failed: Any
    _fail_reason: dict[int, str]
    _loose_left: Any
    _saved: dict[str, Any]
    saw_outlier: Any
    withdrawn: dict[int, Any]

    def _loop_arrays(self) -> dict[str, Any]:
        """The per-row state a withdrawn alarm restores (rows: the last axis)."""
        out = {"F": self._F, "G": self._G, "Kf": self._Kf,
               "last_theta": self._last_theta.T, "failed": self._failed,
               "loose": self._loose_left}  # fmt: skip
        if isinstance(self.rls.error_clip, np.ndarray):
            out["clip"] = self.rls.error_clip
        sup = self.supervisor
        if sup is not None:
            out.update(design_theta=self._design_theta, active=sup.active,
                       theta=sup.theta, n=sup.n, sums=sup.sums)  # fmt: skip
        return out

    def _save_rows(self, rows: BoolArray, before: Any) -> None:
        """Keep the loop of before this sample's tentative alarms in ``rows``."""
        st = self._saved
        if not st:
            st.update({k: v.copy() for k, v in self._loop_arrays().items()})
            st["Pc"], st["tc"] = (c.copy() for c in before)
            st["switches"] = [[] for _ in range(self.n_envs)]
            st["reason"] = {}
        for k, v in self._loop_arrays().items():
            st[k][..., rows] = v[..., rows]
        st["Pc"][:, rows] = before[0][:, rows]
        st["tc"][:, rows] = before[1][:, rows]
        for i in np.flatnonzero(rows).tolist():
            if self.supervisor is not None:
                st["switches"][i] = list(self.supervisor.switches[i])
            st["reason"][i] = self._fail_reason.get(i)

    def _confirm(self, phi: FloatArray, y0: FloatArray, rows: BoolArray) -> None:
        """The single's ``_confirm`` on the tentative rows in ``rows``."""
        st = self._saved
        idx = np.flatnonzero(rows & self.detector.pending)
        eps, xi, *_ = rls_step6(
            list(st["Pc"][:, idx]), list(st["tc"][:, idx]), list(phi[:, idx]),
            y0[idx], 1.0, math.inf,
        )  # fmt: skip
        e_old = np.zeros(self.n_envs)
        e_old[idx] = eps / np.sqrt(1.0 + xi)
        events = list(self.detector.events)
        verdict = self.detector.confirm(self._k, e_old, rows)
        size = self.detector.outlier_size[idx]
        self.saw_outlier[idx] = (verdict[idx] == 2) & (size >= GROSS_OUTLIER)
        back = verdict == 2
        if not back.any():
            return
        self.rls.restore((st["Pc"], st["tc"]), back)
        for k, v in self._loop_arrays().items():
            v[..., back] = st[k][..., back]
        gone = [e for e in events if e not in self.detector.events]
        for i in np.flatnonzero(back).tolist():
            if self.supervisor is not None:
                self.supervisor.switches[i] = list(st["switches"][i])
            reason = st["reason"].get(i)
            if reason is None:
                self._fail_reason.pop(i, None)
            else:
                self._fail_reason[i] = reason
            self.withdrawn[i] = next(e for e in gone if e[0] == i)
