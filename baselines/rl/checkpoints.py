"""Checkpoint directories: :func:`save_agent`, :func:`load_agent`, conversion.

A checkpoint directory holds ``best_model.zip`` (SB3's plain model, without replay
buffer: ``PPO.load`` opens it), the observation normalisation twice, as
``obs_statistics.npz`` (plain arrays, read without unpickling, see
:class:`~baselines.rl.agent.ObservationStatistics`) and as SB3's ``vecnormalize.pkl``
(what rl-zoo3 and huggingface_sb3 read), and ``metadata.json``.
"""

from __future__ import annotations

import json
import pickle
import platform
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

import eha_gym
from baselines.cli import atomic_write_json
from baselines.rl.agent import Agent, ObservationStatistics
from baselines.rl.episodes import protocol_status
from baselines.rl.factories import algo_class, algo_of
from baselines.rl.hyperparameters import ALGO_LABELS, ALGOS

__all__ = [
    "CHECKPOINT_NAME",
    "METADATA_NAME",
    "OBS_STATISTICS_NAME",
    "VECNORMALIZE_NAME",
    "load_agent",
    "save_agent",
    "model_card",
    "versions",
    "write_vecnormalize",
    "agents_table",
    "AGENTS_TABLE_MARKERS",
]

#: File names inside a checkpoint directory.
CHECKPOINT_NAME = "best_model.zip"
OBS_STATISTICS_NAME = "obs_statistics.npz"
METADATA_NAME = "metadata.json"
#: SB3's pickled ``VecNormalize`` (rl-zoo3's and huggingface_sb3's file name).
VECNORMALIZE_NAME = "vecnormalize.pkl"
#: Version of the metadata.json schema.
METADATA_FORMAT = 1


def versions() -> dict[str, str]:
    """Versions of Python and of the packages that define a checkpoint."""
    import sb3_contrib
    import stable_baselines3

    return {
        "python": platform.python_version(),
        "eha_gym": eha_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "sb3_contrib": sb3_contrib.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
    }


def _statistics(
    statistics: ObservationStatistics | VecNormalize | None,
) -> ObservationStatistics | None:
    if isinstance(statistics, VecNormalize):
        if not statistics.norm_obs:
            return None
        return ObservationStatistics.from_vecnormalize(statistics)
    if statistics is not None and not isinstance(statistics, ObservationStatistics):
        raise ValueError(
            "statistics must be an ObservationStatistics, a VecNormalize or None, "
            f"got {type(statistics).__name__}"
        )
    return statistics


def save_agent(
    model: BaseAlgorithm,
    statistics: ObservationStatistics | VecNormalize | None,
    directory: str | Path,
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Write a checkpoint directory that :func:`load_agent` reads.

    Writes ``best_model.zip`` (the model, without replay buffer),
    ``obs_statistics.npz`` and ``vecnormalize.pkl`` unless there are no statistics,
    and ``metadata.json``:
    ``metadata`` plus ``format_version``, ``algo``, ``observation_shape``,
    ``action_shape``, ``normalize`` and ``versions`` (the caller's keys win, except
    those six, which describe the files written).

    Parameters
    ----------
    model : BaseAlgorithm
        A model of one of the four algorithms.
    statistics : ObservationStatistics, VecNormalize or None
        The training normalisation (``model.get_vec_normalize_env()``).
    directory : str or Path
        Created if needed; files in it are overwritten (stale statistics of a
        model without them are removed).
    metadata : mapping, optional
        JSON-serialisable run information (training writes the schema documented
        in ``models/README.md``).

    Returns
    -------
    Path
        The checkpoint file.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    algo = algo_of(model)
    stats = _statistics(statistics)
    path = directory / CHECKPOINT_NAME
    model.save(path)
    if stats is not None:
        stats.save(directory / OBS_STATISTICS_NAME)
        write_vecnormalize(stats, model, directory / VECNORMALIZE_NAME)
    else:
        (directory / OBS_STATISTICS_NAME).unlink(missing_ok=True)
        (directory / VECNORMALIZE_NAME).unlink(missing_ok=True)
    meta = dict(metadata or {})
    meta.update(
        format_version=METADATA_FORMAT,
        algo=algo,
        observation_shape=list(model.observation_space.shape or ()),
        action_shape=list(model.action_space.shape or ()),
        normalize=stats is not None,
        versions=versions(),
    )
    atomic_write_json(directory / METADATA_NAME, meta, indent=2)
    return path


class _Spaces(gym.Env[Any, Any]):
    """An env of given spaces only: what ``VecNormalize`` needs to be built."""

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space):
        self.observation_space, self.action_space = observation_space, action_space


