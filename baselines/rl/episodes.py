"""The episodes of model selection (validation) and of the held-out test, per env.

An episode is a reset seed and, optionally, the reference of that episode
(``env.reset(seed=..., options={"reference": ..., "reference_kwargs": ...})``).
Two kinds of training env need two rules:

- **Drawn schedule** (``EHA-Random-v0``: every seed draws its own plant change):
  validation episode ``i`` is seed ``VALIDATION_SEEDS[i]`` (50000+), the test set
  is seeds ``0..49`` (:data:`RANDOM_TEST_SEEDS`); the two seed ranges are
  disjoint, so no validation episode is a test episode.
- **Fixed schedule** (``EHA-v0`` and every other env: every seed gives the same
  plant, and without noise the very same episode): the seed alone would give the
  test episode again, so the *reference* changes. Validation episode ``i`` (seed
  ``VALIDATION_SEEDS[i]``) is, for even ``i``, a square wave of a period drawn from
  :data:`VALIDATION_PERIODS` (every half second from 3 s to 8 s except the test
  periods 4, 5 and 7 s) starting high or low (drawn), for odd ``i`` random steps
  drawn by the env from that seed; the draws use ``numpy.random.default_rng(seed)``.
  The test set is the paper episode (seed 0, the env's own 5 s square wave: the
  training episode), square waves of 4 s and 7 s (seed 0) and random steps on
  seeds ``0..9`` (:data:`STEP_TEST_SEEDS`): 13 episodes.

Every reference keeps the env's level range (``reference_kwargs`` ``low``/``high``:
10-50 mm on EHA-v0, 55-95 mm on the physical envs), so the episodes differ in
timing, not in the stroke they use. Training itself always runs the env's own
episodes (seeds ``TRAIN_SEED_OFFSET + ...``).

No torch is imported.

Examples
--------
>>> episodes = validation_episodes("EHA-v0", 2)
>>> [e.as_dict() for e in episodes]  # doctest: +NORMALIZE_WHITESPACE
[{'seed': 50000, 'reference': 'square',
  'reference_kwargs': {'low': 0.01, 'high': 0.05, 'period': 3.5, 'start_high': False}},
 {'seed': 50001, 'reference': 'random_steps',
  'reference_kwargs': {'low': 0.01, 'high': 0.05, 'min_hold': 1.0, 'max_hold': 4.0}}]
>>> len(held_out_episodes("EHA-v0")), len(held_out_episodes("EHA-Random-v0"))
(13, 50)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.rl.hyperparameters import VALIDATION_SEEDS

__all__ = [
    "Episode",
    "RANDOM_TEST_SEEDS",
    "STEP_TEST_SEEDS",
    "TEST_PERIODS",
    "VALIDATION_PERIODS",
    "drawn_schedule",
    "held_out_episodes",
    "protocol_status",
    "validation_episodes",
]

#: Square-wave periods [s] of the held-out test episodes (the paper's is 5 s).
TEST_PERIODS = (4.0, 7.0)
#: Square-wave periods [s] of the validation episodes: 3-8 s by half seconds, without
#: the test periods (and the paper's 5 s).
VALIDATION_PERIODS = (3.0, 3.5, 4.5, 5.5, 6.0, 6.5, 7.5, 8.0)
#: Seeds of the random-steps test episodes of a fixed-schedule env.
STEP_TEST_SEEDS = tuple(range(10))
#: Test seeds of a drawn-schedule env (EHA-Random-v0): 50 episodes.
RANDOM_TEST_SEEDS = tuple(range(50))
#: Hold times [s] of the random steps (RandomSteps' defaults).
_HOLD = {"min_hold": 1.0, "max_hold": 4.0}


@dataclass(frozen=True)
class Episode:
    """One episode: a reset seed and, optionally, its reference."""

    seed: int
    reference: str | None = None
    reference_kwargs: tuple[tuple[str, Any], ...] = ()
    """The reference's parameters as ``(name, value)`` pairs (hashable)."""

    @property
    def options(self) -> dict[str, Any] | None:
        """The ``env.reset`` options (None: the env's own reference)."""
        if self.reference is None:
            return None
        return {
            "reference": self.reference,
            "reference_kwargs": dict(self.reference_kwargs),
        }

    def as_dict(self) -> dict[str, Any]:
        """JSON form (what metadata.json and sweep.jsonl record)."""
        out: dict[str, Any] = {"seed": self.seed}
        if self.reference is not None:
            out |= {
                "reference": self.reference,
                "reference_kwargs": dict(self.reference_kwargs),
            }
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Episode:
        """The inverse of :meth:`as_dict`."""
        return cls(int(d["seed"]), d.get("reference"),
                   tuple((d.get("reference_kwargs") or {}).items()))  # fmt: skip


