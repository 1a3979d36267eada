"""Training as a library function: :func:`train` a config, get a checkpoint.

:func:`train` builds the training VecEnv and the model from a :class:`TrainConfig`,
evaluates the policy every ``eval_freq`` env steps on validation episodes that are
no test episode (:func:`baselines.rl.episodes.validation_episodes`: other references
on a fixed-schedule env such as EHA-v0, seeds 50000+ on EHA-Random-v0), through
:class:`SeedEvalCallback` (the raw env through :class:`~baselines.rl.agent.Agent` and
:func:`baselines.evaluation.rollout`, the very path of the benchmark), keeps the best
model and its observation statistics (the selected checkpoint), saves the model of
the last step beside it in ``final/`` (the final checkpoint, the same files), and
writes the run metadata (schema in ``models/README.md``; ``validation_episodes``
lists the episodes exactly). ``scripts/train.py`` and :mod:`baselines.rl.sweeps`
call it.

Examples
--------
>>> from baselines.rl.training import TrainConfig
>>> TrainConfig(algo="ppo", timesteps=300_000).resolved_eval_freq()
20000
>>> [e.seed for e in TrainConfig(eval_episodes=2).validation_episodes()]
[50000, 50001]
"""

from __future__ import annotations

import datetime as _dt
import json
import shlex
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from baselines.cli import atomic_write_json, git_commit
from baselines.evaluation import rollout
from baselines.rl.agent import Agent
from baselines.rl.checkpoints import METADATA_NAME, save_agent
from baselines.rl.episodes import Episode, validation_episodes
from baselines.rl.factories import (
    algo_class,
    build_algo_kwargs,
    check_env_id,
    make_env,
    make_model,
)
from baselines.rl.hyperparameters import (
    DEFAULT_GAMMA,
    TRAIN_SEED_OFFSET,
    VALIDATION_SEEDS,
    check_algo,
    default_hyperparameters,
    default_timesteps,
    merge_hyperparameters,
)

#: Sub-folder of a run's checkpoint folder holding the model of the last step.
FINAL_DIR = "final"
#: Sub-folder of a run's checkpoint folder holding the state of its last evaluation,
#: from which ``train(..., resume=True)`` continues an interrupted run.
RESUME_DIR = "resume"
#: The env's action space, for checking hyperparameters without an env.
_ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, (1,))

__all__ = [
    "FINAL_DIR",
    "RESUME_DIR",
    "SeedEvalCallback",
    "TrainConfig",
    "TrainResult",
    "make_eval_env",
    "train",
    "train_command",
]


