"""Reliability measurements: change detection, long runs, faults, input validation.

The four parts of ``scripts/reliability.py`` (docs/RELIABILITY.md), each a function
of its sizes that returns plain data (JSON-ready), and :func:`render`, their Markdown
tables:

- :func:`detector_figures`: false alarms of the self-tuning controller's change
  detectors on a stationary noisy plant, and their delay after the paper's change;
- :func:`long_run_figures`: random actions across resets and self-tuning episodes on
  randomised changes (non-finite values, terminations);
- :func:`fault_figures`: each default fault of :mod:`eha_gym.faults` against the
  fixed, self-tuning and oracle controllers, cost over the clean episode's optimum;
- :func:`validation_table`: every bad input of a table and the error it gets;
- :func:`spike_figures`: the self-tuning presets under the spikes fault with sensor
  noise: episodes lost, false alarms per hour, delay to the real change.
"""

from __future__ import annotations

import functools
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from baselines.control.parts import Cusum, Guards, Innovation

__all__ = [
    "DETECTORS",
    "NOISE",
    "detector_figures",
    "fault_figures",
    "long_run_figures",
    "render",
    "render_spikes",
    "spike_figures",
    "validation_table",
]

#: Sensor noise of the detector measurements [m] (the benchmark's `noise` scenario).
NOISE = 5e-5
#: Change detectors of :class:`baselines.control.self_tuning.SelfTuningController`:
#: name -> its part (:mod:`baselines.control.parts`).
DETECTORS = {"innovation": Innovation(), "cusum": Cusum()}
#: Time of the paper's plant change [s].
CHANGE_TIME = 25.0


def _make(env_id: str = "EHA-v0", **kwargs: Any) -> Any:
    import gymnasium as gym

    import eha_gym  # noqa: F401

    return gym.make(env_id, **kwargs)


def _stationary(duration: float) -> dict[str, Any]:
    """``gym.make`` keywords of an EHA-v0 episode of ``duration`` s without a change."""
    steps = int(round(duration / 0.05))
    return {"change_time": None, "duration": duration, "max_episode_steps": steps}


def _first_detection(traj: Any) -> float | None:
    """Seconds from the paper's change to the first covariance reset at or after it."""
    after = [t - CHANGE_TIME for t in traj.reset_times if t >= CHANGE_TIME - 1e-9]
    return after[0] if after else None


def _false_alarms(detector: Any, seeds: int, duration: float) -> dict[str, Any]:
    from baselines import SelfTuningController, rollout

    alarms = []
    for s in range(seeds):
        env = _make(measurement_noise_std=NOISE, **_stationary(duration))
        traj = rollout(env, SelfTuningController(env=env, detector=detector), seed=s)
        alarms.append(len(traj.reset_times))
    total = seeds * duration
    return {
        "stationary_seconds": total,
        "false_alarms": int(sum(alarms)),
        "false_alarms_per_hour": sum(alarms) / (total / 3600.0),
        "false_alarms_per_50s_episode": sum(alarms) / (total / 50.0),
        "episodes_with_a_false_alarm": int(sum(a > 0 for a in alarms)),
    }


def _delays(detector: Any, seeds: int, noise: float) -> dict[str, Any]:
    from baselines import SelfTuningController, rollout

    delays, missed, early = [], 0, 0
    runs = range(seeds) if noise > 0 else range(1)  # noise-free: deterministic
    for s in runs:
        env = _make(measurement_noise_std=noise)
        traj = rollout(env, SelfTuningController(env=env, detector=detector), seed=s)
        early += sum(t < CHANGE_TIME - 1e-9 for t in traj.reset_times)
        if (delay := _first_detection(traj)) is not None:
            delays.append(delay)
        else:
            missed += 1
    return {
        "seeds": len(runs),
        "median_s": statistics.median(delays) if delays else None,
        "max_s": max(delays) if delays else None,
        "missed": missed,
        "alarms_before_change": early,
    }


def detector_figures(seeds: int, stationary_duration: float) -> dict[str, Any]:
    """False alarms and detection delays of each detector in :data:`DETECTORS`.

    Parameters
    ----------
    seeds : int
        Episodes per measurement (seeds 0..seeds-1).
    stationary_duration : float
        Length of each no-change episode of the false-alarm count [s].

    Returns
    -------
    dict
        Detector -> false-alarm counts and rates (per hour, per 50 s episode) on
        EHA-v0 without a change and with :data:`NOISE`; ``delay_noisy`` and
        ``delay_noise_free``: median and max delay [s] of the first reset after the
        paper's change, misses and alarms before it.
    """
    out: dict[str, Any] = {}
    for name, det in DETECTORS.items():
        row = _false_alarms(det, seeds, stationary_duration)
        row["delay_noisy"] = _delays(det, seeds, NOISE)
        row["delay_noise_free"] = _delays(det, seeds, 0.0)
        out[name] = row
    return out


