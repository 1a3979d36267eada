"""Checkpoint directories: :func:`save_agent`, :func:`load_agent`, conversion.

A checkpoint directory holds ``best_model.zip`` (SB3's model, without replay buffer),
``obs_statistics.npz`` (the observation normalisation as plain arrays, see
:class:`~baselines.rl.agent.ObservationStatistics`) and ``metadata.json``.
Checkpoints of earlier versions kept the statistics in SB3's ``vecnormalize.pkl``:
:func:`convert_vecnormalize` rewrites them once.
"""

from __future__ import annotations

import json
import os
import pickle
import platform
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import data_to_json, json_to_data
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

import eha_gym
from baselines.rl.agent import Agent, ObservationStatistics
from baselines.rl.factories import algo_class, algo_of
from baselines.rl.hyperparameters import ALGO_LABELS, ALGOS

__all__ = [
    "CHECKPOINT_NAME",
    "METADATA_NAME",
    "OBS_STATISTICS_NAME",
    "VECNORMALIZE_NAME",
    "NormalizedObservationsRequired",
    "convert_vecnormalize",
    "guard_checkpoint",
    "load_agent",
    "save_agent",
    "versions",
    "write_json",
]

#: File names inside a checkpoint directory.
CHECKPOINT_NAME = "best_model.zip"
OBS_STATISTICS_NAME = "obs_statistics.npz"
METADATA_NAME = "metadata.json"
#: SB3's pickled ``VecNormalize`` of earlier checkpoints (read only by the conversion).
VECNORMALIZE_NAME = "vecnormalize.pkl"
#: Version of the metadata.json schema.
METADATA_FORMAT = 1


class NormalizedObservationsRequired(BaseFeaturesExtractor):
    """The feature extractor a normalised checkpoint's zip names: it refuses to build.

    A policy trained behind ``VecNormalize`` acts on normalised observations; SB3's
    plain ``PPO.load("best_model.zip")`` would build it without them and feed it raw
    observations (the first shipped PPO then cost 4,679 instead of 416 on EHA-v0,
    silently). :func:`guard_checkpoint` names this class as the zip's
    ``features_extractor_class``, so that plain ``load`` stops with this message;
    :func:`load_agent` puts SB3's default extractor back and applies
    ``obs_statistics.npz``, which it reads beside the zip.
    """

    def __init__(self, observation_space: spaces.Space, **_: Any) -> None:
        raise ValueError(
            "this checkpoint's policy acts on normalised observations: load it with "
            "baselines.rl.load_agent(<its folder>), which applies the "
            f"{OBS_STATISTICS_NAME} beside it (SB3's plain load would feed the "
            "policy raw observations; see models/README.md)"
        )