def _merged_kwargs(env_id: str, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    import gymnasium as gym

    import eha_gym  # noqa: F401  (registers the ids)

    try:
        spec = gym.spec(env_id)
    except gym.error.Error as e:
        raise ValueError(
            f"unknown env id {env_id!r}; expected one of {eha_gym.ENV_IDS}"
        ) from e
    return dict(spec.kwargs or {}) | dict(env_kwargs or {})


def drawn_schedule(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> bool:
    """Whether each seed of the env draws its own plant (``schedule="random"``)."""
    return _merged_kwargs(env_id, env_kwargs).get("schedule") == "random"


def _levels(env_id: str, env_kwargs: Mapping[str, Any] | None) -> dict[str, float]:
    """The env's reference levels ``{"low", "high"}`` [m] (SquareWave's defaults)."""
    rk = _merged_kwargs(env_id, env_kwargs).get("reference_kwargs") or {}
    return {"low": float(rk.get("low", 0.01)), "high": float(rk.get("high", 0.05))}


def validation_episodes(
    env_id: str, n: int, env_kwargs: Mapping[str, Any] | None = None
) -> list[Episode]:
    """The first ``n`` validation episodes of model selection (module docstring).

    Raises
    ------
    ValueError
        If ``n`` is not in ``[1, len(VALIDATION_SEEDS)]`` or the env id is unknown.
    """
    if not 1 <= n <= len(VALIDATION_SEEDS):
        raise ValueError(
            f"the number of validation episodes must lie in [1, "
            f"{len(VALIDATION_SEEDS)}], got {n}"
        )
    seeds = VALIDATION_SEEDS[:n]
    if drawn_schedule(env_id, env_kwargs):
        return [Episode(s) for s in seeds]
    levels = _levels(env_id, env_kwargs)
    out = []
    for i, s in enumerate(seeds):
        rng = np.random.default_rng(s)
        if i % 2 == 0:
            period = float(VALIDATION_PERIODS[rng.integers(len(VALIDATION_PERIODS))])
            start_high = bool(rng.integers(2))
            kw = levels | {"period": period, "start_high": start_high}
            out.append(Episode(s, "square", tuple(kw.items())))
        else:
            out.append(Episode(s, "random_steps", tuple((levels | _HOLD).items())))
    return out


def held_out_episodes(
    env_id: str, env_kwargs: Mapping[str, Any] | None = None
) -> list[Episode]:
    """The held-out test episodes of a training env (module docstring).

    The first one is always seed 0 with the env's own reference: the paper
    episode on EHA-v0 (the benchmark's episode 0).
    """
    if drawn_schedule(env_id, env_kwargs):
        return [Episode(s) for s in RANDOM_TEST_SEEDS]
    levels = _levels(env_id, env_kwargs)
    squares = [
        Episode(0, "square", tuple((levels | {"period": p}).items()))
        for p in TEST_PERIODS
    ]
    steps = [
        Episode(s, "random_steps", tuple((levels | _HOLD).items()))
        for s in STEP_TEST_SEEDS
    ]
    return [Episode(0), *squares, *steps]


def protocol_status(metadata: Mapping[str, Any]) -> str:
    """Whether a training run follows the protocol, from its ``metadata.json``.

    ``"yes"``: selected on validation episodes (recorded) and its final checkpoint
    tested; ``"validated on its test episode"``: its validation cost equals its test
    cost (one deterministic episode served for both); otherwise ``"final checkpoint
    not tested"``.

    Examples
    --------
    >>> protocol_status({"best_eval_cost_mean": 3.0, "test_costs": [3.0]})
    'validated on its test episode'
    """
    if metadata.get("validation_episodes") and metadata.get("final_test_costs"):
        return "yes"
    test = metadata.get("test_costs") or [np.nan]
    if metadata.get("best_eval_cost_mean") == float(np.mean(test)):
        return "validated on its test episode"
    return "final checkpoint not tested"