def write_vecnormalize(
    statistics: ObservationStatistics, model: BaseAlgorithm, path: str | Path
) -> Path:
    """Write ``statistics`` as SB3's ``VecNormalize`` pickle (``VecNormalize.load``).

    The pickle normalises observations as ``statistics`` does (tested); it does not
    normalise rewards. Returns ``path``.
    """
    obs, act = model.observation_space, model.action_space
    vn = VecNormalize(
        DummyVecEnv([lambda: _Spaces(obs, act)]),
        training=False,
        norm_reward=False,
        clip_obs=statistics.clip_obs,
        epsilon=statistics.epsilon,
    )
    rms = cast(RunningMeanStd, vn.obs_rms)  # one array of observations (not a dict)
    rms.mean, rms.var = statistics.mean.copy(), statistics.var.copy()
    rms.count = statistics.count
    vn.save(str(path))
    return Path(path)


def _read_vecnormalize(path: Path) -> ObservationStatistics:
    with open(path, "rb") as f:
        try:
            vn = pickle.load(f)  # noqa: S301 - as trusted as the zip beside it
        except Exception as e:  # noqa: BLE001 - a broken pickle raises anything
            raise ValueError(
                f"cannot read {str(path)!r}: {type(e).__name__}: {e}"
            ) from e
    if not isinstance(vn, VecNormalize) or not vn.norm_obs:
        raise ValueError(
            f"{str(path)!r} holds a {type(vn).__name__} without observation "
            "normalisation"
        )
    return ObservationStatistics.from_vecnormalize(vn)


