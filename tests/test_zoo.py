"""rl-zoo3 hyperparameter files (baselines/rl/hyperparams/*.yml) agree with the defaults."""

from __future__ import annotations

from importlib import resources

import gymnasium as gym
import numpy as np
import pytest

yaml = pytest.importorskip("yaml")  # PyYAML: part of the rl extra
torch = pytest.importorskip("torch")

from baselines.rl import (  # noqa: E402
    ALGOS,
    build_algo_kwargs,
    default_hyperparameters,
    default_timesteps,
)
from baselines.rl.zoo import ZOO_ALGOS, zoo_yaml  # noqa: E402

#: rl-zoo3's file names, written by hand from its docs (RecurrentPPO is ppo_lstm).
FILES = {
    "ppo": "ppo.yml",
    "sac": "sac.yml",
    "td3": "td3.yml",
    "recurrent_ppo": "ppo_lstm.yml",
}
ENV_IDS = ("EHA-v0", "EHA-Random-v0")


def _shipped(algo: str) -> str:
    return (resources.files("baselines.rl") / "hyperparams" / FILES[algo]).read_text()


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_files_are_the_generated_ones(algo: str) -> None:
    assert ZOO_ALGOS[algo] + ".yml" == FILES[algo]
    assert _shipped(algo) == zoo_yaml(algo), "run baselines.rl.zoo.write_zoo_files()"


def _as_rl_zoo3_would(entry: dict) -> tuple[dict, dict]:
    """rl-zoo3's preprocessing of one entry (exp_manager.py), redone by hand.

    Returns the SB3 constructor arguments and the env settings.
    """
    hp = dict(entry)
    env = {
        "n_timesteps": int(hp.pop("n_timesteps")),
        "n_envs": hp.pop("n_envs"),
        "normalize": hp.pop("normalize"),
    }
    if "env_wrapper" in hp:
        env["env_wrapper"] = hp.pop("env_wrapper")
    hp["policy_kwargs"] = eval(hp["policy_kwargs"], {"nn": torch.nn})  # as rl-zoo3
    if "noise_type" in hp:
        env["noise"] = (hp.pop("noise_type"), hp.pop("noise_std"))
    return hp, env


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_zoo_entries_give_the_project_defaults(algo: str, env_id: str) -> None:
    entry = yaml.safe_load(_shipped(algo))[env_id]
    kwargs, env = _as_rl_zoo3_would(entry)
    defaults = default_hyperparameters(algo)
    expected = build_algo_kwargs(algo, defaults, gym.spaces.Box(-1.0, 1.0, (1,)))
    noise = expected.pop("action_noise", None)
    assert kwargs == expected
    assert env["n_envs"] == defaults["n_envs"]
    assert env["n_timesteps"] == default_timesteps(algo)
    # VecNormalize of make_env: observations only (rl-zoo3 adds gamma itself).
    assert env["normalize"] == {"norm_obs": True, "norm_reward": False}
    # The env's own reward: no wrapper.
    assert "env_wrapper" not in env
    if noise is None:
        assert "noise" not in env
    else:  # TD3's Gaussian exploration noise of std 0.1
        assert env["noise"] == ("normal", 0.1)
        np.testing.assert_array_equal(noise._sigma, [0.1])


def test_rl_zoo3_enjoy_runs_a_shipped_agent(tmp_path) -> None:
    """rl-zoo3's own ``enjoy`` replays a shipped agent to the return the project gets."""
    pytest.importorskip("rl_zoo3")
    import re
    import subprocess
    import sys
    from pathlib import Path

    from baselines.evaluation import rollout
    from baselines.rl import load_agent
    from baselines.rl.zoo import export_for_enjoy

    seed_folder = Path(__file__).parents[1] / "models" / "ppo_eha_v0" / "seed0"
    args = export_for_enjoy(seed_folder, tmp_path / "zoo")
    run = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.enjoy", *args],
        capture_output=True, text=True, cwd=tmp_path, timeout=300, check=True,
    )  # fmt: skip
    zoo_return = float(re.search(r"Mean reward: (\S+)", run.stdout).group(1))
    env = gym.make("EHA-v0")
    ours = float(np.sum(rollout(env, load_agent(seed_folder, env=env), seed=0).reward))
    assert zoo_return == pytest.approx(ours, abs=0.006)  # enjoy prints 2 decimals


def test_export_for_enjoy_names_a_folder_without_metadata(tmp_path) -> None:
    from baselines.rl.zoo import export_for_enjoy

    with pytest.raises(FileNotFoundError, match="seed folder"):
        export_for_enjoy(tmp_path, tmp_path / "zoo")
