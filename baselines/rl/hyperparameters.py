"""The project's hyperparameters, algorithm names and seed sets (no torch imported).

Everything here is plain data: JSON-serialisable dicts of SB3 constructor arguments,
so a checkpoint's ``metadata.json`` stores them verbatim and :mod:`scripts.sweep` can
check algorithm names without importing torch.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, Literal, get_args

__all__ = [
    "ALGOS",
    "ALGO_LABELS",
    "DEFAULT_GAMMA",
    "MATCHED_TIMESTEPS",
    "SWEEP_SEEDS",
    "TEST_SEEDS",
    "TRAIN_SEED_OFFSET",
    "VALIDATION_SEEDS",
    "Algo",
    "check_algo",
    "default_hyperparameters",
    "default_timesteps",
    "merge_hyperparameters",
]

#: An algorithm name, as a type (the training CLI's choices).
Algo = Literal["ppo", "sac", "td3", "recurrent_ppo"]
#: The algorithms :func:`baselines.rl.make_model` builds.
ALGOS: tuple[str, ...] = get_args(Algo)
#: Display names of the algorithms.
ALGO_LABELS = {
    "ppo": "PPO",
    "sac": "SAC",
    "td3": "TD3",
    "recurrent_ppo": "RecurrentPPO",
}

#: Discount factor of every default. The cost is immediate (the error of the sample
#: the action first moves), the plant has a one-sample delay and lags of ~0.2 s
#: (pole 0.718 per 0.05 s sample) on top of a near-integrator (pole 0.9976), so the
#: consequences of an action play out over ~10-20 samples; gamma = 0.97 gives a
#: horizon 1 / (1 - gamma) of ~33 samples (1.7 s), a third of the 5 s reference
#: period (the trials: models/README.md, "Hyperparameters").
DEFAULT_GAMMA = 0.97
#: Training env ``i`` of run seed ``s`` gets ``TRAIN_SEED_OFFSET + 1000 s + i``.
TRAIN_SEED_OFFSET = 100_000
#: Seeds of the periodic evaluation during training (model selection); on a
#: fixed-schedule env each also gets another reference
#: (:func:`baselines.rl.episodes.validation_episodes`).
VALIDATION_SEEDS = tuple(range(50_000, 50_100))
#: Seeds of the benchmark's episodes (the shipped checkpoints' ``test_seeds``); the
#: sweeps' held-out test set is :func:`baselines.rl.episodes.held_out_episodes`.
TEST_SEEDS = (0, 1, 2, 3, 4)

#: The one training budget [env steps] at which the algorithms are compared: every
#: algorithm, every training env (the largest budget of the shipped checkpoints).
MATCHED_TIMESTEPS = 300_000
#: Training seeds per (algorithm, training scenario) of a sweep: 10 for the cheap,
#: high-variance on-policy learners, 5 for the slower off-policy ones.
SWEEP_SEEDS = {"ppo": 10, "recurrent_ppo": 10, "sac": 5, "td3": 5}


def check_algo(algo: str) -> str:
    """Return ``algo`` if it is one of :data:`ALGOS`.

    Raises
    ------
    ValueError
        Naming ``algo`` and listing :data:`ALGOS`.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; expected one of {ALGOS}")
    return algo


def default_timesteps(algo: str) -> int:
    """Training budget (env steps): :data:`MATCHED_TIMESTEPS` for every algorithm.

    The training speeds are in ``models/README.md``.

    >>> default_timesteps("td3"), default_timesteps("ppo")
    (300000, 300000)
    """
    check_algo(algo)
    return MATCHED_TIMESTEPS


def _on_policy(
    policy: str, n_steps: int, batch_size: int, policy_kwargs: dict[str, Any]
) -> dict[str, Any]:
    """PPO-family values: rl-zoo3's Pendulum-v1 PPO with the project's changes."""
    return {
        "n_envs": 8,
        "policy": policy,
        "learning_rate": 1e-3,
        "n_steps": n_steps,
        "batch_size": batch_size,
        "n_epochs": 10,
        "gamma": DEFAULT_GAMMA,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "policy_kwargs": {"activation_fn": "tanh", "log_std_init": -1.0}
        | policy_kwargs,
    }


def _off_policy(**extra: Any) -> dict[str, Any]:
    """SAC/TD3 values: one env, a replay buffer of 100k steps, ``[64, 64]`` ReLU."""
    return {
        "n_envs": 1,
        "policy": "MlpPolicy",
        "learning_rate": 1e-3,
        "buffer_size": 100_000,
        "learning_starts": 1000,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": DEFAULT_GAMMA,
        "train_freq": 1,
        "gradient_steps": 1,
    } | extra


def _table(algo: str) -> dict[str, Any]:
    relu = {"net_arch": [64, 64], "activation_fn": "relu"}
    if algo == "ppo":
        return _on_policy("MlpPolicy", 512, 256, {"net_arch": [64, 64]})
    if algo == "recurrent_ppo":
        lstm = {"lstm_hidden_size": 32, "n_lstm_layers": 1, "enable_critic_lstm": True}
        return _on_policy("MlpLstmPolicy", 256, 512, {"net_arch": [64]} | lstm)
    if algo == "sac":
        sde = {"ent_coef": "auto", "use_sde": True}
        return _off_policy(**sde, policy_kwargs=relu | {"log_std_init": -3.0})
    return _off_policy(action_noise_std=0.1, policy_kwargs=relu)  # td3


def default_hyperparameters(algo: str) -> dict[str, Any]:
    """Return the project's hyperparameters for ``algo`` (on every env id).

    All values are JSON-serialisable (``policy_kwargs["activation_fn"]`` is a name
    from ``"tanh"``, ``"relu"``, ``"elu"``, ``"gelu"``; TD3's exploration noise is
    ``action_noise_std``), so the dict is stored verbatim in a checkpoint's
    metadata. ``n_envs`` configures :func:`baselines.rl.make_env`; every other key
    is an argument of the SB3 constructor.

    Parameters
    ----------
    algo : str
        One of :data:`ALGOS`.

    Returns
    -------
    dict
        A fresh dict (safe to modify).

    Raises
    ------
    ValueError
        If ``algo`` is not one of :data:`ALGOS`.

    Notes
    -----
    Starting points are rl-zoo3's tuned values for Pendulum-v1 (PPO, SAC, TD3) and
    PendulumNoVel-v1 (RecurrentPPO); the project's changes and the trials behind them
    are in ``models/README.md`` ("Hyperparameters").

    Examples
    --------
    >>> hp = default_hyperparameters("ppo")
    >>> hp["n_envs"], hp["n_steps"], hp["gamma"]
    (8, 512, 0.97)
    """
    return _table(check_algo(algo))


def merge_hyperparameters(
    base: Mapping[str, Any], overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """Return ``base`` updated by ``overrides``, merging ``policy_kwargs`` by key.

    A value of ``None`` in ``overrides`` removes the key (back to SB3's default).

    Examples
    --------
    >>> merge_hyperparameters({"a": 1, "b": 2}, {"a": None, "c": 3})
    {'b': 2, 'c': 3}
    """
    out = copy.deepcopy(dict(base))
    for key, value in (overrides or {}).items():
        if value is None:
            out.pop(key, None)
        elif key == "policy_kwargs" and isinstance(value, Mapping):
            merged = dict(out.get("policy_kwargs") or {})
            for k, v in value.items():
                if v is None:
                    merged.pop(k, None)
                else:
                    merged[k] = copy.deepcopy(v)
            out["policy_kwargs"] = merged
        else:
            out[key] = copy.deepcopy(value)
    return out
