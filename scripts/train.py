"""Train a stable-baselines3 agent on an eha-gym environment.

    python scripts/train.py --algo ppo --env EHA-v0 --timesteps 300000 --seed 0 \\
        --out models/ppo_eha_v0

Writes OUT/best_model.zip (the selected model: best by the mean cost on the
validation episodes, which are no test episode: on EHA-v0 other square waves and
random steps, on EHA-Random-v0 seeds 50000+; see baselines.rl.episodes),
OUT/obs_statistics.npz and OUT/vecnormalize.pkl (observation statistics at that
moment), OUT/metadata.json (algorithm, env, hyperparameters, budget, wall time,
versions, the validation episodes in full, evaluation history and the exact
command), and OUT/final/ (the model of the last step, in the same files). Load the
result with baselines.rl.load_agent(OUT) or baselines.rl.load_agent(OUT/final).
While it trains, OUT/resume/ holds the state of the last evaluation: the same
command with --resume (and the same --out) continues an interrupted run from it.
The training itself is baselines.rl.training.train; this script only maps a
command line onto its TrainConfig.
"""

from __future__ import annotations

import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[1]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))

from baselines import cli  # noqa: E402
from baselines.rl.hyperparameters import Algo  # noqa: E402  (no torch)


@dataclass
class Args:
    """Arguments of the training script (one docstring per field, as cleanrl)."""

    algo: Algo = "ppo"
    """algorithm"""
    env: str = "EHA-v0"
    """environment id (EHA-v0: the paper's scenario; EHA-Random-v0: random change)"""
    timesteps: int | None = None
    """training budget in env steps (default: the matched budget of every algorithm,
    baselines.rl.MATCHED_TIMESTEPS = 300k)"""
    seed: int = 0
    """run seed: torch/numpy/action space, and the training envs' seeds"""
    out: str | None = None
    """output directory (default runs/<env>__<algo>__<seed>__<unix time>)"""
    n_envs: int | None = None
    """number of parallel training envs (default: the algorithm's hyperparameters)"""
    eval_freq: int | None = None
    """evaluate every this many env steps (default: timesteps / 15, at least 1000)"""
    eval_episodes: int = 5
    """validation episodes per evaluation (baselines.rl.validation_episodes)"""
    tensorboard: str | None = None
    """TensorBoard log directory (needs the tensorboard package: the rl extra)"""
    progress: bool = True
    """show SB3's progress bar (needs tqdm and rich)"""
    hparams: str | None = None
    """hyperparameter overrides: a JSON object or the path of a JSON file"""
    env_kwargs: str | None = None
    """keyword arguments of gym.make: a JSON object, e.g. '{"history_length": 6}'"""
    torch_threads: int = 1
    """torch CPU threads (1 is fastest for these tiny networks)"""
    verbose: int = 0
    """SB3 verbosity (0: quiet, 1: training statistics)"""
    resume: bool = False
    """continue an interrupted run of the same arguments in OUT from its last
    evaluation (OUT/resume/); without it, the run starts afresh"""


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, train, and write the checkpoint directory."""
    parser = cli.Parser(Args, prog="train.py", description=__doc__)
    args = parser.parse(argv)
    from baselines.rl.training import TrainConfig, make_eval_env, train

    out = args.out or f"runs/{args.env}__{args.algo}__{args.seed}__{int(time.time())}"
    same = ("algo", "timesteps", "seed", "n_envs", "eval_freq", "eval_episodes",
            "torch_threads", "verbose")  # fmt: skip
    try:
        config = TrainConfig(
            env_id=args.env,
            out=out,
            env_kwargs=cli.json_object_arg(args.env_kwargs, "env-kwargs"),
            hyperparameters=cli.json_object_arg(args.hparams, "hparams"),
            tensorboard_log=args.tensorboard,
            progress_bar=args.progress,
            **{k: getattr(args, k) for k in same},
        )
        config.check()
        make_eval_env(config).close()
    except ValueError as e:
        parser.error(str(e))
    argv_used = sys.argv[1:] if argv is None else argv
    quiet = args.progress and not args.verbose
    result = train(
        config,
        command="python scripts/train.py " + shlex.join(argv_used),
        log=None if quiet else lambda line: print(line, flush=True),
        resume=args.resume,
    )
    m = result.metadata
    print(
        f"{args.algo} on {args.env}: {m['trained_timesteps']} steps in "
        f"{m['wall_time_s']:.1f} s; best eval cost {m['best_eval_cost_mean']:.2f} "
        f"+- {m['best_eval_cost_std']:.2f} at {m['best_timesteps']} steps -> {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