#: Self-tuning presets of :func:`spike_figures`: row name -> (the preset, None for
#: the default, and the parts that replace the preset's).
SPIKE_PRESETS: dict[str, tuple[str | None, dict[str, Any]]] = {
    "self_tuning": (None, {}),
    "self_tuning_robust": ("robust", {}),
    "self_tuning_mm": ("mm", {}),
    "self_tuning_mm_reid": ("mm_reid", {}),
    "self_tuning_rig": ("rig", {}),
    "self_tuning_spikes": ("spikes", {}),
    "self_tuning_spikes_ungated": ("spikes", {"guards": Guards()}),
}


def _spike_preset(name: str, env: Any) -> Any:
    from baselines import SelfTuningController

    preset, parts = SPIKE_PRESETS[name]
    if preset is None:
        return SelfTuningController(env=env)
    return SelfTuningController.preset(preset, env=env, **parts)


def _spike_call(name: str) -> str:
    """The call that builds row ``name``'s controller (its parts are default ones)."""
    preset, parts = SPIKE_PRESETS[name]
    if preset is None:
        return "SelfTuningController(env=env)"
    extra = "".join(f", {k}={type(v).__name__}()" for k, v in parts.items())
    return f"SelfTuningController.preset({preset!r}, env=env{extra})"


def _spiky_env(duration: float | None) -> Any:
    from eha_gym.faults import SensorSpikes

    kw = {} if duration is None else _stationary(duration)
    return SensorSpikes(_make(measurement_noise_std=NOISE, **kw))


def spike_figures(
    seeds: int, stationary_duration: float, first_seed: int = 0
) -> list[dict[str, Any]]:
    """The self-tuning presets of :data:`SPIKE_PRESETS` under the spikes fault.

    Per preset and seed two episodes with :class:`~eha_gym.faults.SensorSpikes`
    (its defaults: 1 % of samples, +-10 mm) and white sensor noise of :data:`NOISE`:
    EHA-v0 with the paper's change at 25 s (lost or not; the delay of the first
    covariance reset at or after the change, or missed), and EHA-v0 without a
    change for ``stationary_duration`` s (lost or not; every reset is a false
    alarm). The false-alarm exposure is the stationary time only (the change
    episode's first 25 s repeat the stationary one's with the same seed). Seeds
    ``first_seed .. first_seed + seeds - 1``.
    """
    from baselines import rollout

    rows = []
    for name in SPIKE_PRESETS:
        lost_change = lost_stat = alarms = missed = 0
        delays: list[float] = []
        exposure = 0.0
        for s in range(first_seed, first_seed + seeds):
            env = _spiky_env(None)
            traj = rollout(env, _spike_preset(name, env), seed=s)
            lost_change += traj.terminated
            if (delay := _first_detection(traj)) is not None:
                delays.append(delay)
            else:
                missed += 1
            env = _spiky_env(stationary_duration)
            traj = rollout(env, _spike_preset(name, env), seed=s)
            lost_stat += traj.terminated
            alarms += len(traj.reset_times)
            exposure += traj.n_steps * traj.dt
        hours = exposure / 3600.0
        q = np.quantile(delays, [0.5, 0.9]) if delays else [math.nan] * 2
        rows.append({
            "controller": name, "seeds": f"{first_seed}-{first_seed + seeds - 1}",
            "lost (change)": lost_change, "lost (no change)": lost_stat,
            "false alarms": alarms, "exposure h": hours,
            "false alarms / h": alarms / hours if hours > 0 else math.nan,
            "delay median s": float(q[0]) if delays else None,
            "delay p90 s": float(q[1]) if delays else None,
            "delay max s": max(delays) if delays else None,
            "missed": missed,
        })  # fmt: skip
    return rows


