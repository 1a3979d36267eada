"""Factories of training VecEnvs and untrained SB3 models."""

from __future__ import annotations

import copy
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import (
    VecEnv,
    VecNormalize,
)

import eha_gym
from baselines.rl.hyperparameters import (
    ALGO_LABELS,
    DEFAULT_GAMMA,
    check_algo,
    default_hyperparameters,
)

__all__ = [
    "algo_class",
    "algo_of",
    "build_algo_kwargs",
    "check_env_id",
    "make_env",
    "make_model",
]

_ALGO_CLASSES: dict[str, type[BaseAlgorithm]] = {
    "ppo": PPO,
    "sac": SAC,
    "td3": TD3,
    "recurrent_ppo": RecurrentPPO,
}
#: Keys of a hyperparameter dict that configure the env, not the algorithm.
_ENV_KEYS = ("n_envs",)
_ACTIVATIONS: dict[str, type[torch.nn.Module]] = {
    "tanh": torch.nn.Tanh,
    "relu": torch.nn.ReLU,
    "elu": torch.nn.ELU,
    "gelu": torch.nn.GELU,
}


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """Return the SB3 class of ``algo`` (``PPO``, ``SAC``, ``TD3``, ``RecurrentPPO``).

    Raises
    ------
    ValueError
        If ``algo`` is not one of :data:`~baselines.rl.hyperparameters.ALGOS`.
    """
    return _ALGO_CLASSES[check_algo(algo)]