@dataclass
class TrainConfig:
    """One training run.

    Parameters
    ----------
    algo : str
        One of :data:`~baselines.rl.hyperparameters.ALGOS`.
    env_id : str
        Registered env id (``"EHA-v0"``, ``"EHA-Random-v0"``).
    out : str or Path
        Checkpoint directory (created; its files are overwritten).
    timesteps : int, optional
        Budget in env steps (default :func:`default_timesteps`: the matched budget).
    seed : int
        Run seed: torch/numpy/action space; training env ``i`` gets
        ``TRAIN_SEED_OFFSET + 1000 seed + i``.
    env_kwargs : dict
        Keyword arguments of ``gym.make`` (training and evaluation envs).
    hyperparameters : dict
        Overrides of :func:`default_hyperparameters` (merged by
        :func:`merge_hyperparameters`).
    n_envs : int, optional
        Number of training envs (overrides the hyperparameters' ``n_envs``).
    eval_freq : int, optional
        Evaluate every this many env steps (default ``timesteps / 15``, >= 1000).
    eval_episodes : int
        Validation episodes: the first ``eval_episodes`` of
        :func:`~baselines.rl.episodes.validation_episodes` (seeds
        ``VALIDATION_SEEDS[:eval_episodes]``, with other references on a
        fixed-schedule env).
    tensorboard_log : str, optional
        TensorBoard log directory (needs the ``tensorboard`` package).
    progress_bar : bool
        SB3's progress bar (needs tqdm and rich).
    torch_threads : int
        Torch CPU threads (1 is fastest for these tiny networks).
    verbose : int
        SB3 verbosity.
    """

    algo: str = "ppo"
    env_id: str = "EHA-v0"
    out: str | Path = "runs/run"
    timesteps: int | None = None
    seed: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    eval_freq: int | None = None
    eval_episodes: int = 5
    tensorboard_log: str | None = None
    progress_bar: bool = False
    torch_threads: int = 1
    verbose: int = 0

    def resolved_timesteps(self) -> int:
        """The budget: ``timesteps`` or the algorithm's default."""
        return self.timesteps or default_timesteps(self.algo)

    def resolved_eval_freq(self) -> int:
        """The evaluation period: ``eval_freq`` or ``timesteps / 15`` (>= 1000)."""
        return self.eval_freq or max(1000, self.resolved_timesteps() // 15)

    def resolved_hyperparameters(self) -> dict[str, Any]:
        """The complete hyperparameters: defaults, overrides, then ``n_envs``."""
        hp = merge_hyperparameters(
            default_hyperparameters(self.algo), self.hyperparameters
        )
        if self.n_envs is not None:
            hp["n_envs"] = self.n_envs
        return hp

    def validation_episodes(self) -> list[Episode]:
        """The episodes of the periodic evaluation (model selection)."""
        return validation_episodes(self.env_id, self.eval_episodes, self.env_kwargs)

    def check(self) -> None:
        """Check every value before any work.

        Raises
        ------
        ValueError
            Naming the bad value and what is allowed.
        """
        check_algo(self.algo)
        check_env_id(self.env_id)
        for name in ("timesteps", "eval_freq", "n_envs"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be positive, got {value}")
        if not 1 <= self.eval_episodes <= len(VALIDATION_SEEDS):
            raise ValueError(
                f"eval_episodes must lie in [1, {len(VALIDATION_SEEDS)}], got "
                f"{self.eval_episodes}"
            )
        # Unknown names or activations (the action space only shapes TD3's noise).
        build_algo_kwargs(self.algo, self.resolved_hyperparameters(), _ACTION_SPACE)
        if self.progress_bar:
            _require("tqdm", "rich", what="the progress bar", hint="--no-progress")
        if self.tensorboard_log is not None:
            _require(
                "tensorboard",
                what="TensorBoard logging",
                hint="pip install 'eha-gym[rl]' or pip install tensorboard",
            )


def _require(*modules: str, what: str, hint: str) -> None:
    """Raise ValueError naming the modules of ``modules`` that do not import."""
    import importlib

    missing = []
    for m in modules:
        try:
            importlib.import_module(m)
        except ImportError:
            missing.append(m)
    if missing:
        raise ValueError(f"{what} needs {', '.join(missing)} ({hint})")


def make_eval_env(config: TrainConfig) -> gym.Env:
    """The raw (unwrapped by training transforms) env of the periodic evaluation.

    Raises
    ------
    ValueError
        If ``gym.make`` rejects the id or the keyword arguments.
    """
    try:
        return gym.make(config.env_id, **config.env_kwargs)
    except (TypeError, ValueError, gym.error.Error) as e:
        raise ValueError(
            f"cannot make environment {config.env_id!r} with {config.env_kwargs}: {e}"
        ) from e


def train_command(config: TrainConfig) -> str:
    """The ``scripts/train.py`` command line that trains ``config``."""
    args = ["--algo", config.algo, "--env", config.env_id]
    args += [
        "--timesteps",
        str(config.resolved_timesteps()),
        "--seed",
        str(config.seed),
    ]
    args += ["--out", str(config.out)]
    args += [] if config.progress_bar else ["--no-progress"]  # the default: a bar
    optional = {
        "--n-envs": config.n_envs,
        "--eval-freq": config.eval_freq,
        "--tensorboard": config.tensorboard_log,
        "--hparams": json.dumps(config.hyperparameters)
        if config.hyperparameters
        else None,
        "--env-kwargs": json.dumps(config.env_kwargs) if config.env_kwargs else None,
    }
    args += [x for k, v in optional.items() if v is not None for x in (k, str(v))]
    if config.eval_episodes != 5:
        args += ["--eval-episodes", str(config.eval_episodes)]
    return "python scripts/train.py " + shlex.join(args)


class SeedEvalCallback(BaseCallback):
    """Every ``eval_freq`` env steps: cost on the validation episodes; keep the best.

    The evaluation runs the raw env through :class:`~baselines.rl.agent.Agent` and
    :func:`baselines.evaluation.rollout`, with the training env's current
    observation statistics (copied, not updated by it). A new best is saved by
    ``on_best(model, statistics)``; every evaluation also goes to ``log`` and to
    SB3's logger (``eval/mean_cost``, ``eval/std_cost``: TensorBoard shows them).

    Parameters
    ----------
    eval_env : gymnasium.Env
        The raw evaluation env.
    episodes : list of Episode
        Validation episodes (:meth:`TrainConfig.validation_episodes`).
    eval_freq : int
        Evaluation period [env steps].
    on_best : callable
        Called with the model and its VecNormalize (or None) on every new best.
    log : callable, optional
        Receives one line per evaluation.
    on_evaluation : callable, optional
        Called with the model after every evaluation (after ``on_best``).
    """

    def __init__(
        self,
        eval_env: gym.Env,
        episodes: list[Episode],
        eval_freq: int,
        on_best: Callable[[BaseAlgorithm, Any], None],
        log: Callable[[str], None] | None = None,
        on_evaluation: Callable[[BaseAlgorithm], None] | None = None,
    ) -> None:
        super().__init__()
        self.episodes = list(episodes)
        self.seeds = [e.seed for e in self.episodes]
        self.eval_env, self.eval_freq = eval_env, eval_freq
        self.on_best, self.log, self.on_evaluation = on_best, log, on_evaluation
        self.history: list[dict[str, Any]] = []
        self.best: dict[str, Any] = {}
        self.last = 0

    def costs(self) -> list[float]:
        """The current policy's cost on each validation episode (nothing saved)."""
        agent = Agent(self.model, self.model.get_vec_normalize_env())
        return [
            float(rollout(self.eval_env, agent, seed=e.seed, options=e.options).cost)
            for e in self.episodes
        ]

    def evaluate(self) -> None:
        """Score the current policy; save it if it is the best so far."""
        vecnorm = self.model.get_vec_normalize_env()
        costs = self.costs()
        mean, std = float(np.mean(costs)), float(np.std(costs))
        n = int(self.num_timesteps)
        self.history.append({"timesteps": n, "mean_cost": mean, "std_cost": std})
        self.logger.record("eval/mean_cost", mean)
        self.logger.record("eval/std_cost", std)
        improved = not self.best or mean < self.best["mean_cost"]
        if improved:
            self.best = {"timesteps": n, "mean_cost": mean, "std_cost": std}
            self.on_best(self.model, vecnorm)
        self.last = n
        if self.on_evaluation is not None:
            self.on_evaluation(self.model)
        if self.log is not None:
            mark = " (best)" if improved else ""
            self.log(f"[{n:>8d} steps] eval cost {mean:10.2f} +- {std:8.2f}{mark}")

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last >= self.eval_freq:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps != self.last or not self.history:
            self.evaluate()


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes
    ----------
    directory : Path
        The checkpoint directory.
    metadata : dict
        The final ``metadata.json`` content.
    """

    directory: Path
    metadata: dict[str, Any]

    @property
    def best_cost(self) -> float:
        """Mean validation cost of the kept model."""
        return float(self.metadata["best_eval_cost_mean"])


def _metadata(
    config: TrainConfig,
    hp: dict[str, Any],
    callback: SeedEvalCallback,
    model: BaseAlgorithm,
    extra: dict[str, Any],
    final_costs: list[float] | None = None,
) -> dict[str, Any]:
    best = callback.best
    train_seed = TRAIN_SEED_OFFSET + 1000 * config.seed
    return {
        "algo": config.algo,
        "env_id": config.env_id,
        "env_kwargs": config.env_kwargs,
        "seed": config.seed,
        "train_env_seed": train_seed,
        "n_envs": int(hp.get("n_envs", 1)),
        "timesteps": config.resolved_timesteps(),
        "trained_timesteps": int(model.num_timesteps),
        "best_timesteps": best.get("timesteps"),
        "best_eval_cost_mean": best.get("mean_cost"),
        "best_eval_cost_std": best.get("std_cost"),
        "eval_seeds": callback.seeds,
        "validation_episodes": [e.as_dict() for e in callback.episodes],
        "eval_freq": callback.eval_freq,
        "evaluations": callback.history,
        "final_timesteps": int(model.num_timesteps),
        "final_eval_costs": final_costs,
        "final_eval_cost_mean": float(np.mean(final_costs)) if final_costs else None,
        "hyperparameters": hp,
        "reward": config.env_kwargs.get("reward", "scaled"),
    } | extra


def _git() -> dict[str, Any]:
    """``{"commit": sha, "dirty": bool}`` of the repository (None outside git)."""
    commit = git_commit()
    if commit is None:
        return {"commit": None, "dirty": None}
    return {"commit": commit.removesuffix("-dirty"), "dirty": commit.endswith("-dirty")}


def _fingerprint(config: TrainConfig, hp: dict[str, Any]) -> dict[str, Any]:
    """What a resumed run must share with the interrupted one (JSON values)."""
    return json.loads(json.dumps({
        "algo": config.algo, "env_id": config.env_id, "env_kwargs": config.env_kwargs,
        "timesteps": config.resolved_timesteps(), "seed": config.seed,
        "hyperparameters": hp, "eval_freq": config.resolved_eval_freq(),
        "validation_episodes": [e.as_dict() for e in config.validation_episodes()],
    }, default=str))  # fmt: skip


def _save_state(model: BaseAlgorithm, out: Path, state: dict[str, Any]) -> None:
    """Write ``OUT/resume/``: the model, its replay buffer, statistics and ``state``."""
    tmp = out / (RESUME_DIR + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    if isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        vecnorm.save(str(tmp / "vecnormalize.pkl"))
    atomic_write_json(tmp / "state.json", state, indent=1)
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)
    tmp.rename(out / RESUME_DIR)


def _saved_state(out: Path, fingerprint: dict[str, Any]) -> dict[str, Any] | None:
    """The state of ``OUT/resume/`` if it continues this run, else None.

    The state must have the same fingerprint, and its best evaluation must be the
    one of the saved best model (an interruption between the two writes loses it).
    """
    try:
        state = json.loads((out / RESUME_DIR / "state.json").read_text())
        saved = json.loads((out / METADATA_NAME).read_text())
    except (OSError, ValueError):
        return None
    if state.get("fingerprint") != fingerprint:
        return None
    if saved.get("best_timesteps") != state["best"].get("timesteps"):
        return None
    return state


def _continue(config: TrainConfig, env: VecEnv, state: dict[str, Any]) -> BaseAlgorithm:
    """The model of ``OUT/resume/`` on ``env``, its statistics and replay buffer.

    The random generators are seeded with ``seed + steps done`` (the continued run
    is reproducible, but not the uninterrupted one).
    """
    folder = Path(config.out) / RESUME_DIR
    if isinstance(env, VecNormalize):
        env = VecNormalize.load(str(folder / "vecnormalize.pkl"), env.venv)
    model = algo_class(config.algo).load(
        folder / "model.zip",
        env=env,
        device="cpu",
        tensorboard_log=config.tensorboard_log,
        verbose=config.verbose,
    )
    if isinstance(model, OffPolicyAlgorithm):
        model.load_replay_buffer(folder / "replay_buffer.pkl")
    model.set_random_seed(config.seed + int(state["num_timesteps"]))
    return model


def train(
    config: TrainConfig,
    *,
    command: str | None = None,
    log: Callable[[str], None] | None = None,
    resume: bool = False,
) -> TrainResult:
    """Train ``config``; write the selected and the final checkpoint and the metadata.

    ``OUT/`` holds the selected checkpoint (``best_model.zip``,
    ``obs_statistics.npz``, ``vecnormalize.pkl``: the model of the lowest mean
    validation cost) and ``metadata.json``; ``OUT/final/`` the model of the last
    step in the same files (:func:`~baselines.rl.checkpoints.load_agent` reads
    both folders; its ``metadata.json`` says ``"checkpoint": "final"``). While it
    trains, ``OUT/resume/`` holds the state of the last evaluation (the model with
    its optimiser, replay buffer and statistics); it is removed at the end.

    Parameters
    ----------
    config : TrainConfig
        The run (checked first: nothing is written for a bad value).
    command : str, optional
        Recorded as the metadata's ``command`` (default :func:`train_command`).
    log : callable, optional
        Receives one line per evaluation (e.g. ``print``).
    resume : bool
        Continue an interrupted run of the same config from ``OUT/resume/`` (its
        evaluations so far are kept; the metadata's ``resumed_at`` lists the steps
        it continued from). Without a matching state the run starts afresh.

    Returns
    -------
    TrainResult
        The directory and the final metadata (``status`` ``"done"``).

    Raises
    ------
    ValueError
        For a bad config value, before any file is written.
    """
    config.check()
    eval_env = make_eval_env(config)
    hp = config.resolved_hyperparameters()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.torch_threads)
    env = make_env(
        config.env_id,
        seed=TRAIN_SEED_OFFSET + 1000 * config.seed,
        n_envs=int(hp.get("n_envs", 1)),
        gamma=float(hp.get("gamma", DEFAULT_GAMMA)),
        **config.env_kwargs,
    )
    fingerprint = _fingerprint(config, hp)
    state = _saved_state(out, fingerprint) if resume else None
    if state is None:
        shutil.rmtree(out / RESUME_DIR, ignore_errors=True)
        model = make_model(
            config.algo,
            env,
            seed=config.seed,
            hyperparameters=hp,
            tensorboard_log=config.tensorboard_log,
            verbose=config.verbose,
        )
    else:
        model = _continue(config, env, state)  # on env's envs: closed with it
    resumed_at = [] if state is None else state["resumed_at"] + [state["num_timesteps"]]
    started = time.perf_counter() - (0.0 if state is None else state["wall_time_s"])
    extra = {"command": command or train_command(config), "git": _git()}
    extra["resumed_at"] = resumed_at

    def stamp(status: str) -> dict[str, Any]:
        return {
            "status": status,
            "wall_time_s": round(time.perf_counter() - started, 2),
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        }

    def on_best(m: BaseAlgorithm, vecnorm: Any) -> None:
        meta = _metadata(config, hp, callback, m, extra) | stamp("training")
        save_agent(m, vecnorm, out, meta)

    def on_evaluation(m: BaseAlgorithm) -> None:
        if m.num_timesteps >= config.resolved_timesteps():
            return  # the budget is spent: nothing to continue
        _save_state(m, out, {
            "fingerprint": fingerprint, "num_timesteps": int(m.num_timesteps),
            "history": callback.history, "best": callback.best,
            "resumed_at": resumed_at,
            "wall_time_s": round(time.perf_counter() - started, 2),
        })  # fmt: skip

    callback = SeedEvalCallback(
        eval_env,
        config.validation_episodes(),
        config.resolved_eval_freq(),
        on_best,
        log,
        on_evaluation,
    )
    if state is not None:
        callback.history, callback.best = state["history"], state["best"]
        callback.last = int(state["num_timesteps"])
    model.learn(
        config.resolved_timesteps() - model.num_timesteps,
        callback=callback,
        progress_bar=config.progress_bar,
        reset_num_timesteps=state is None,
    )
    # The model of the last step (after the last update, which follows the last
    # periodic evaluation), whatever its validation cost: the final checkpoint,
    # scored on the validation episodes for the record, not for selection.
    final_costs = callback.costs()
    final_meta = _metadata(config, hp, callback, model, extra, final_costs)
    final_meta |= stamp("done")
    save_agent(model, model.get_vec_normalize_env(), out / FINAL_DIR,
               final_meta | {"checkpoint": "final"})  # fmt: skip
    # The final metadata beside the best model (whose files stay as saved).
    saved = json.loads((out / METADATA_NAME).read_text())
    saved.update(final_meta)
    atomic_write_json(out / METADATA_NAME, saved, indent=2)
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)
    env.close()
    eval_env.close()
    return TrainResult(out, saved)