def _zip_policy_kwargs(zip_path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The zip's data entries as stored (JSON) and its policy_kwargs, deserialised."""
    with zipfile.ZipFile(zip_path) as zf:
        raw = json.loads(zf.read("data").decode())
    entry = raw.get("policy_kwargs")
    if entry is None:
        return raw, {}
    kwargs = json_to_data(json.dumps({"policy_kwargs": entry}))["policy_kwargs"]
    return raw, dict(kwargs or {})


def guard_checkpoint(zip_path: str | Path) -> Path:
    """Make SB3's plain ``load`` of a normalised checkpoint refuse, with a message.

    Rewrites only the ``policy_kwargs`` entry of the zip's ``data`` (its
    ``features_extractor_class`` becomes :class:`NormalizedObservationsRequired`);
    every other entry, the weights included, is copied byte for byte. Idempotent.
    Returns ``zip_path``.
    """
    path = Path(zip_path)
    raw, kwargs = _zip_policy_kwargs(path)
    kwargs["features_extractor_class"] = NormalizedObservationsRequired
    raw["policy_kwargs"] = json.loads(data_to_json({"policy_kwargs": kwargs}))[
        "policy_kwargs"
    ]
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(tmp, "w") as dst:
        for item in src.infolist():
            body = src.read(item.filename)
            if item.filename == "data":
                body = json.dumps(raw, indent=4).encode()
            dst.writestr(item, body)
    os.replace(tmp, path)
    return path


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


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented JSON through a temporary file (never half-written)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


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
    ``obs_statistics.npz`` unless there are no statistics, and ``metadata.json``:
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
        Created if needed; files in it are overwritten (a stale
        ``vecnormalize.pkl`` is removed).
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
    (directory / VECNORMALIZE_NAME).unlink(missing_ok=True)
    if stats is not None:
        guard_checkpoint(path)  # SB3's plain load now refuses, naming load_agent
        stats.save(directory / OBS_STATISTICS_NAME)
    else:
        (directory / OBS_STATISTICS_NAME).unlink(missing_ok=True)
    meta = dict(metadata or {})
    meta.update(
        format_version=METADATA_FORMAT,
        algo=algo,
        observation_shape=list(model.observation_space.shape or ()),
        action_shape=list(model.action_space.shape or ()),
        normalize=stats is not None,
        versions=versions(),
    )
    write_json(directory / METADATA_NAME, meta)
    return path


def convert_vecnormalize(directory: str | Path, *, remove: bool = False) -> Path:
    """Rewrite a checkpoint's ``vecnormalize.pkl`` as ``obs_statistics.npz``.

    Unpickles the file (it can run code: only for checkpoints you trust), copies the
    observation statistics, checks that the written file gives back the same arrays
    and normalises a probe batch to the same float32 bits as the ``VecNormalize``.

    Parameters
    ----------
    directory : str or Path
        A checkpoint directory holding ``vecnormalize.pkl``.
    remove : bool
        Delete the pickle after a successful conversion.

    Returns
    -------
    Path
        The written ``obs_statistics.npz``.

    Raises
    ------
    FileNotFoundError
        If the directory holds no ``vecnormalize.pkl``.
    ValueError
        If the pickle is not a ``VecNormalize`` with observation normalisation.
    """
    pkl = Path(directory) / VECNORMALIZE_NAME
    if not pkl.is_file():
        raise FileNotFoundError(f"no {VECNORMALIZE_NAME} to convert in {str(pkl)!r}")
    with open(pkl, "rb") as f:
        vn = pickle.load(f)  # noqa: S301 - trusted input, documented
    if not isinstance(vn, VecNormalize) or not vn.norm_obs:
        raise ValueError(
            f"{str(pkl)!r} holds a {type(vn).__name__} without observation "
            "normalisation; nothing to convert"
        )
    stats = ObservationStatistics.from_vecnormalize(vn)
    out = stats.save(pkl.with_name(OBS_STATISTICS_NAME))
    back = ObservationStatistics.load(out)
    # A probe batch over the observed range and beyond (clipped entries too).
    spread = 3 * np.sqrt(back.var) + 1
    probe = np.random.default_rng(0).normal(back.mean, spread, (64, back.mean.size))
    expected: Any = vn.normalize_obs(probe)
    if not np.array_equal(back.normalize(probe), expected):
        raise ValueError(f"the converted statistics of {str(pkl)!r} do not round-trip")
    if (pkl.parent / CHECKPOINT_NAME).is_file():
        guard_checkpoint(pkl.parent / CHECKPOINT_NAME)
    if remove:
        pkl.unlink()
    return out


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


def _load_model(zip_path: Path, metadata: dict[str, Any], device: str) -> Any:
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
        _, policy_kwargs = _zip_policy_kwargs(zip_path)
    except (zipfile.BadZipFile, KeyError, ValueError, OSError):
        policy_kwargs = {}  # SB3's own load names what is wrong with the file
    if policy_kwargs.get("features_extractor_class") is NormalizedObservationsRequired:
        del policy_kwargs["features_extractor_class"]  # SB3's default: FlattenExtractor
        custom_objects["policy_kwargs"] = policy_kwargs
    try:
        return algo_class(algo).load(
            zip_path, device=device, custom_objects=custom_objects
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
    if unnormalized or metadata.get("normalize") is False:
        return None
    hint = ""
    if (directory / VECNORMALIZE_NAME).exists():
        hint = (
            f" It holds {VECNORMALIZE_NAME}, a pickle that is not loaded (it can run "
            "code): convert it once with baselines.rl.convert_vecnormalize"
            f"({str(directory)!r}) if you trust it."
        )
    raise FileNotFoundError(
        f"checkpoint {str(directory)!r} has no {OBS_STATISTICS_NAME}: without the "
        "observation statistics of training the policy acts on wrongly scaled "
        "inputs (the first shipped PPO cost 4,679 instead of 416)." + hint + " Pass "
        "unnormalized=True only for a model trained without normalisation."
    )


def load_agent(
    path: str | Path,
    env: gym.Env | VecEnv | None = None,
    *,
    name: str | None = None,
    device: str = "cpu",
    unnormalized: bool = False,
) -> Agent:
    """Load a checkpoint written by :func:`save_agent` (or training).

    Parameters
    ----------
    path : str or Path
        A checkpoint directory (holding ``best_model.zip``, ``obs_statistics.npz``
        and ``metadata.json``) or the ``.zip`` file itself (the other two files are
        looked up beside it).
    env : gymnasium.Env or VecEnv, optional
        If given, its observation and action spaces must match the checkpoint's.
    name : str, optional
        Display name of the agent (default: algorithm and directory, e.g.
        ``"PPO (ppo_eha_v0)"``).
    device : str
        Torch device.
    unnormalized : bool
        Accept a checkpoint without ``obs_statistics.npz`` whose metadata does not
        say ``"normalize": false`` (a model trained on raw observations).

    Returns
    -------
    Agent

    Raises
    ------
    FileNotFoundError
        If ``path``, the checkpoint in the directory, or the observation statistics
        are missing; the message names the file (and the conversion of a
        ``vecnormalize.pkl``).
    ValueError
        If a file is not a valid checkpoint (not a zip, truncated, unreadable
        statistics or JSON), the algorithm cannot be determined, or the
        checkpoint's observation/action shape does not match ``env``'s; the message
        names the path and the problem.

    Notes
    -----
    ``best_model.zip`` holds pickled parts (SB3's format): load only checkpoints
    you trust. The statistics are read with ``allow_pickle=False``.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no checkpoint at {str(p)!r}: the path does not exist")
    directory, zip_path = (p, p / CHECKPOINT_NAME) if p.is_dir() else (p.parent, p)
    if not zip_path.exists():
        raise FileNotFoundError(
            f"no checkpoint in directory {str(p)!r}: {CHECKPOINT_NAME} is missing"
        )
    metadata = _read_metadata(directory)
    model = _load_model(zip_path, metadata, device)
    statistics = _load_statistics(directory, metadata, unnormalized)
    label = name or f"{ALGO_LABELS[algo_of(model)]} ({directory.name})"
    agent = Agent(model, statistics, name=label, metadata=metadata, path=zip_path)
    if env is not None:
        agent.check_env(env)
    return agent
