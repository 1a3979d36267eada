"""Tests of baselines.rl and scripts/train.py (tiny budgets; slow ones are marked)."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")
torch = pytest.importorskip("torch")
# One thread: the networks are tiny, and the tests run beside other processes.
torch.set_num_threads(1)

import eha_gym  # noqa: E402,F401
from baselines import FixedPolePlacementController  # noqa: E402
from baselines.evaluation import rollout  # noqa: E402
from baselines.rl import (  # noqa: E402
    ALGOS,
    Agent,
    default_hyperparameters,
    load_agent,
    make_env,
    make_model,
    merge_hyperparameters,
)

ROOT = Path(__file__).resolve().parent.parent
TRAIN = ROOT / "scripts" / "train.py"
MODELS = ROOT / "models"

#: Tiny budgets: two updates (on-policy) or ~200 gradient steps (off-policy).
TINY_HPARAMS = {
    "ppo": {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "recurrent_ppo": {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "sac": {"learning_starts": 64, "batch_size": 32},
    "td3": {"learning_starts": 64, "batch_size": 32},
}

#: Short episodes (200 steps) keep the evaluations fast.
TINY_ENV = {"duration": 10.0, "change_time": 5.0}

#: metadata.json schema: key -> type(s), written by hand from the documented schema.
METADATA_SCHEMA: dict[str, type | tuple[type, ...]] = {
    "format_version": int,
    "status": str,
    "algo": str,
    "env_id": str,
    "env_kwargs": dict,
    "seed": int,
    "train_env_seed": int,
    "n_envs": int,
    "timesteps": int,
    "trained_timesteps": int,
    "best_timesteps": int,
    "best_eval_cost_mean": float,
    "best_eval_cost_std": float,
    "eval_seeds": list,
    "validation_episodes": list,
    "eval_freq": int,
    "evaluations": list,
    "final_timesteps": int,
    "final_eval_cost_mean": float,
    "hyperparameters": dict,
    "reward": str,
    "wall_time_s": (int, float),
    "resumed_at": list,
    "command": str,
    "git": dict,
    "created": str,
    "observation_shape": list,
    "action_shape": list,
    "normalize": bool,
    "versions": dict,
}


def _train_cmd(algo: str, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        str(TRAIN),
        "--algo",
        algo,
        "--env",
        "EHA-v0",
        "--timesteps",
        "256",
        "--seed",
        "3",
        "--out",
        str(out),
        "--eval-freq",
        "128",
        "--eval-episodes",
        "1",
        "--hparams",
        json.dumps(TINY_HPARAMS[algo]),
        "--env-kwargs",
        json.dumps(TINY_ENV),
        *extra,
    ]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny training run per algorithm, in parallel subprocesses."""
    root = tmp_path_factory.mktemp("rl")
    procs = {}
    for algo in ALGOS:
        extra = () if algo == "ppo" else ("--no-progress",)
        procs[algo] = subprocess.Popen(
            _train_cmd(algo, root / algo, *extra),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    for algo, proc in procs.items():
        out, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, f"{algo} failed:\n{out}\n{err}"
    return {algo: root / algo for algo in ALGOS}


# ------------------------------------------------------------------ train.py
@pytest.mark.parametrize("algo", ALGOS)
def test_train_writes_a_loadable_checkpoint(
    trained: dict[str, Path], algo: str
) -> None:
    directory = trained[algo]
    for name in ("best_model.zip", "obs_statistics.npz", "metadata.json"):
        assert (directory / name).is_file(), name
    assert (directory / "vecnormalize.pkl").is_file()
    env = gym.make("EHA-v0", **TINY_ENV)
    agent = load_agent(directory, env=env)
    assert agent.algo == algo
    assert agent.recurrent == (algo == "recurrent_ppo")
    assert isinstance(agent.name, str) and agent.name
    meta = json.loads((directory / "metadata.json").read_text())
    # The recorded validation episode, replayed as recorded (seed and reference).
    (episode,) = meta["validation_episodes"]
    options = {k: episode[k] for k in ("reference", "reference_kwargs")}
    traj = rollout(env, agent, seed=episode["seed"], options=options)
    # The episode ran to its end: truncated after 200 steps or terminated.
    assert traj.n_steps == 200 or traj.terminated
    assert np.all(np.abs(traj.action) <= 1.0)
    # The stored model *and* statistics are those of the best evaluation.
    assert traj.cost == pytest.approx(meta["best_eval_cost_mean"], rel=1e-6)
    # The final checkpoint: the model and statistics of the last step, in the
    # same files; its cost on the episode is the last evaluation's.
    final = directory / "final"
    for name in ("best_model.zip", "obs_statistics.npz", "vecnormalize.pkl"):
        assert (final / name).is_file(), name
    final_meta = json.loads((final / "metadata.json").read_text())
    assert final_meta["checkpoint"] == "final" and final_meta["status"] == "done"
    assert final_meta["final_timesteps"] == meta["trained_timesteps"]
    assert meta["final_eval_costs"] == final_meta["final_eval_costs"]
    cost = rollout(env, load_agent(final, env=env), seed=episode["seed"],
                   options=options).cost  # fmt: skip
    assert cost == pytest.approx(meta["final_eval_cost_mean"], rel=1e-6)
    # The final model is not the selected one (one more update after the last
    # evaluation at least): the weights differ.
    import zipfile

    with (
        zipfile.ZipFile(final / "best_model.zip") as a,
        zipfile.ZipFile(directory / "best_model.zip") as b,
    ):
        assert a.read("policy.pth") != b.read("policy.pth")


@pytest.mark.parametrize("algo", ALGOS)
def test_metadata_follows_schema(trained: dict[str, Path], algo: str) -> None:
    meta = json.loads((trained[algo] / "metadata.json").read_text())
    missing = sorted(set(METADATA_SCHEMA) - set(meta))
    assert not missing, missing
    for key, kind in METADATA_SCHEMA.items():
        assert isinstance(meta[key], kind), (key, meta[key])
    assert meta["status"] == "done"
    assert meta["algo"] == algo and meta["env_id"] == "EHA-v0"
    assert meta["env_kwargs"] == TINY_ENV
    assert meta["seed"] == 3 and meta["timesteps"] == 256
    assert meta["trained_timesteps"] >= 256
    assert meta["observation_shape"] == [9] and meta["action_shape"] == [1]
    assert meta["normalize"] is True
    assert meta["eval_seeds"] == [50_000]
    # EHA-v0 gives one episode for every seed: validation runs another reference
    # (a square wave of a period no test episode has), recorded in full.
    (episode,) = meta["validation_episodes"]
    assert episode["seed"] == 50_000 and episode["reference"] == "square"
    assert episode["reference_kwargs"]["period"] not in (4.0, 5.0, 7.0)
    # The overrides were applied on top of the defaults, and recorded.
    hp = meta["hyperparameters"]
    for key, value in TINY_HPARAMS[algo].items():
        assert hp[key] == value
    assert hp["gamma"] == pytest.approx(0.97)
    assert meta["command"].startswith("python scripts/train.py ")
    assert f"--algo {algo}" in meta["command"]
    # The best evaluation is the minimum of the history.
    costs = [e["mean_cost"] for e in meta["evaluations"]]
    assert len(costs) >= 2
    assert meta["best_eval_cost_mean"] == pytest.approx(min(costs))
    for key in ("python", "stable_baselines3", "sb3_contrib", "torch", "gymnasium"):
        assert key in meta["versions"]


def test_unknown_algo_exits_nonzero_naming_it() -> None:
    proc = subprocess.run(
        [sys.executable, str(TRAIN), "--algo", "dqnx", "--timesteps", "10"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "dqnx" in proc.stderr and "invalid choice" in proc.stderr


def test_unknown_env_exits_nonzero_naming_it(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            str(TRAIN),
            "--env",
            "EHA-v9",
            "--timesteps",
            "10",
            "--out",
            str(tmp_path / "x"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0
    assert "EHA-v9" in proc.stderr
    assert not (tmp_path / "x").exists()


# ------------------------------------------------------------------ load_agent
def test_load_missing_path_names_it(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "best_model.zip"
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_agent(missing)
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match=r"empty_dir.*best_model\.zip"):
        load_agent(empty)
    # ... and says what to do: the folder of a run, or train one there.
    with pytest.raises(
        FileNotFoundError,
        match=r"train one into it: python scripts/train.py --out .*empty_dir",
    ):
        load_agent(empty)


def test_load_corrupt_zip_names_path(tmp_path: Path) -> None:
    bad = tmp_path / "garbage.zip"
    bad.write_bytes(b"\x00\x01not a zip at all\xff" * 50)
    with pytest.raises(ValueError, match=r"garbage\.zip.*not a zip"):
        load_agent(bad)


def test_load_zip_without_model_names_path(
    tmp_path: Path, trained: dict[str, Path]
) -> None:
    # A real zip archive that is not an SB3 checkpoint (its "data" entry is garbage).
    bad = tmp_path / "fake.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("data", "{ this is not json")
    (tmp_path / "metadata.json").write_text(json.dumps({"algo": "ppo"}))
    with pytest.raises(ValueError, match=r"fake\.zip"):
        load_agent(bad)


def test_load_truncated_checkpoint(tmp_path: Path, trained: dict[str, Path]) -> None:
    data = (trained["ppo"] / "best_model.zip").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "best_model.zip").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=r"cut.*best_model\.zip"):
        load_agent(cut)


def test_load_checks_observation_shape(trained: dict[str, Path]) -> None:
    env6 = gym.make("EHA-v0", history_length=6)
    assert env6.observation_space.shape == (13,)
    with pytest.raises(ValueError, match=r"\(9,\).*\(13,\)"):
        load_agent(trained["ppo"], env=env6)


def test_load_checks_observation_shape_trained_on_other_history(tmp_path: Path) -> None:
    """Train on history_length=4 via make_env/make_model, load against history 6."""
    from baselines.rl import save_agent

    venv = make_env("EHA-v0", seed=0, n_envs=1, history_length=4)
    hp = merge_hyperparameters(
        default_hyperparameters("ppo"), {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
    )
    model = make_model("ppo", venv, seed=0, hyperparameters=hp)
    save_agent(model, venv, tmp_path / "h4")
    load_agent(tmp_path / "h4", env=gym.make("EHA-v0", history_length=4))
    with pytest.raises(ValueError, match=r"h4.*shape"):
        load_agent(tmp_path / "h4", env=gym.make("EHA-v0", history_length=6))


# ----------------------------------------------------------- normalisation path
def _manual_normalise(directory: Path, obs: np.ndarray) -> np.ndarray:
    with np.load(directory / "obs_statistics.npz", allow_pickle=False) as data:
        mean, var = data["mean"], data["var"]
    # The statistics moved away from the identity, so the check can fail.
    assert np.max(np.abs(mean)) > 1e-3 and np.max(np.abs(var - 1.0)) > 1e-3
    return np.clip((obs - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(np.float32)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_predict_equals_model_on_manually_normalised_obs(
    trained: dict[str, Path], algo: str
) -> None:
    env = gym.make("EHA-v0")
    agent = load_agent(trained[algo], env=env)
    obs, _ = env.reset(seed=0)
    ctrl = FixedPolePlacementController(env=env)  # drive the env somewhere non-trivial
    for _ in range(60):
        a_agent, _ = agent.predict(obs)
        a_model, _ = agent.model.predict(
            _manual_normalise(trained[algo], obs), deterministic=True
        )
        np.testing.assert_array_equal(a_agent, a_model)
        action, _ = ctrl.predict(obs)
        obs, *_ = env.step(action.astype(np.float32))


def test_recurrent_predict_carries_state_and_honours_episode_start(
    trained: dict[str, Path],
) -> None:
    directory = trained["recurrent_ppo"]
    env = gym.make("EHA-v0")
    agent = load_agent(directory, env=env)
    ctrl = FixedPolePlacementController(env=env)
    obs, _ = env.reset(seed=0)
    s_agent = s_model = None
    start = np.array([True])
    first = None
    for k in range(40):
        a1, s_agent = agent.predict(obs, state=s_agent, episode_start=start)
        a2, s_model = agent.model.predict(
            _manual_normalise(directory, obs),
            state=s_model,
            episode_start=start,
            deterministic=True,
        )
        np.testing.assert_array_equal(a1, a2)
        assert s_agent is not None and len(s_agent) == 2
        if k == 0:
            first = (obs.copy(), a1.copy())
        start = np.array([False])
        action, _ = ctrl.predict(obs)
        obs, *_ = env.step(action.astype(np.float32))
    assert first is not None
    # The carried state matters: the same first observation with the late state...
    a_late, _ = agent.predict(first[0], state=s_agent, episode_start=np.array([False]))
    # ...while episode_start=True resets it to the zero state of state=None.
    a_reset, _ = agent.predict(first[0], state=s_agent, episode_start=np.array([True]))
    np.testing.assert_array_equal(a_reset, first[1])
    assert not np.array_equal(a_late, first[1])


def test_agent_normalisation_with_known_statistics() -> None:
    venv = make_env("EHA-v0", seed=0, n_envs=1)
    model = make_model(
        "td3", venv, seed=0, hyperparameters=default_hyperparameters("td3")
    )
    mean = np.linspace(-0.5, 0.5, 9)
    var = np.linspace(0.01, 4.0, 9)
    venv.obs_rms.mean = mean.copy()
    venv.obs_rms.var = var.copy()
    agent = Agent(model, venv)
    obs = np.array([5.0, 0.2, -0.3, 9.0, -9.0, 0.1, 0.0, 1.0, -1.0])
    expected = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10, 10).astype(np.float32)
    np.testing.assert_allclose(agent.normalize_observation(obs), expected, rtol=1e-6)
    # (5 + 0.5) / 0.1 = 55: clipped to VecNormalize's clip_obs.
    assert agent.normalize_observation(obs)[0] == pytest.approx(10.0)
    with pytest.raises(ValueError, match=r"shape \(9,\).*got \(8,\)"):
        agent.predict(obs[:8])
    with pytest.raises(ValueError, match="finite"):
        agent.predict(np.full(9, np.nan))
    batch, _ = agent.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 1)


# ------------------------------------------------------------------ factories
def test_unknown_algo_in_factories() -> None:
    venv = make_env("EHA-v0", seed=0, n_envs=1)
    with pytest.raises(ValueError, match=r"'a3c'.*ppo.*sac.*td3.*recurrent_ppo"):
        make_model("a3c", venv)
    with pytest.raises(ValueError, match="'a3c'"):
        default_hyperparameters("a3c")
    with pytest.raises(ValueError, match=r"unknown hyperparameter.*'n_step'"):
        make_model("ppo", venv, hyperparameters={"n_step": 64})
    with pytest.raises(ValueError, match="'swish'"):
        make_model(
            "ppo", venv, hyperparameters={"policy_kwargs": {"activation_fn": "swish"}}
        )


def test_make_env_unknown_id_and_normalisation() -> None:
    with pytest.raises(ValueError, match="'EHA-v9'"):
        make_env("EHA-v9")
    venv = make_env("EHA-Random-v0", seed=5, n_envs=3, history_length=6)
    assert venv.num_envs == 3 and venv.observation_space.shape == (13,)
    assert venv.norm_obs and not venv.norm_reward
    raw = make_env("EHA-v0", seed=0, n_envs=2, normalize=False)
    assert not hasattr(raw, "obs_rms")


@pytest.mark.parametrize("algo", ALGOS)
def test_default_hyperparameters_are_json_and_build(algo: str) -> None:
    hp = default_hyperparameters(algo)
    assert json.loads(json.dumps(hp)) == hp
    assert 0.95 <= hp["gamma"] <= 0.98
    hp = default_hyperparameters(algo)
    hp["gamma"] = 0.5  # a fresh dict every call
    assert default_hyperparameters(algo)["gamma"] != 0.5


def test_merge_hyperparameters() -> None:
    base = {"a": 1, "policy_kwargs": {"net_arch": [64, 64], "log_std_init": -1.0}}
    out = merge_hyperparameters(
        base, {"a": None, "b": 2, "policy_kwargs": {"net_arch": [8]}}
    )
    assert out == {"b": 2, "policy_kwargs": {"net_arch": [8], "log_std_init": -1.0}}
    assert base["policy_kwargs"]["net_arch"] == [64, 64]


def test_training_env_passes_the_env_reward_through() -> None:
    # No reward wrapper: the VecEnv's rewards are the env's own (scaled) rewards.
    venv = make_env("EHA-v0", seed=3, n_envs=1, normalize=False)
    env = gym.make("EHA-v0")
    venv.seed(3)
    venv.reset()
    env.reset(seed=3)
    a = np.array([[0.8]], dtype=np.float32)
    for _ in range(60):
        _, r, done, infos = venv.step(a)
        _, r_env, term, trunc, info = env.step(a[0])
        assert r[0] == pytest.approx(r_env, rel=1e-6)  # float32 storage
        assert infos[0]["cost"] == info["cost"]
        if done[0]:
            assert term
            break


# ------------------------------------------------------------ shipped models
#: One folder per training seed: models/<algo>_<env>/seed<k>/.
SHIPPED = sorted(p for p in MODELS.glob("*_eha_*/seed*") if p.is_dir())


@pytest.mark.skipif(not SHIPPED, reason="no checkpoints under models/")
@pytest.mark.parametrize("directory", SHIPPED, ids=lambda p: p.parent.name + p.name)
def test_shipped_checkpoint_loads_and_acts(directory: Path) -> None:
    meta = json.loads((directory / "metadata.json").read_text())
    group = f"{meta['algo']}_{meta['env_id'].lower().replace('-', '_')}"
    for _, value in sorted(meta["env_kwargs"].items()):  # the learned oracle's
        group += f"_{value}"  # notification level, "parameters"
    assert (directory.parent.name, directory.name) == (group, f"seed{meta['seed']}")
    # A sweep's export (the scaled reward), or a first-release run (its wrapper).
    assert ("sweep_command" in meta and meta["reward"] == "scaled") or (
        "sweep_command" not in meta and meta["reward_scale"] == 10
    )
    size = sum(f.stat().st_size for f in directory.iterdir())
    assert size < 1_000_000
    env = gym.make(meta["env_id"], **meta["env_kwargs"])
    agent = load_agent(directory, env=env)
    obs, _ = env.reset(seed=0)
    action, state = agent.predict(obs, episode_start=np.array([True]))
    assert action.shape == (1,) and -1.0 <= float(action[0]) <= 1.0
    assert (state is not None) == agent.recurrent


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED, reason="no checkpoints under models/")
@pytest.mark.parametrize("directory", SHIPPED, ids=lambda p: p.parent.name + p.name)
def test_shipped_checkpoint_reproduces_validation_cost(directory: Path) -> None:
    meta = json.loads((directory / "metadata.json").read_text())
    env = gym.make(meta["env_id"], **meta["env_kwargs"])
    agent = load_agent(directory, env=env)
    # The recorded validation episodes (older checkpoints: seeds, the env's own
    # reference).
    from baselines.rl.episodes import Episode

    recorded = meta.get("validation_episodes") or [
        {"seed": s} for s in meta["eval_seeds"]
    ]
    episodes = [Episode.from_dict(e) for e in recorded]
    costs = [rollout(env, agent, seed=e.seed, options=e.options).cost for e in episodes]
    # Torch's last bits differ between CPUs: a relative 1e-6.
    assert float(np.mean(costs)) == pytest.approx(meta["best_eval_cost_mean"], rel=1e-6)


# ------------------------------------------------------- layout and statistics
def test_hyperparameters_import_without_torch() -> None:
    code = (
        "import sys; from baselines.rl import ALGOS, default_hyperparameters; "
        "default_hyperparameters('sac'); print(ALGOS, 'torch' in sys.modules)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT
    )
    assert proc.stdout.strip().endswith("False"), proc.stdout + proc.stderr


def _sb3_checkpoint(directory: Path) -> None:
    """A checkpoint as SB3 and rl-zoo3 write it: the zip and vecnormalize.pkl only."""
    venv = make_env("EHA-v0", seed=1, n_envs=2, **TINY_ENV)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(150):  # move the running statistics away from the identity
        venv.step(rng.uniform(-0.3, 0.3, (2, 1)).astype(np.float32))
    model = make_model("td3", venv, seed=0)
    directory.mkdir()
    model.save(directory / "best_model.zip")
    venv.save(str(directory / "vecnormalize.pkl"))


def test_sb3_checkpoint_with_vecnormalize_loads(tmp_path: Path) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    folder = tmp_path / "zoo"
    _sb3_checkpoint(folder)
    agent = load_agent(folder, env=gym.make("EHA-v0", **TINY_ENV))
    # The policy sees what SB3's own VecNormalize gives it (a second path).
    vn = VecNormalize.load(
        str(folder / "vecnormalize.pkl"),
        DummyVecEnv([lambda: gym.make("EHA-v0", **TINY_ENV)]),
    )
    obs = np.random.default_rng(1).normal(0.2, 0.3, (32, 9))
    a_agent, _ = agent.predict(obs)
    a_sb3, _ = agent.model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(a_agent, a_sb3)
    (folder / "vecnormalize.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match=r"cannot read .*vecnormalize\.pkl"):
        load_agent(folder)


def test_written_vecnormalize_normalises_as_the_statistics(trained) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from baselines.rl import ObservationStatistics

    folder = trained["ppo"]
    stats = ObservationStatistics.load(folder / "obs_statistics.npz")
    vn = VecNormalize.load(
        str(folder / "vecnormalize.pkl"),
        DummyVecEnv([lambda: gym.make("EHA-v0", **TINY_ENV)]),
    )
    obs = np.random.default_rng(2).normal(
        stats.mean, 3 * np.sqrt(stats.var) + 1, (64, 9)
    )
    np.testing.assert_array_equal(vn.normalize_obs(obs), stats.normalize(obs))
    assert not vn.norm_reward


def test_model_card_rows_from_metadata(tmp_path: Path) -> None:
    from baselines.rl.checkpoints import model_card

    for k, costs in ((0, [10.0, 20.0]), (10, [1.0, 2.0]), (2, [])):
        (tmp_path / "ppo_x" / f"seed{k}").mkdir(parents=True)
        meta = {"algo": "ppo", "env_id": "EHA-v0", "timesteps": 1000 + k,
                "best_timesteps": 500, "best_eval_cost_mean": 12.5,
                "eval_seeds": [7, 9], "test_seeds": [0, 1], "test_costs": costs,
                "command": f"python scripts/train.py --seed {k}"}  # fmt: skip
        (tmp_path / "ppo_x" / f"seed{k}" / "metadata.json").write_text(json.dumps(meta))
    card = model_card(tmp_path / "ppo_x").splitlines()
    rows = [line for line in card if line.startswith("| seed")][1:]
    assert rows == [
        "| seed0 | 1000 | 500 | 12.5 (seeds 7, 9) | 15 (seeds 0-1) | - |",
        "| seed2 | 1002 | 500 | 12.5 (seeds 7, 9) | - | - |",
        "| seed10 | 1010 | 500 | 12.5 (seeds 7, 9) | 1.5 (seeds 0-1) | - |",
    ]
    # A sweep's export: the held-out set and the final checkpoint's cost.
    meta |= {"test_episodes": [{"seed": 0}, {"seed": 0, "reference": "square"}],
             "test_costs": [4.0, 6.0], "final_test_costs": [8.0, 12.0]}  # fmt: skip
    (tmp_path / "ppo_x" / "seed2" / "metadata.json").write_text(json.dumps(meta))
    card = model_card(tmp_path / "ppo_x").splitlines()
    assert (
        "| seed2 | 1002 | 500 | 12.5 (seeds 7, 9) | 5 (2 held-out episodes) | 10 |"
        in card
    )
    assert "python scripts/train.py --seed 10" in card
    with pytest.raises(FileNotFoundError, match="no metadata.json"):
        model_card(tmp_path)


def test_agent_folder_names_its_seed_folders() -> None:
    with pytest.raises(
        FileNotFoundError, match=r"10 training seeds \(seed0, seed1,.*ppo_eha_v0.seed0"
    ):
        load_agent(MODELS / "ppo_eha_v0")


def test_missing_statistics_are_refused(tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("best_model.zip", "metadata.json"):
        (bare / name).write_bytes((MODELS / "ppo_eha_v0/seed0" / name).read_bytes())
    with pytest.raises(
        FileNotFoundError,
        match=r"bare.*neither obs_statistics\.npz nor vecnormalize\.pkl",
    ):
        load_agent(bare)
    # Explicitly unnormalised (a model trained on raw observations) loads.
    assert load_agent(bare, unnormalized=True).statistics is None
    (bare / "obs_statistics.npz").write_bytes(b"PK\x03\x04 broken")
    with pytest.raises(ValueError, match=r"obs_statistics\.npz"):
        load_agent(bare)


def test_shipped_ppo_cost_needs_its_statistics() -> None:
    """Regression pin: the sweep's recorded test cost, to 1e-6 relative (torch and BLAS
    differ in the last bits between CPUs); far worse without statistics."""
    env = gym.make("EHA-v0")
    folder = MODELS / "ppo_eha_v0" / "seed0"
    meta = json.loads((folder / "metadata.json").read_text())
    agent = load_agent(folder, env=env)
    assert meta["test_seeds"][0] == 0
    pinned = meta["test_costs"][0]
    assert rollout(env, agent, seed=0).cost == pytest.approx(pinned, rel=1e-6)
    raw = Agent(agent.model, None)  # the policy fed raw observations
    assert rollout(env, raw, seed=0).cost > 3 * meta["test_costs"][0]
    # Plain SB3: PPO.load of the zip and VecNormalize.load of the pickle beside it.
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model = PPO.load(folder / "best_model.zip")
    venv = VecNormalize.load(
        str(folder / "vecnormalize.pkl"), DummyVecEnv([lambda: env])
    )
    venv.training = False
    venv.seed(0)
    obs, cost, done = venv.reset(), 0.0, False
    while not done:
        obs, _, dones, infos = venv.step(model.predict(obs, deterministic=True)[0])
        cost, done = cost + infos[0]["cost"], bool(dones[0])
    assert cost == pytest.approx(pinned, rel=1e-6)
    for d in SHIPPED:
        assert (d / "vecnormalize.pkl").is_file(), d


def test_observation_statistics_bad_values() -> None:
    from baselines.rl import ObservationStatistics

    with pytest.raises(ValueError, match=r"\(3,\) and \(2,\)"):
        ObservationStatistics(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="var must be >= 0"):
        ObservationStatistics(np.zeros(2), np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="clip_obs must be positive"):
        ObservationStatistics(np.zeros(2), np.ones(2), clip_obs=0.0)


# ------------------------------------------------------------ training library
def test_train_library_function(tmp_path: Path) -> None:
    from baselines.rl.training import TrainConfig, train, train_command

    config = TrainConfig(
        algo="ppo",
        env_id="EHA-v0",
        out=tmp_path / "lib",
        timesteps=256,
        seed=3,
        env_kwargs=TINY_ENV,
        hyperparameters=TINY_HPARAMS["ppo"],
        eval_freq=128,
        eval_episodes=1,
    )
    lines: list[str] = []
    result = train(config, log=lines.append)
    assert result.directory == tmp_path / "lib"
    meta = json.loads((tmp_path / "lib" / "metadata.json").read_text())
    assert meta == result.metadata and meta["status"] == "done"
    assert meta["command"] == train_command(config)
    assert "--hparams" in meta["command"] and "--eval-freq 128" in meta["command"]
    # One log line per evaluation, at 128 and 256 steps.
    assert [e["timesteps"] for e in meta["evaluations"]] == [128, 256]
    assert len(lines) == 2 and "eval cost" in lines[0]
    assert result.best_cost == min(e["mean_cost"] for e in meta["evaluations"])


class _Interrupt(Exception):
    pass


@pytest.mark.parametrize("algo", ["ppo", "td3"])
def test_an_interrupted_training_continues_from_its_last_evaluation(
    tmp_path: Path, algo: str
) -> None:
    from stable_baselines3 import PPO, TD3

    from baselines.rl.training import RESUME_DIR, TrainConfig, train

    config = TrainConfig(algo=algo, out=tmp_path / "run", timesteps=384, seed=3,
                         env_kwargs=TINY_ENV, hyperparameters=TINY_HPARAMS[algo],
                         eval_freq=128, eval_episodes=1)  # fmt: skip
    lines: list[str] = []

    def stop_at_the_second(line: str) -> None:
        lines.append(line)
        if len(lines) == 2:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        train(config, log=stop_at_the_second)
    state_dir = tmp_path / "run" / RESUME_DIR
    state = json.loads((state_dir / "state.json").read_text())
    assert state["num_timesteps"] == 256
    # The saved model carries its step count, and TD3 its transitions: 255, as SB3
    # stores a step's transition after calling the callback on it.
    saved = {"ppo": PPO, "td3": TD3}[algo].load(state_dir / "model.zip")
    assert saved.num_timesteps == 256
    if algo == "td3":
        saved.load_replay_buffer(state_dir / "replay_buffer.pkl")
        assert saved.replay_buffer.size() == 255

    meta = train(config, resume=True).metadata
    assert meta["resumed_at"] == [256]
    assert meta["evaluations"][:2] == state["history"]
    assert [e["timesteps"] for e in meta["evaluations"]][:2] == [128, 256]
    assert meta["trained_timesteps"] >= 384
    assert meta["best_eval_cost_mean"] == min(
        e["mean_cost"] for e in meta["evaluations"]
    )
    assert not state_dir.exists()  # removed when the run is done

    # Another config does not continue this run's state: it starts afresh.
    with pytest.raises(_Interrupt):
        lines.clear()
        train(config, log=stop_at_the_second)
    other = dataclasses.replace(config, seed=4)
    assert train(other, resume=True).metadata["resumed_at"] == []


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"eval_episodes": 0}, r"eval_episodes must lie in \[1, 100\], got 0"),
        ({"timesteps": 0}, "timesteps must be positive, got 0"),
        ({"hyperparameters": {"n_step": 64}}, r"unknown hyperparameter.*'n_step'"),
        ({"algo": "a3c"}, "'a3c'"),
        ({"env_id": "EHA-v9"}, "'EHA-v9'"),
    ],
)
def test_train_config_bad_values_write_nothing(
    tmp_path: Path, change: dict, message: str
) -> None:
    from baselines.rl.training import TrainConfig, train

    config = TrainConfig(**{"out": tmp_path / "x", "timesteps": 256, **change})
    with pytest.raises(ValueError, match=message):
        train(config)
    assert not (tmp_path / "x").exists()


def test_train_script_bad_hyperparameter_exits_naming_it(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, str(TRAIN), "--timesteps", "10", "--out", str(tmp_path / "x"),
         "--hparams", '{"n_step": 64}'],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "'n_step'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()


# ---------------------------------------------------------------- tensorboard
def test_train_script_writes_tensorboard_scalars(tmp_path: Path) -> None:
    pytest.importorskip("tensorboard", reason="the rl extra installs tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import (
        EventAccumulator,
    )

    proc = subprocess.run(
        _train_cmd("ppo", tmp_path / "run", "--no-progress", "--tensorboard",
                   str(tmp_path / "tb")),
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    (run_dir,) = [p for p in (tmp_path / "tb").iterdir() if p.is_dir()]
    events = EventAccumulator(str(run_dir))
    events.Reload()
    tags = events.Tags()["scalars"]
    assert "eval/mean_cost" in tags and "train/value_loss" in tags
    meta = json.loads((tmp_path / "run" / "metadata.json").read_text())
    logged = [e.value for e in events.Scalars("eval/mean_cost")]
    history = [e["mean_cost"] for e in meta["evaluations"]]
    # The first evaluation (128 steps) is dumped with the first update's statistics.
    assert logged and logged[0] == pytest.approx(history[0], rel=1e-6)


def test_tensorboard_missing_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from baselines.rl.training import TrainConfig

    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import -> ImportError
    config = TrainConfig(out=tmp_path / "x", tensorboard_log=str(tmp_path / "tb"))
    with pytest.raises(ValueError, match=r"TensorBoard logging needs tensorboard"):
        config.check()


# ---------------------------------------------------------------- SB3 defaults
def test_sb3_defaults_script_trains_evaluates_and_records(tmp_path: Path) -> None:
    # A2C (n_steps 5): a smoke-size run of the check that SB3's defaults learn from
    # the env's reward; the fixed controller's cost on seed 0 is the paper's 711.75.
    import importlib

    mod = importlib.import_module("scripts.sb3_defaults")
    out = tmp_path / "out"
    argv = [
        "--algo",
        "a2c",
        "--timesteps",
        "50",
        "--eval-seeds",
        "1",
        "--out",
        str(out),
    ]
    assert mod.main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["timesteps"] == 50 and result["eval_seeds"] == [0]
    assert result["fixed_costs"][0] == pytest.approx(711.75, abs=0.01)
    assert result["costs"][0] > 0 and "commit" in result
    with pytest.raises(SystemExit):
        mod.main(["--timesteps", "0", "--out", str(out)])


@pytest.mark.parametrize("algo", ["ppo", "recurrent_ppo", "sac"])
def test_plain_sb3_load_acts_as_load_agent(algo: str, trained: dict[str, Path]) -> None:
    """SB3's own load opens the zip; on normalised inputs it acts as load_agent."""
    from baselines.rl.factories import algo_class

    folder = trained[algo]
    agent = load_agent(folder)
    obs = np.random.default_rng(0).normal(0.0, 1.0, (4, *agent.observation_shape))
    start = np.ones(4, dtype=bool)
    before, _ = agent.predict(obs, episode_start=start)
    plain = algo_class(algo).load(folder / "best_model.zip")
    norm = agent.normalize_observation(obs)
    a_plain, _ = plain.predict(norm, episode_start=start, deterministic=True)
    np.testing.assert_array_equal(a_plain, before)
