"""SB3's default algorithm on a plain eha-gym env: does the env's reward teach it?

    python scripts/sb3_defaults.py --algo ppo --env EHA-v0 --timesteps 200000 --seed 0
    python scripts/sb3_defaults.py --timesteps 2048 --out /tmp/smoke   # smoke run

``PPO("MlpPolicy", gym.make(env))`` with every SB3 default, no wrapper, no
normalisation, no project hyperparameter: ``model.learn(timesteps)``, then the
deterministic policy's episode cost (summed ``info["cost"]``) on the evaluation seeds,
next to the fixed pole-placement controller's on the same episodes. Writes
OUT/result.json (costs, budget, wall time, provenance) and prints one line. Issue 14's
check: on EHA-v0 with 200k steps the default PPO must cost less than the fixed
controller.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from baselines import cli  # noqa: E402

#: SB3's algorithms with a default that runs on the env's Box action space.
Algo = Literal["ppo", "sac", "td3", "a2c"]


@dataclass
class Args:
    """Arguments of the SB3-defaults check."""

    algo: Algo = "ppo"
    """SB3 algorithm, every hyperparameter at SB3's default"""
    env: str = "EHA-v0"
    """environment id (gym.make(env) with no keyword and no wrapper)"""
    timesteps: int = 200_000
    """training budget [env steps]"""
    seed: int = 0
    """the model's seed (SB3's seed argument)"""
    eval_seeds: int = 5
    """evaluation episodes: reset seeds 0..eval_seeds-1"""
    torch_threads: int = 1
    """torch CPU threads"""
    out: str = "sb3_defaults_results"
    """output folder (result.json)"""


def evaluate(env_id: str, policy: object, seeds: range) -> list[float]:
    """Episode costs (summed ``info["cost"]``) of ``policy`` on ``seeds``."""
    import gymnasium as gym

    from baselines.evaluation import rollout

    env = gym.make(env_id)
    return [float(rollout(env, policy, seed=s).cost) for s in seeds]


def main(argv: list[str] | None = None) -> int:
    """Train SB3's default model, evaluate it and the fixed controller, write JSON."""
    parser = cli.Parser(Args, prog="sb3_defaults.py", description=__doc__)
    args = parser.parse(argv)
    if args.timesteps < 1 or args.eval_seeds < 1:
        parser.error(
            f"--timesteps and --eval-seeds must be >= 1, got {args.timesteps} and "
            f"{args.eval_seeds}"
        )
    out = cli.require_writable_dir(args.out)
    import gymnasium as gym
    import stable_baselines3
    import torch

    import eha_gym  # noqa: F401  (registers the ids)
    from baselines.control.fixed import FixedPolePlacementController
    from baselines.rl.factories import check_env_id

    try:
        check_env_id(args.env)
    except ValueError as e:
        parser.error(str(e))
    torch.set_num_threads(args.torch_threads)
    cls = getattr(stable_baselines3, args.algo.upper())
    t0 = time.perf_counter()
    model = cls("MlpPolicy", gym.make(args.env), seed=args.seed, device="cpu")
    model.learn(args.timesteps)
    wall = time.perf_counter() - t0
    seeds = range(args.eval_seeds)
    costs = evaluate(args.env, model, seeds)  # rollout: deterministic=True
    env = gym.make(args.env)
    fixed = evaluate(args.env, FixedPolePlacementController(env=env), seeds)
    result = {
        "algo": args.algo,
        "env_id": args.env,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "eval_seeds": list(seeds),
        "costs": costs,
        "median_cost": statistics.median(costs),
        "fixed_costs": fixed,
        "fixed_median_cost": statistics.median(fixed),
        "train_wall_s": round(wall, 1),
    } | cli.provenance(sys.argv[1:] if argv is None else argv)
    cli.atomic_write_json(out / "result.json", result, indent=2)
    verdict = (
        "below" if result["median_cost"] < result["fixed_median_cost"] else "above"
    )
    print(
        f"SB3 default {args.algo} on {args.env}, {args.timesteps} steps "
        f"({wall:.0f} s): median cost {result['median_cost']:.2f}, {verdict} the "
        f"fixed controller's {result['fixed_median_cost']:.2f} -> {out}/result.json"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
