"""Ray Tune search (ASHA) of a few hyperparameters before a training sweep.

Per (algorithm, scenario): the learning rate (log-uniform in [1e-4, 3e-3]), gamma
(0.95, 0.97, 0.99) and, for PPO and RecurrentPPO, ``n_steps`` (128, 256, 512), with
``samples`` trials on seed 0 under an ASHA scheduler (rungs at a quarter, a half and
all of the budget, halving each time, scored by the validation cost). Needs
``ray[tune]``; importing this module imports neither Ray nor torch.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from baselines import cli
from baselines.rl.sweeps import SweepSpec

__all__ = ["SEARCHED", "run_tune", "tune_space"]

#: The hyperparameters the search varies.
SEARCHED = ("learning_rate", "gamma", "n_steps")


def tune_space(algo: str) -> dict[str, Any]:
    """The search space of ``algo`` (Ray Tune distributions)."""
    from ray import tune

    space: dict[str, Any] = {
        "learning_rate": tune.loguniform(1e-4, 3e-3),
        "gamma": tune.choice([0.95, 0.97, 0.99]),
    }
    if algo in ("ppo", "recurrent_ppo"):
        space["n_steps"] = tune.choice([128, 256, 512])
    return space


def _trainable(config: dict[str, Any]) -> None:
    """One Tune trial: train in four chunks, report the validation cost after each."""
    import numpy as np
    import torch
    from ray import tune

    from baselines.common.scenarios import SCENARIOS, make_env
    from baselines.evaluation import rollout
    from baselines.rl.agent import Agent
    from baselines.rl.training import TrainConfig, build_run

    torch.set_num_threads(1)
    env_id, env_kwargs = SCENARIOS[config["scenario"]]
    searched = {k: config[k] for k in SEARCHED if k in config}
    run = TrainConfig(
        algo=config["algo"],
        env_id=env_id,
        env_kwargs=dict(env_kwargs),
        hyperparameters=json.loads(config["base_hparams"]) | searched,
        eval_episodes=config["val_episodes"],
    )
    env, model = build_run(run)
    val_env = make_env(config["scenario"])
    episodes = run.validation_episodes()
    total = int(config["timesteps"])
    for rung in range(1, 5):
        model.learn(total * rung // 4 - model.num_timesteps, reset_num_timesteps=False)
        agent = Agent(model, model.get_vec_normalize_env())
        cost = float(np.mean([
            rollout(val_env, agent, seed=e.seed, options=e.options).cost
            for e in episodes
        ]))  # fmt: skip
        tune.report({"val_cost": cost, "timesteps": int(model.num_timesteps)})
    env.close()


def _search(spec: SweepSpec, algo: str, scenario: str, samples: int, out: Path) -> Any:
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    space = tune_space(algo) | {
        "algo": algo,
        "scenario": scenario,
        "timesteps": spec.timesteps,
        "val_episodes": spec.val_episodes,
        "base_hparams": spec.hparams_json,
    }
    scheduler = ASHAScheduler(
        time_attr="timesteps",
        max_t=spec.timesteps,
        grace_period=max(1, spec.timesteps // 4),
        reduction_factor=2,
    )
    tuner = tune.Tuner(
        tune.with_resources(_trainable, {"cpu": 1}),
        param_space=space,
        tune_config=tune.TuneConfig(
            metric="val_cost", mode="min", scheduler=scheduler, num_samples=samples
        ),
        run_config=tune.RunConfig(
            name=f"{algo}_{scenario}",
            storage_path=str((out / "tune").resolve()),
            verbose=0,
        ),
    )
    return tuner.fit()


def run_tune(
    spec: SweepSpec, out: Path, samples: int, echo: Any = None
) -> dict[str, str]:
    """Search per (algorithm, scenario); write ``OUT/tune_best.json``.

    Ray must be initialised by the caller. Returns ``{"<algo>_<scenario>":
    overrides}`` (canonical JSON: ``spec.hparams`` plus the best values found), as
    :func:`baselines.rl.sweeps.build_jobs` takes them.
    """
    found: dict[str, str] = {}
    report: dict[str, Any] = {}
    for algo in spec.algos:
        for scenario in spec.scenarios:
            name = f"{algo}_{scenario}"
            results = _search(spec, algo, scenario, samples, out)
            best = results.get_best_result(metric="val_cost", mode="min", scope="all")
            config, metrics = best.config or {}, best.metrics or {}
            chosen = {k: config[k] for k in SEARCHED if k in config}
            trials = [results[i].metrics or {} for i in range(len(results))]
            found[name] = json.dumps(spec.hparams | chosen, sort_keys=True)
            report[name] = {
                "best": chosen,
                "best_val_cost": metrics.get("val_cost"),
                "trials": len(trials),
                # Reports per trial (4: ran the whole budget; fewer: ASHA stopped it).
                "reports": [m.get("training_iteration") for m in trials],
            }
            if echo is not None:
                cost = metrics.get("val_cost", math.nan)
                echo(f"tune {name}: best {chosen} (validation cost {cost:.4g}, "
                     f"{len(trials)} trials)")  # fmt: skip
    cli.atomic_write_json(out / "tune_best.json", report, indent=1)
    return found
