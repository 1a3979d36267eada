"""The fixed and the oracle pole-placement controllers, single and batched.

- :class:`FixedPolePlacementController`: the paper's conventional controller,
  designed once on H with ``T = 1 - 0.8 z^-1`` and never updated.
- :class:`OracleController`: the same design re-done from the true model in force.

The batched twins run N of them in one ``predict`` call (row ``i`` equal to what a
single controller fed row ``i`` alone returns); a single controller hands a batch of
N > 1 observations to its twin.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from baselines.control.policy import (
    _BatchedRSTPolicy,
    _RSTPolicy,
    env_model,
    single_env,
)
from baselines.design.pole_placement import design_pole_placement
from baselines.design.sylvester import BoolArray, FloatArray
from eha_gym.core.models import ARXModel, ModelSchedule, paper_schedule

__all__ = [
    "BatchedFixedPolePlacementController",
    "BatchedOracleController",
    "FixedPolePlacementController",
    "OracleController",
]

#: "Never": a sample index far in the future (changes).
_NEVER = 1 << 60


class FixedPolePlacementController(_RSTPolicy):
    """The paper's fixed pole-placement controller: designed once, never updated.

    Parameters
    ----------
    model : ARXModel, optional
        Design model (default: :func:`env_model` of `env`: the paper's H on the ARX
        envs and without an env).
    env : gymnasium.Env, optional
        Read the observation layout and ``u_max`` from it (else the defaults:
        history 4, no preview, 10 V).
    T : array_like, optional
        Desired closed-loop polynomial (default ``1 + t1 z^-1``).
    t1 : float
        The paper's single closed-loop pole parameter, default -0.8 (pole at 0.8).
    integral : bool
        Impose ``(1 - z^-1)`` in F (no offset under model error). Off: the paper has
        none.
    anti_windup : array_like, optional
        Monic stable observer polynomial ``A_aw`` of the anti-windup form. Default:
        the law run on the applied commands (``A_aw = 1``).

    Examples
    --------
    >>> ctrl = FixedPolePlacementController()
    >>> [round(float(x), 4) for x in ctrl.design.F]
    [1.0, -3.1728, 2.3199]
    """

    def __init__(self, model: ARXModel | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._kwargs = kwargs
        self.model = model if model is not None else env_model(kwargs.get("env"))
        self._set_design(
            design_pole_placement(
                self.model.A, self.model.B, self.T, integral=self.integral
            )
        )

    def _make_batched(self, n_envs: int) -> Any:
        return BatchedFixedPolePlacementController(n_envs, self.model, **self._kwargs)

    def _act_one(self, obs: list[float]) -> float:
        r, y, u = self._parse(obs)
        return self._law(r, y, u)


class OracleController(_RSTPolicy):
    """Pole placement re-designed from the true model in force (knows the schedule).

    Parameters
    ----------
    env : gymnasium.Env, optional
        At every episode start the oracle reads the episode's schedule from
        ``env.unwrapped.schedule`` (so random scenarios work).
    schedule : ModelSchedule, optional
        A fixed schedule instead of an env (default: the paper's).
    delay : int
        Samples (>= 0) after each change before the oracle uses the new model's
        design (default 0): a controller that learns of a change ``d`` samples late
        and then knows the new plant exactly.
    **kwargs
        As :class:`FixedPolePlacementController`.

    Notes
    -----
    At step k the command u(k) first acts on y(k+1), so the oracle uses the design of
    the model that produces sample k+1.
    """

    def __init__(
        self,
        env: Any = None,
        schedule: ModelSchedule | None = None,
        delay: int = 0,
        **kwargs: Any,
    ) -> None:
        if isinstance(delay, bool) or int(delay) != delay or delay < 0:
            raise ValueError(f"delay must be an integer >= 0, got {delay!r}")
        self.delay = int(delay)
        super().__init__(env=env, **kwargs)
        self._kwargs = kwargs
        self._env = single_env(env)
        self._fixed_schedule = schedule
        self._load_schedule()

    def _load_schedule(self) -> None:
        env = self._env
        if env is not None and getattr(env.unwrapped, "step_index", -1) >= 0:
            sched = self._env.unwrapped.schedule
        elif self._fixed_schedule is not None:
            sched = self._fixed_schedule
        else:
            sched = paper_schedule()
        self.schedule = sched
        self._designs = [
            design_pole_placement(m.A, m.B, self.T, integral=self.integral)
            for m in sched.models
        ]
        self._changes = list(sched.change_samples())
        self._entry = 0
        self._set_design(self._designs[0])

    def reset(self) -> None:
        """Start an episode: re-read the schedule from the env."""
        super().reset()
        self._load_schedule()

    def _make_batched(self, n_envs: int) -> Any:
        """The batched oracle, every row on the schedule this oracle holds now."""
        return BatchedOracleController(
            n_envs,
            schedules=self.schedule,
            env=self._env,
            delay=self.delay,
            **self._kwargs,
        )

    def _act_one(self, obs: list[float]) -> float:
        nxt = self._k + 1 - self.delay
        while self._entry < len(self._changes) and nxt >= self._changes[self._entry]:
            self._entry += 1
            self._set_design(self._designs[self._entry])
        r, y, u = self._parse(obs)
        return self._law(r, y, u)


class BatchedFixedPolePlacementController(_BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.fixed.FixedPolePlacementController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    model : ARXModel, optional
        Design model (default H).
    **kwargs
        As :class:`~baselines.control.fixed.FixedPolePlacementController`
        (``env`` may be a vector env).

    Examples
    --------
    >>> import numpy as np
    >>> ctrl = BatchedFixedPolePlacementController(2)
    >>> a, _ = ctrl.predict(np.zeros((2, 9)))
    >>> a.tolist()
    [[0.0], [0.0]]
    """

    def __init__(
        self, n_envs: int, model: ARXModel | None = None, **kwargs: Any
    ) -> None:
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        proto = FixedPolePlacementController(model, **kwargs)
        super().__init__(n_envs, proto)
        self.design = proto.design
        self._set_rows(slice(None), *proto.law)

    def _act(self, obs: FloatArray) -> FloatArray:
        return self._law(*self._parse(obs))


class BatchedOracleController(_BatchedRSTPolicy):
    """N copies of :class:`~baselines.control.fixed.OracleController`.

    Parameters
    ----------
    n_envs : int
        Number of envs N.
    schedules : ModelSchedule or sequence of ModelSchedule, optional
        The model schedule of every env (one for all, or one per env; default the
        paper's). Update it with :meth:`set_schedules` when an env's episode draws a
        new one (random scenarios): the native vector env does not expose its
        schedules.
    **kwargs
        As :class:`~baselines.control.fixed.OracleController` (``env``, ``delay``,
        ``T``, ``t1``, ``integral``, ``anti_windup``, ``u_max``).

    Notes
    -----
    At step k row i uses the design of the model that produces its sample
    k + 1 - delay, as the single oracle does. Designs are cached by model coefficients.
    """

    def __init__(
        self,
        n_envs: int,
        schedules: ModelSchedule | Sequence[ModelSchedule] | None = None,
        **kwargs: Any,
    ) -> None:
        if "env" in kwargs:
            kwargs["env"] = single_env(kwargs["env"])
        if schedules is None:
            first = paper_schedule()
        elif isinstance(schedules, ModelSchedule):
            first = schedules
        else:
            first = list(schedules)[0]
        proto = OracleController(schedule=first, **kwargs)
        super().__init__(n_envs, proto)
        self.delay = proto.delay
        self._cache: dict[
            bytes, tuple[tuple[float, ...], tuple[float, ...], float]
        ] = {}
        N = self.n_envs
        self._tables = np.zeros((N, 1, self._nF + self._nG + 1))
        self._changes = np.full((N, 1), _NEVER, dtype=np.int64)
        self._entry = np.zeros(N, dtype=np.int64)
        self.set_schedules(schedules if schedules is not None else paper_schedule())

    def _coefficients(self, m: ARXModel) -> tuple[float, ...]:
        key = m.A.tobytes() + b"|" + m.B.tobytes()
        hit = self._cache.get(key)
        if hit is None:
            d = design_pole_placement(m.A, m.B, self.T, integral=self.integral)
            F, G, Kf = d.control_law_coefficients()
            hit = (tuple(F), tuple(G), float(Kf))
            self._cache[key] = hit
        F, G, Kf = hit
        if len(F) != self._nF or len(G) != self._nG:
            raise ValueError(
                f"model {m} gives a design of another order (deg F = {len(F) - 1}, "
                f"deg G = {len(G) - 1}) than the first one's"
            )
        return (*F, *G, Kf)

    def set_schedules(
        self,
        schedules: ModelSchedule | Sequence[ModelSchedule],
        mask: ArrayLike | None = None,
    ) -> None:
        """Set the model schedule of the rows in ``mask`` (default: all rows).

        Parameters
        ----------
        schedules : ModelSchedule or sequence of ModelSchedule
            One schedule for all selected rows, or one per selected row (in row
            order).
        mask : array_like of bool, shape (N,), optional
            Rows to update. They restart at the schedule's first model.

        Raises
        ------
        ValueError
            If the number of schedules does not match the selected rows, or a model
            gives a design of another order.
        """
        rows = np.flatnonzero(self._mask(mask))
        if isinstance(schedules, ModelSchedule):
            per_row: list[ModelSchedule] = [schedules] * len(rows)
        else:
            per_row = list(schedules)
            if len(per_row) != len(rows):
                raise ValueError(
                    f"got {len(per_row)} schedules for {len(rows)} selected rows"
                )
        width = max(len(s.models) for s in per_row)
        if width > self._tables.shape[1]:
            N, E, C = self._tables.shape
            tables = np.zeros((N, width, C))
            tables[:, :E] = self._tables
            changes = np.full((N, width), _NEVER, dtype=np.int64)
            changes[:, :E] = self._changes
            self._tables, self._changes = tables, changes
        by_id: dict[int, tuple[FloatArray, list[int]]] = {}
        for row, sched in zip(rows.tolist(), per_row, strict=True):
            got = by_id.get(id(sched))
            if got is None:
                got = (
                    np.array([self._coefficients(m) for m in sched.models]),
                    list(sched.change_samples()),
                )
                by_id[id(sched)] = got
            table, ch = got
            self._tables[row, : len(table)] = table
            self._changes[row] = _NEVER
            self._changes[row, : len(ch)] = ch
        self._entry[rows] = 0
        self._load_entries(rows)

    def _load_entries(self, rows: Any) -> None:
        c = self._tables[rows, self._entry[rows]]
        nF, nG = self._nF, self._nG
        self._set_rows(rows, c[:, :nF].T, c[:, nF : nF + nG].T, c[:, nF + nG])

    def _reset_rows(self, rows: BoolArray) -> None:
        self._entry[rows] = 0
        self._load_entries(rows)

    def _act(self, obs: FloatArray) -> FloatArray:
        nxt = self._k + 1 - self.delay
        ar = np.arange(self.n_envs)
        width = self._changes.shape[1]
        while True:  # a loop: several changes may fall on one sample
            e = np.minimum(self._entry, width - 1)
            adv = (self._entry < width) & (nxt >= self._changes[ar, e])
            if not adv.any():
                break
            idx = np.flatnonzero(adv)
            self._entry[idx] += 1
            self._load_entries(idx)
        return self._law(*self._parse(obs))
