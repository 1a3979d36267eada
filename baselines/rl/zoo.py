"""The project's defaults as rl-zoo3 hyperparameter files (``hyperparams/<algo>.yml``).

rl-zoo3 (``python -m rl_zoo3.train``) reads one YAML file per algorithm, one entry per
env id, in its own conventions: ``n_timesteps`` (the budget), ``normalize`` (the
``VecNormalize`` arguments; rl-zoo3 adds ``gamma``), ``noise_type``/``noise_std``
(TD3's action noise), ``policy_kwargs`` as a Python expression over ``nn``
(``torch.nn``), and the algorithm named ``ppo_lstm`` for RecurrentPPO. The agents
learn from the env's own (scaled) reward, so no ``env_wrapper`` is needed.
:func:`zoo_hyperparameters` translates
:func:`~baselines.rl.hyperparameters.default_hyperparameters` into them;
:func:`write_zoo_files` writes the files shipped in ``baselines/rl/hyperparams/``;
:func:`export_for_enjoy` lays a shipped agent out as rl-zoo3's ``enjoy`` reads it.
Needs PyYAML (the ``rl`` extra). No torch is imported here.

Differences that remain: rl-zoo3 seeds its envs from its own ``--seed`` (not
``TRAIN_SEED_OFFSET + 1000 seed``) and selects the best model by its own evaluation
of the (monitored, raw) episode return, so its runs are not bit-identical to
``scripts/train.py``'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from baselines.rl.hyperparameters import (
    check_algo,
    default_hyperparameters,
    default_timesteps,
)

if TYPE_CHECKING:
    from eha_gym.env import EHAEnv

__all__ = [
    "HYPERPARAMS_DIR",
    "ZOO_ALGOS",
    "ZOO_ENV_IDS",
    "export_for_enjoy",
    "write_zoo_files",
    "zoo_hyperparameters",
    "zoo_yaml",
]

#: rl-zoo3's name of each algorithm.
ZOO_ALGOS = {"ppo": "ppo", "sac": "sac", "td3": "td3", "recurrent_ppo": "ppo_lstm"}
#: The env ids each file holds.
ZOO_ENV_IDS = ("EHA-v0", "EHA-Random-v0")
#: Where the shipped files live (package data).
HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")
#: ``torch.nn`` class of each activation name of the defaults.
_NN = {"tanh": "nn.Tanh", "relu": "nn.ReLU", "elu": "nn.ELU", "gelu": "nn.GELU"}


def _policy_kwargs_expr(policy_kwargs: dict[str, Any]) -> str:
    """``dict(k=v, ...)`` with the activation as ``nn.<Class>`` (rl-zoo3 evals it)."""
    parts = []
    for key, value in policy_kwargs.items():
        if key == "activation_fn":
            parts.append(f"{key}={_NN[str(value).lower()]}")
        else:
            parts.append(f"{key}={value!r}")
    return f"dict({', '.join(parts)})"


def zoo_hyperparameters(algo: str) -> dict[str, Any]:
    """The rl-zoo3 entry of ``algo`` on an env id (YAML-serialisable).

    Parameters
    ----------
    algo : str
        One of :data:`~baselines.rl.hyperparameters.ALGOS`.

    Returns
    -------
    dict
        ``n_timesteps``, ``normalize``, ``n_envs``, the SB3
        constructor arguments, ``noise_type``/``noise_std`` for an action noise and
        ``policy_kwargs`` as a string.

    Examples
    --------
    >>> zoo = zoo_hyperparameters("td3")
    >>> zoo["noise_type"], zoo["noise_std"], zoo["policy_kwargs"]
    ('normal', 0.1, 'dict(net_arch=[64, 64], activation_fn=nn.ReLU)')
    """
    hp = default_hyperparameters(check_algo(algo))
    policy_kwargs = hp.pop("policy_kwargs")
    noise_std = hp.pop("action_noise_std", None)
    out: dict[str, Any] = {
        "n_timesteps": default_timesteps(algo),
        "normalize": {"norm_obs": True, "norm_reward": False},
    }
    out |= hp
    if noise_std is not None:
        out |= {"noise_type": "normal", "noise_std": noise_std}
    out["policy_kwargs"] = _policy_kwargs_expr(policy_kwargs)
    return out


def zoo_yaml(algo: str) -> str:
    """The text of rl-zoo3's ``<zoo algo>.yml`` for ``algo`` (both env ids)."""
    import yaml

    header = (
        f"# rl-zoo3 hyperparameters of {ZOO_ALGOS[check_algo(algo)]} on the eha-gym "
        "envs.\n# Generated from baselines.rl.default_hyperparameters by "
        "baselines.rl.zoo.write_zoo_files(); do not edit.\n"
    )
    entries = {env_id: zoo_hyperparameters(algo) for env_id in ZOO_ENV_IDS}
    return header + yaml.safe_dump(entries, sort_keys=False, default_flow_style=False)


def write_zoo_files(directory: str | Path = HYPERPARAMS_DIR) -> list[Path]:
    """Write ``ppo.yml``, ``sac.yml``, ``td3.yml`` and ``ppo_lstm.yml`` there.

    Returns
    -------
    list of Path
        The written files.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for algo, zoo_name in ZOO_ALGOS.items():
        path = directory / f"{zoo_name}.yml"
        path.write_text(zoo_yaml(algo))
        paths.append(path)
    return paths


def export_for_enjoy(agent: str | Path, folder: str | Path) -> list[str]:
    """Lay one shipped agent out as rl-zoo3's ``enjoy`` reads a run; return the args.

    rl-zoo3 reads ``<folder>/<zoo algo>/<env id>_1/best_model.zip`` and, beside it,
    ``<env id>/config.yml`` (whether observations are normalised) and
    ``<env id>/vecnormalize.pkl``. The files are copied from ``agent``, a seed folder
    such as ``models/ppo_eha_v0/seed0`` (its ``metadata.json`` names the algorithm and
    the env id).

    Returns
    -------
    list of str
        The arguments of ``python -m rl_zoo3.enjoy`` that run the selected checkpoint
        deterministically for one episode.
    """
    import json
    import shutil

    import gymnasium as gym
    import yaml

    agent = Path(agent)
    if not (agent / "metadata.json").is_file():
        raise FileNotFoundError(
            f"{agent} holds no metadata.json: pass a seed folder such as "
            "models/ppo_eha_v0/seed0"
        )
    meta = json.loads((agent / "metadata.json").read_text())
    algo, env_id = ZOO_ALGOS[check_algo(meta["algo"])], str(meta["env_id"])
    run = Path(folder) / algo / f"{env_id}_1"
    (run / env_id).mkdir(parents=True, exist_ok=True)
    shutil.copyfile(agent / "best_model.zip", run / "best_model.zip")
    normalize = bool(meta.get("normalize", True))
    if normalize:
        shutil.copyfile(agent / "vecnormalize.pkl", run / env_id / "vecnormalize.pkl")
    config = {"normalize": f"dict(norm_obs={normalize}, norm_reward=False)"}
    (run / env_id / "config.yml").write_text(yaml.safe_dump(config))
    env = cast("EHAEnv", gym.make(env_id, **meta.get("env_kwargs", {})).unwrapped)
    return [
        "--algo", algo, "--env", env_id, "-f", str(folder), "--exp-id", "1",
        "--load-best", "--deterministic", "--no-render", "--gym-packages", "eha_gym",
        "-n", str(env.max_steps),
    ]  # fmt: skip