def _read_metadata(directory: Path) -> dict[str, Any]:
    meta_path = directory / METADATA_NAME
    if not meta_path.exists():
        return {}
    try:
        metadata = json.loads(meta_path.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise ValueError(f"corrupt metadata file {str(meta_path)!r}: {e}") from e
    if not isinstance(metadata, dict):
        raise ValueError(f"corrupt metadata file {str(meta_path)!r}: not a JSON object")
    return metadata


def _sniff_algo(zip_path: Path) -> str | None:
    """Guess the algorithm of a checkpoint zip from its stored policy class."""
    try:
        with zipfile.ZipFile(zip_path) as zf:
            data = json.loads(zf.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError):
        return None
    module = str(data.get("policy_class", {}).get("__module__", ""))
    if module.startswith("sb3_contrib.common.recurrent"):
        return "recurrent_ppo"
    for algo in ("sac", "td3"):
        if module == f"stable_baselines3.{algo}.policies":
            return algo
    if module == "stable_baselines3.common.policies":
        return "ppo"
    return None


def _load_model(zip_path: Path, metadata: dict[str, Any]) -> Any:
    if not zipfile.is_zipfile(zip_path):
        raise ValueError(
            f"{str(zip_path)!r} is not a valid checkpoint: not a zip file (corrupt or "
            "truncated?)"
        )
    algo = metadata.get("algo") or _sniff_algo(zip_path)
    if algo not in ALGOS:
        raise ValueError(
            f"cannot tell the algorithm of checkpoint {str(zip_path)!r} "
            f"(got {algo!r}); expected one of {ALGOS} in {METADATA_NAME}"
        )
    # Schedules are only needed to train; replacing them avoids unpickling closures
    # across Python versions (what rl-zoo3's enjoy.py does).
    custom_objects: dict[str, Any] = {
        "learning_rate": 0.0,
        "lr_schedule": lambda _: 0.0,
        "clip_range": lambda _: 0.0,
    }
    try:
        return algo_class(algo).load(
            zip_path, device="cpu", custom_objects=custom_objects
        )
    except Exception as e:  # noqa: BLE001 - SB3 raises many types for a bad zip
        raise ValueError(
            f"cannot load checkpoint {str(zip_path)!r} as {ALGO_LABELS[algo]}: "
            f"{type(e).__name__}: {e}"
        ) from e


def _load_statistics(
    directory: Path, metadata: dict[str, Any], unnormalized: bool
) -> ObservationStatistics | None:
    path = directory / OBS_STATISTICS_NAME
    if path.exists():
        return ObservationStatistics.load(path)
    if (directory / VECNORMALIZE_NAME).exists():
        return _read_vecnormalize(directory / VECNORMALIZE_NAME)
    if unnormalized or metadata.get("normalize") is False:
        return None
    raise FileNotFoundError(
        f"checkpoint {str(directory)!r} has neither {OBS_STATISTICS_NAME} nor "
        f"{VECNORMALIZE_NAME}: without the observation statistics of training the "
        "policy acts on wrongly scaled inputs. Put the statistics saved with the "
        "model beside it, or pass unnormalized=True for a model trained on raw "
        "observations."
    )


def load_agent(
    path: str | Path,
    env: gym.Env | VecEnv | None = None,
    *,
    unnormalized: bool = False,
) -> Agent:
    """Load a checkpoint written by :func:`save_agent` (or training).

    Parameters
    ----------
    path : str or Path
        A checkpoint directory (holding ``best_model.zip``, ``obs_statistics.npz``
        or ``vecnormalize.pkl``, and ``metadata.json``) or the ``.zip`` file itself
        (the other files are looked up beside it).
    env : gymnasium.Env or VecEnv, optional
        If given, its observation and action spaces must match the checkpoint's.
    unnormalized : bool
        Accept a checkpoint without statistics whose metadata does not say
        ``"normalize": false`` (a model trained on raw observations).

    Returns
    -------
    Agent

    Raises
    ------
    FileNotFoundError
        If ``path``, the checkpoint in the directory (the message names the seed
        folders of an agent folder), or the observation statistics are missing.
    ValueError
        If a file is not a valid checkpoint (not a zip, truncated, unreadable
        statistics or JSON), the algorithm cannot be determined, or the
        checkpoint's observation/action shape does not match ``env``'s; the message
        names the path and the problem.

    Notes
    -----
    ``best_model.zip`` and ``vecnormalize.pkl`` hold pickled parts (SB3's format):
    load only checkpoints you trust. ``obs_statistics.npz``, read first, is read with
    ``allow_pickle=False``.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no checkpoint at {str(p)!r}: the path does not exist")
    directory, zip_path = (p, p / CHECKPOINT_NAME) if p.is_dir() else (p.parent, p)
    if not zip_path.exists():
        found = (
            [d for d in p.iterdir() if (d / CHECKPOINT_NAME).is_file()]
            if p.is_dir()
            else []
        )
        seeds = [d.name for d in sorted(found, key=lambda d: (len(d.name), d.name))]
        hint = (
            f"; it is an agent of {len(seeds)} training seeds ({', '.join(seeds)}): "
            f"load one of them, e.g. load_agent({str(p / seeds[0])!r})"
            if seeds
            else ""
        )
        fix = hint or (
            f"; pass the folder of a run (its {CHECKPOINT_NAME}, {OBS_STATISTICS_NAME} "
            f"and {METADATA_NAME}, as scripts/train.py --out writes them) or train "
            f"one into it: python scripts/train.py --out {str(p)!r}"
        )
        raise FileNotFoundError(
            f"no checkpoint in directory {str(p)!r}: {CHECKPOINT_NAME} is missing" + fix
        )
    metadata = _read_metadata(directory)
    model = _load_model(zip_path, metadata)
    statistics = _load_statistics(directory, metadata, unnormalized)
    label = f"{ALGO_LABELS[algo_of(model)]} ({directory.name})"
    agent = Agent(model, statistics, name=label, metadata=metadata, path=zip_path)
    if env is not None:
        agent.check_env(env)
    return agent


def model_card(group: str | Path) -> str:
    """The ``README.md`` of an agent folder (``<group>/seed<k>/``), from its metadata.

    One row per training seed: budget, the checkpoint's step, the validation cost
    it was selected on (and its episodes), the test cost of the selected and of
    the final checkpoint (``final/``, where the sweep measured it) and the training
    command.
    """
    group = Path(group)
    seeds = sorted(
        (d for d in group.iterdir() if (d / METADATA_NAME).is_file()),
        key=lambda d: (len(d.name), d.name),
    )
    if not seeds:
        raise FileNotFoundError(
            f"no {METADATA_NAME} in the seed folders of {str(group)!r}"
        )
    metas = [_read_metadata(d) for d in seeds]
    first = metas[0]
    label = ALGO_LABELS.get(first.get("algo", ""), first.get("algo", "?"))
    lines = [
        f"# {group.name}",
        "",
        f"{label} on `{first.get('env_id')}` (env keywords "
        f"{first.get('env_kwargs', {})}), {len(seeds)} training seeds. Load one with",
        f'`baselines.rl.load_agent("models/{group.name}/{seeds[0].name}")`, or with'
        " SB3 itself: `best_model.zip` and `vecnormalize.pkl` in each seed folder.",
        "",
        "| seed | budget | selected at | validation cost (episodes) "
        "| test cost (episodes) | final checkpoint's test cost |",
        "|---|---|---|---|---|---|",
    ]
    for d, m in zip(seeds, metas, strict=True):
        test = m.get("test_costs") or []
        where = (
            f"{len(m['test_episodes'])} held-out episodes"
            if m.get("test_episodes")
            else _seed_range(m.get("test_seeds", []))
        )
        test_cell = f"{float(np.mean(test)):.4g} ({where})" if test else "-"
        final = m.get("final_test_costs") or []
        final_cell = f"{float(np.mean(final)):.4g}" if final else "-"
        val = m.get("best_eval_cost_mean")
        episodes = m.get("validation_episodes")
        where = (
            f"{len(episodes)} validation episodes"
            if episodes
            else _seed_range(m.get("eval_seeds", []))
        )
        val_cell = f"{val:.4g} ({where})" if val else "-"
        lines.append(
            f"| {d.name} | {m.get('timesteps', '-')} | {m.get('best_timesteps', '-')} "
            f"| {val_cell} | {test_cell} | {final_cell} |"
        )
    commands = sorted({m.get("sweep_command") or m.get("command", "") for m in metas})
    lines += ["", "Trained with:", "", "```bash", *commands, "```", ""]
    return "\n".join(lines)


#: The lines of models/README.md between which ``scripts/rl_report.py --readme``
#: writes :func:`agents_table`.
AGENTS_TABLE_MARKERS = (
    "<!-- agents-table:start (written by scripts/rl_report.py --readme) -->",
    "<!-- agents-table:end -->",
)


def agents_table(models: str | Path = "models") -> str:
    """The Markdown table of every agent folder below ``models``, from its metadata.

    One row per agent: algorithm, training env, seeds, budget, whether the runs
    follow the protocol (validation episodes disjoint from the test episodes, and
    the final checkpoint tested; a run whose validation cost equals its test cost
    was validated on its test episode), and the median over seeds of the selected
    and of the final checkpoint's mean test cost.
    """
    rows = [
        "| agent | algorithm | trained on | seeds | budget | protocol "
        "| mean test cost, selected | final |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for group in sorted(Path(models).iterdir()):
        metas = [_read_metadata(d) for d in sorted(group.glob("seed*"))]
        if not metas:
            continue
        m = metas[0]
        kw = m.get("env_kwargs") or {}
        env = f"`{m['env_id']}`" + (f" {kw}" if kw else "")
        states = {protocol_status(x) for x in metas}
        worst = [x for x in ("validated on its test episode", "final checkpoint not "
                             "tested") if x in states]  # fmt: skip
        protocol = "no: " + worst[0] if worst else "yes"

        def median(key: str, metas: list[dict[str, Any]] = metas) -> str:
            costs = [float(np.mean(x[key])) for x in metas if x.get(key)]
            return f"{float(np.median(costs)):.4g}" if costs else "-"

        rows.append(
            f"| `{group.name}/` | {ALGO_LABELS.get(m['algo'], m['algo'])} | {env} "
            f"| {len(metas)} | {int(m['timesteps']) // 1000}k "
            f"| {protocol} "
            f"| {median('test_costs')} | {median('final_test_costs')} |"
        )
    return "\n".join(rows)


def _seed_range(seeds: list[int]) -> str:
    if not seeds:
        return "-"
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 1:
        return f"seeds {seeds[0]}-{seeds[-1]}"
    return "seeds " + ", ".join(map(str, seeds))
