"""stable-baselines3 agents on the eha-gym environments (needs the ``rl`` extra).

The package is split by concern:

- :mod:`~baselines.rl.hyperparameters`: algorithm names, defaults, seed sets (plain
  data, no torch);
- :mod:`~baselines.rl.factories`: :func:`make_env` (training VecEnv) and
  :func:`make_model`;
- :mod:`~baselines.rl.agent`: :class:`Agent` (a model acting on raw observations)
  and :class:`ObservationStatistics` (the normalisation as plain arrays);
- :mod:`~baselines.rl.checkpoints`: :func:`save_agent`, :func:`load_agent`,
  :func:`write_vecnormalize`;
- :mod:`~baselines.rl.training`: :func:`train` (periodic evaluation on held-out
  seeds, best-model selection, run metadata);
- :mod:`~baselines.rl.zoo`: the defaults as rl-zoo3 hyperparameter files
  (``baselines/rl/hyperparams/*.yml``);
- :mod:`~baselines.rl.sweeps`: training sweeps over seeds, algorithms and scenarios
  on the serial/process/Ray backends.

The public names of hyperparameters, episodes, factories, agent, checkpoints and
training (their ``__all__``) are importable from ``baselines.rl`` itself; the
submodules are imported on first use, so ``from baselines.rl import ALGOS`` does not
import torch.

The pieces fit together as follows::

    env = make_env("EHA-v0", seed=0, n_envs=8)  # VecEnv (+ VecNormalize)
    model = make_model("ppo", env, seed=0)  # default hyperparameters
    model.learn(300_000)
    save_agent(model, env, "runs/my_ppo")  # best_model.zip, obs_statistics.npz
    agent = load_agent("runs/my_ppo", env=gym.make("EHA-v0"))
    rollout(gym.make("EHA-v0"), agent, seed=0).cost  # raw observations in

Seeds: training env ``i`` of run seed ``s`` is seeded with
``TRAIN_SEED_OFFSET + 1000 s + i`` at its first reset (later episodes continue its
generator); the periodic evaluation of training uses the episodes of
:func:`validation_episodes` (seeds ``VALIDATION_SEEDS``, and on a fixed-schedule env
such as EHA-v0 other references, since there every seed gives the same episode); the
sweeps test on :func:`held_out_episodes` (the benchmark's episode 0 first). No
validation episode is a test episode.

Examples
--------
>>> import gymnasium as gym
>>> from baselines.rl import load_agent
>>> from baselines.evaluation import rollout
>>> env = gym.make("EHA-v0")
>>> agent = load_agent("models/ppo_eha_v0/seed0", env=env)  # doctest: +SKIP
>>> rollout(env, agent, seed=0).cost  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING, Any

#: The submodules whose ``__all__`` names this package re-exports, torch-free first.
_MODULES = (
    "hyperparameters",
    "episodes",
    "factories",
    "agent",
    "checkpoints",
    "training",
)

if TYPE_CHECKING:
    from baselines.rl.agent import *  # noqa: F403
    from baselines.rl.checkpoints import *  # noqa: F403
    from baselines.rl.episodes import *  # noqa: F403
    from baselines.rl.factories import *  # noqa: F403
    from baselines.rl.hyperparameters import *  # noqa: F403
    from baselines.rl.training import *  # noqa: F403


def _module(name: str) -> ModuleType:
    return importlib.import_module(f"baselines.rl.{name}")


def __getattr__(name: str) -> Any:
    """Import the submodule that defines ``name`` on first use (PEP 562)."""
    if name == "__all__":
        return sorted(n for m in _MODULES for n in _module(m).__all__)
    if not name.startswith("_"):
        for m in _MODULES:
            module = _module(m)
            if name in module.__all__:
                value = getattr(module, name)
                globals()[name] = value
                return value
    raise AttributeError(f"module 'baselines.rl' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The names of the module and every lazily re-exported one (dir(), autodoc)."""
    return sorted(set(globals()) | set(__getattr__("__all__")))