def algo_of(model: BaseAlgorithm) -> str:
    """The algorithm name (``"ppo"``, ...) of an SB3 model.

    Raises
    ------
    ValueError
        If the model is not of one of the four classes.
    """
    for name, cls in _ALGO_CLASSES.items():
        if type(model) is cls:
            return name
    raise ValueError(
        f"model of type {type(model).__name__} is not one of "
        f"{list(ALGO_LABELS.values())}"
    )


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if Gymnasium knows it.

    Raises
    ------
    ValueError
        Naming the id and listing the ids eha_gym registers.
    """
    try:
        gym.spec(env_id)
    except gym.error.Error as e:
        raise ValueError(
            f"unknown environment id {env_id!r} ({e}); eha_gym registers "
            f"{eha_gym.ENV_IDS}"
        ) from e
    return env_id


def make_env(
    env_id: str = "EHA-v0",
    seed: int = 0,
    n_envs: int = 1,
    normalize: bool = True,
    *,
    gamma: float = DEFAULT_GAMMA,
    **env_kwargs: Any,
) -> VecEnv:
    """Build a training VecEnv: ``make_vec_env`` and ``VecNormalize``.

    The agents learn from the env's own reward (``reward="scaled"``, the default: a
    step's reward in [-10, 0], a termination at most -1000; see
    :func:`eha_gym.core.task.scaled_reward`); no reward wrapper is applied.

    Parameters
    ----------
    env_id : str
        A registered id (``"EHA-v0"``, ``"EHA-Random-v0"``).
    seed : int
        Env ``i`` is seeded with ``seed + i`` at its first reset (SB3's convention;
        training passes ``TRAIN_SEED_OFFSET + 1000 * run_seed``).
    n_envs : int
        Number of copies (a ``DummyVecEnv``: processes would cost more than they
        save, docs/SPEED.md).
    normalize : bool
        True: ``VecNormalize(norm_obs=True, norm_reward=False, clip_obs=10)``;
        False: none.
    gamma : float
        Discount factor of the learner (``VecNormalize``'s ``gamma``).
    **env_kwargs
        Passed to ``gym.make`` (e.g. ``history_length=6``).

    Returns
    -------
    VecEnv
        A ``VecNormalize`` unless ``normalize`` is False.

    Raises
    ------
    ValueError
        If ``env_id`` is not registered (the message names it) or ``n_envs < 1``.
    """
    check_env_id(env_id)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    venv = make_vec_env(
        env_id,
        n_envs=n_envs,
        seed=seed,
        env_kwargs=env_kwargs,
    )
    if not normalize:
        return venv
    return VecNormalize(
        venv, norm_obs=True, norm_reward=False, clip_obs=10.0, gamma=float(gamma)
    )


def make_model(
    algo: str,
    env: VecEnv,
    seed: int = 0,
    hyperparameters: Mapping[str, Any] | None = None,
    tensorboard_log: str | None = None,
    *,
    verbose: int = 0,
) -> BaseAlgorithm:
    """Build an untrained SB3 model of ``algo`` on ``env``.

    Parameters
    ----------
    algo : str
        One of :data:`~baselines.rl.hyperparameters.ALGOS`.
    env : VecEnv
        Usually from :func:`make_env`.
    seed : int
        Seed of torch, numpy and the action space (SB3's ``seed``).
    hyperparameters : mapping, optional
        The complete set (as :func:`default_hyperparameters` returns it; use
        :func:`merge_hyperparameters` to override a few). Default: the defaults for
        ``algo`` and the env's id. ``n_envs`` is ignored here (it configures
        :func:`make_env`).
    tensorboard_log : str, optional
        TensorBoard log directory (needs the ``tensorboard`` package).
    verbose : int
        SB3's verbosity.

    Returns
    -------
    BaseAlgorithm
        ``PPO``, ``SAC``, ``TD3`` or ``RecurrentPPO``.

    Raises
    ------
    ValueError
        For an unknown algorithm (naming it and listing the algorithms), an unknown
        hyperparameter name or activation.
    """
    cls = algo_class(algo)
    if hyperparameters is None:
        hyperparameters = default_hyperparameters(algo)
    kwargs = build_algo_kwargs(algo, hyperparameters, env.action_space)
    policy = kwargs.pop(
        "policy", "MlpLstmPolicy" if algo == "recurrent_ppo" else "MlpPolicy"
    )
    return cls(
        policy,
        env,
        seed=seed,
        tensorboard_log=tensorboard_log,
        verbose=verbose,
        device="cpu",  # the networks are tiny
        **kwargs,
    )


def build_algo_kwargs(
    algo: str, hyperparameters: Mapping[str, Any], action_space: spaces.Space
) -> dict[str, Any]:
    """Turn a JSON-style hyperparameter dict into SB3 constructor arguments.

    Resolves ``policy_kwargs["activation_fn"]`` names to torch modules and
    ``action_noise_std`` to a ``NormalActionNoise``; drops env keys (``n_envs``).

    Raises
    ------
    ValueError
        For a key the algorithm's constructor does not take, or an unknown
        activation name.
    """
    cls = algo_class(algo)
    kwargs = copy.deepcopy(dict(hyperparameters))
    for key in _ENV_KEYS:
        kwargs.pop(key, None)
    noise_std = kwargs.pop("action_noise_std", None)
    if noise_std is not None:
        if algo not in ("td3", "sac"):
            raise ValueError(
                f"action_noise_std applies to off-policy algorithms, not {algo!r}"
            )
        n = int(np.prod(action_space.shape or (1,)))
        kwargs["action_noise"] = NormalActionNoise(
            mean=np.zeros(n), sigma=float(noise_std) * np.ones(n)
        )
    pk = dict(kwargs.get("policy_kwargs") or {})
    act = pk.get("activation_fn")
    if isinstance(act, str):
        if act.lower() not in _ACTIVATIONS:
            raise ValueError(
                f"unknown activation_fn {act!r}; expected one of {sorted(_ACTIVATIONS)}"
            )
        pk["activation_fn"] = _ACTIVATIONS[act.lower()]
    if pk:
        kwargs["policy_kwargs"] = pk
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "env"}
    unknown = sorted(set(kwargs) - accepted)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {unknown} for {ALGO_LABELS[algo]}; "
            f"accepted: {sorted(accepted)}"
        )
    return kwargs