def render_spikes(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of :func:`spike_figures`'s rows."""
    presets = "; ".join(f"`{k}`: `{_spike_call(k)}`" for k in SPIKE_PRESETS)
    return (
        f"### Spikes with {NOISE * 1e6:.0f} um sensor noise (self-tuning presets)\n"
        f"SensorSpikes() (1 % of samples, +-10 mm) on EHA-v0 with "
        f"measurement_noise_std={NOISE:g}; {presets}. Lost: terminated at the safety "
        "bound, in the episode with the paper's change at 25 s and in the no-change "
        "episode. False alarms: covariance resets in the no-change episodes "
        "(exposure: their time). Delay: first reset at or after the change.\n\n"
        + _table(rows, list(rows[0]))
        + "\n"
    )


def _random_actions(env_id: str, steps: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    env = _make(env_id)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, size=(steps, 1)).astype(np.float32)
    obs, _ = env.reset(seed=0)
    resets = terms = bad = 0
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        bad += not (np.all(np.isfinite(obs)) and math.isfinite(r))
        if term or trunc:
            resets += 1
            terms += term
            obs, _ = env.reset()
    return {
        "steps": steps,
        "resets": resets,
        "terminations": terms,
        "non_finite": bad,
        "wall_s": time.perf_counter() - t0,
    }


def long_run_figures(steps: int, episodes: int) -> dict[str, Any]:
    """Long runs: random actions, and self-tuning episodes on random changes.

    Half the ``steps`` of random actions on EHA-v0, half on EHA-Random-v0, and
    ``episodes`` self-tuning episodes on EHA-Random-v0: counts of resets,
    terminations and non-finite values, and wall times [s].
    """
    from baselines import SelfTuningController, rollout

    out: dict[str, Any] = {
        f"random_actions_{env_id}": _random_actions(env_id, steps // 2)
        for env_id in ("EHA-v0", "EHA-Random-v0")
    }
    t0 = time.perf_counter()
    env = _make("EHA-Random-v0")
    ctrl = SelfTuningController(env=env)
    terms = bad = n_steps = resets = 0
    for s in range(episodes):
        traj = rollout(env, ctrl, seed=s)
        terms += traj.terminated
        n_steps += traj.n_steps
        resets += len(traj.reset_times)
        arrays = (traj.position, traj.voltage, traj.reward, traj.theta_hat)
        bad += sum(int(not np.all(np.isfinite(x))) for x in arrays if x is not None)
    out["self_tuning_EHA-Random-v0"] = {
        "episodes": episodes,
        "steps": n_steps,
        "terminations": terms,
        "covariance_resets": resets,
        "non_finite": bad,
        "wall_s": time.perf_counter() - t0,
    }
    return out


def fault_figures(seeds: int) -> list[dict[str, Any]]:
    """Each default fault against the fixed, self-tuning and oracle controllers.

    On EHA-v0, each fault of :data:`eha_gym.faults.FAULTS` and ``"none"``:
    terminations, mean cost and cost over the clairvoyant optimum of the clean
    episode (mean and median over ``seeds`` seeds).
    """
    from baselines import rollout
    from baselines.benchmark.jobs import SCRIPTED_CONTROLLERS
    from baselines.optimal import clairvoyant_optimum
    from eha_gym.faults import FAULTS, make_faulty_env

    opt = {s: float(clairvoyant_optimum(_make(), seed=s).cost) for s in range(seeds)}
    rows = []
    for fault in ["none", *FAULTS]:
        for name in ("fixed", "self_tuning", "oracle"):
            costs, ratios, terms = [], [], 0
            for s in range(seeds):
                env = _make() if fault == "none" else make_faulty_env("EHA-v0", fault)
                traj = rollout(env, SCRIPTED_CONTROLLERS[name](env), seed=s)
                terms += traj.terminated
                costs.append(traj.cost)
                ratios.append(traj.cost / opt[s])
            rows.append({
                "fault": fault, "controller": name, "seeds": seeds,
                "terminated": terms, "stable": terms == 0,
                "cost_mean": statistics.fmean(costs),
                "cost_ratio_mean": statistics.fmean(ratios),
                "cost_ratio_median": statistics.median(ratios),
            })  # fmt: skip
    return rows


#: Keyword arguments of ``gym.make("EHA-v0", ...)`` that must be refused.
BAD_MAKE_KWARGS: tuple[tuple[str, Any], ...] = (
    ("model_set", "typo"),
    ("schedule", "sometimes"),
    ("change_time", "a"),
    ("change_time", math.nan),
    ("change_time", 60.0),
    ("reference", "sawtooth"),
    ("reference", [0.01, math.nan]),
    ("reference", 5.0),
    ("reference_kwargs", 3),
    ("reference_kwargs", {"lo": 1}),
    ("measurement_noise_std", -1.0),
    ("u_max", 0.0),
    ("u_max", "10"),
    ("u_max", 1e300),
    ("history_length", 2.5),
    ("preview_length", -1),
    ("reward_weights", {"error_weight": -1.0}),
    ("reward_weights", {"foo": 1.0}),
    ("position_limit", math.inf),
    ("position_limit", 1e200),
    ("duration", 0.0),
    ("plant", "x"),
    ("observation_dtype", "int32"),
    ("observation_dtype", "foo"),
    ("render_mode", "x"),
    ("chnage_time", 10.0),
)

#: ``reset(options=...)`` entries that must be refused.
BAD_RESET_OPTIONS: tuple[tuple[str, Any], ...] = (
    ("change_time", -1.0),
    ("schedule", 3),
    ("reference", "saw"),
    ("bogus", 1),
)


class _Clipped(Exception):
    """Marker: an out-of-range action was clipped (not an error)."""


def _step_with(action: Any) -> Callable[[], None]:
    def step() -> None:
        env = _make().unwrapped
        env.reset(seed=0)
        info = env.step(action)[4]
        if info["saturated"]:
            raise _Clipped(f"clipped to {info['valve_voltage']:g} V, saturated=True")

    return step


def _bad_actions() -> list[tuple[str, Any]]:
    nan, inf = math.nan, math.inf
    return [
        ("[nan]", np.array([nan], np.float32)),
        ("[inf]", np.array([inf], np.float32)),
        ("zeros(2)", np.zeros(2, np.float32)),
        ("['a']", np.array(["a"])),
        ("[True]", np.array([True])),
        ("[1.5] (out of range)", np.array([1.5], np.float32)),
    ]


def _make_reset(key: str, value: Any) -> None:
    _make(**{key: value}).reset(seed=0)


def _reset(key: str, value: Any) -> None:
    _make().unwrapped.reset(options={key: value})


def _attempt(what: str, fn: Callable[[], Any]) -> dict[str, str]:
    try:
        fn()
    except Exception as e:  # recorded, not handled
        msg = str(e).split(" was raised from the environment creator")[0]
        return {"input": what, "exception": type(e).__name__, "message": msg}
    return {"input": what, "exception": "(accepted)", "message": ""}


def validation_table() -> list[dict[str, str]]:
    """Each bad input and the exception type and message it gets.

    The inputs: :data:`BAD_MAKE_KWARGS`, :data:`BAD_RESET_OPTIONS` and six bad
    actions; ``"(accepted)"`` where no exception was raised.
    """
    rows = [
        _attempt(f"gym.make('EHA-v0', {k}={v!r})", functools.partial(_make_reset, k, v))
        for k, v in BAD_MAKE_KWARGS
    ]
    rows += [
        _attempt(f"reset(options={{{k!r}: {v!r}}})", functools.partial(_reset, k, v))
        for k, v in BAD_RESET_OPTIONS
    ]
    rows += [_attempt(f"step({label})", _step_with(a)) for label, a in _bad_actions()]
    return rows


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _table(rows: list[dict[str, Any]], cols: list[str]) -> str:
    head = "| " + " | ".join(cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"
    body = [
        "| " + " | ".join(_fmt(r.get(c)).replace("|", "\\|") for c in cols) + " |"
        for r in rows
    ]
    return "\n".join([head, sep, *body])


def _detector_rows(detectors: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {
            "detector": det,
            "stationary s": r["stationary_seconds"],
            "false alarms": r["false_alarms"],
            "per hour": r["false_alarms_per_hour"],
            "per 50 s episode": r["false_alarms_per_50s_episode"],
            "delay noisy median s": r["delay_noisy"]["median_s"],
            "delay noisy max s": r["delay_noisy"]["max_s"],
            "missed (noisy)": r["delay_noisy"]["missed"],
            "delay noise-free s": r["delay_noise_free"]["median_s"],
        }
        for det, r in detectors.items()
    ]


_LONG_COLUMNS = [
    "run", "steps", "episodes", "resets", "covariance_resets", "terminations",
    "non_finite", "wall_s",
]  # fmt: skip
_FAULT_COLUMNS = [
    "fault", "controller", "seeds", "terminated", "stable", "cost_mean",
    "cost_ratio_median",
]  # fmt: skip


def render(results: dict[str, Any]) -> str:
    """The Markdown tables of ``reliability.md`` from the four parts' results."""
    parts = []
    if "detectors" in results:
        det_rows = _detector_rows(results["detectors"])
        parts += [
            "### Change detection (SelfTuningController)",
            _table(det_rows, list(det_rows[0])),
            "",
        ]
    if "long_run" in results:
        long_rows = [{"run": k, **v} for k, v in results["long_run"].items()]
        parts += ["### Long runs", _table(long_rows, _LONG_COLUMNS), ""]
    if "faults" in results:
        parts += [
            "### Faults (EHA-v0, default fault instances)",
            _table(results["faults"], _FAULT_COLUMNS),
            "",
        ]
    if "spikes" in results:
        parts += [render_spikes(results["spikes"])]
    if "validation" in results:
        parts += [
            "### Input validation",
            _table(results["validation"], ["input", "exception", "message"]),
        ]
    return "\n".join(parts).rstrip("\n") + "\n"
