"""stable-baselines3 ``VecEnv`` over the native ``EHAVectorEnv``.

SB3 trains on its own vector-env API: ``step_wait()`` returns ``(obs, rewards, dones,
infos)`` with ``infos`` a list of dicts, and a finished env is reset in the same step
with its last observation in ``infos[i]["terminal_observation"]``. This module adapts
the native batched env to that API without a Python loop over plants: the vector env
runs in Gymnasium's ``SAME_STEP`` autoreset mode and only the per-env info dicts are
built in Python. stable-baselines3 is imported here only.

Examples
--------
>>> from baselines.rl.sb3_vec_env import make_sb3_vec_env
>>> venv = make_sb3_vec_env("EHA-v0", n_envs=4, seed=0)
>>> obs = venv.reset()
>>> obs.shape
(4, 9)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from eha_gym.vector_env import EHAVectorEnv

__all__ = ["SB3VecEnvAdapter", "make_sb3_vec_env"]

_SCALAR_INFO = ("time", "reference", "position", "measured_position", "valve_voltage")


class SB3VecEnvAdapter(VecEnv):
    """A stable-baselines3 ``VecEnv`` backed by one :class:`EHAVectorEnv`.

    Parameters
    ----------
    vector_env : EHAVectorEnv
        The native vector env, built with ``autoreset_mode="same_step"`` (SB3 resets
        finished envs within the step). Wrappers around it are unwrapped.
    info_keys : bool
        Copy the env's scalar info (``time``, ``reference``, ``position``,
        ``measured_position``, ``valve_voltage``, ``saturated``, ``theta``) into every
        per-env info dict, as a ``DummyVecEnv`` of single envs would. False keeps only
        SB3's own keys, which is cheaper for thousands of envs.

    Raises
    ------
    ValueError
        If ``vector_env`` is not an :class:`EHAVectorEnv` in same-step autoreset mode.

    Notes
    -----
    Per step, ``dones = terminated | truncated``; for a finished env ``i``,
    ``infos[i]["terminal_observation"]`` is its last observation and
    ``infos[i]["TimeLimit.truncated"] = truncated and not terminated`` (SB3 uses it to
    bootstrap the value of a time-limited end). A seed set by :meth:`seed` seeds the
    vector env's generator at the next :meth:`reset`, then is forgotten.
    """

    def __init__(
        self,
        vector_env: EHAVectorEnv,
        info_keys: bool = True,
        reward_dtype: Any = np.float32,
    ) -> None:
        env = getattr(vector_env, "unwrapped", vector_env)
        if not isinstance(env, EHAVectorEnv):
            raise ValueError(
                f"vector_env must be an EHAVectorEnv, got {type(vector_env).__name__}"
            )
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                "vector_env must use autoreset_mode='same_step' (SB3 resets in the "
                f"finishing step), got {env.autoreset_mode}"
            )
        self.venv = env
        self.info_keys = bool(info_keys)
        # float32 as SB3's DummyVecEnv stores rewards; float64 lets a reward wrapper
        # above transform them first and round once, as a per-env wrapper would.
        self.reward_dtype = np.dtype(reward_dtype)
        self.render_mode = None
        self._actions: np.ndarray | None = None
        super().__init__(
            env.num_envs, env.single_observation_space, env.single_action_space
        )
        self.reset_infos = [{} for _ in range(self.num_envs)]

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        """Reset every env (with the seeds and options set before, if any)."""
        # SB3's seed(s) sets the seeds s, s + 1, ...: the vector env takes s.
        seed = self._seeds[0] if self._seeds else None
        options = self._options[0] if self._options and self._options[0] else None
        if any(o != self._options[0] for o in self._options):
            raise ValueError(
                "SB3VecEnvAdapter applies one options dict to every env, got "
                f"{self._options!r}"
            )
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = self._infos(info, None)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions, shape ``(num_envs, 1)`` (or ``(num_envs,)``)."""
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Step every env; finished ones are reset (SB3's auto-reset)."""
        actions = np.asarray(self._actions)
        if actions.shape == (self.num_envs,):
            actions = actions[:, None]
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        infos = self._infos(info, dones)
        if dones.any():
            final = info["final_obs"]
            for i in np.flatnonzero(dones).tolist():
                infos[i]["terminal_observation"] = final[i]
                infos[i]["TimeLimit.truncated"] = bool(
                    truncated[i] and not terminated[i]
                )
                fi = info["final_info"]
                if self.info_keys:
                    infos[i].update(self._one_info(fi, i))
                if "termination_reason" in fi and fi["_termination_reason"][i]:
                    infos[i]["termination_reason"] = fi["termination_reason"][i]
        return obs, reward.astype(self.reward_dtype), dones, infos

    def _one_info(self, info: dict[str, Any], i: int) -> dict[str, Any]:
        out: dict[str, Any] = {key: float(info[key][i]) for key in _SCALAR_INFO}
        out["saturated"] = bool(info["saturated"][i])
        out["theta"] = info["theta"][i].copy()
        return out

    def _infos(self, info: dict[str, Any], dones: np.ndarray | None) -> list[dict]:
        if not self.info_keys:
            return [{} for _ in range(self.num_envs)]
        # The info of a finished env is its final step's (SB3 convention); filled
        # in by step_wait. Others get this step's values.
        cols = [info[key].tolist() for key in _SCALAR_INFO]
        sat = info["saturated"].tolist()
        theta = info["theta"]
        out = []
        for i in range(self.num_envs):
            d = {key: col[i] for key, col in zip(_SCALAR_INFO, cols, strict=True)}
            d["saturated"] = sat[i]
            d["theta"] = theta[i]
            out.append(d)
        return out

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def _indices(self, indices: int | Iterable[int] | None) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """Return the vector env's attribute, once per requested env."""
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the vector env (shared by all envs)."""
        if indices is not None and sorted(self._indices(indices)) != list(
            range(self.num_envs)
        ):
            raise ValueError(
                f"set_attr({attr_name!r}) acts on all envs of a native vector env, "
                f"got indices {indices!r}"
            )
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: Any = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the vector env once; its result for each requested env."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: Any = None
    ) -> list[bool]:
        """Return False per env: the plants are not wrapped Gymnasium envs."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering in the vector env."""
        return [None for _ in range(self.num_envs)]


def make_sb3_vec_env(
    env_id: str = "EHA-v0",
    n_envs: int = 8,
    seed: int | None = None,
    monitor: bool = True,
    info_keys: bool = True,
    reward_dtype: Any = np.float32,
    **env_kwargs: Any,
) -> VecEnv:
    """Build an SB3 ``VecEnv`` of ``n_envs`` plants on the native vector env.

    Parameters
    ----------
    env_id : str
        A registered id with a ``vector_entry_point`` (``"EHA-v0"``,
        ``"EHA-Random-v0"``).
    n_envs : int
        Number of envs.
    seed : int, optional
        Seeds the vector env's generator at the first reset.
    monitor : bool
        Wrap in ``VecMonitor`` (episode returns and lengths for SB3's logger and
        ``evaluate_policy``).
    info_keys : bool
        See :class:`SB3VecEnvAdapter`.
    **env_kwargs
        Keyword arguments of :class:`~eha_gym.env.EHAEnv`.

    Returns
    -------
    VecEnv
        The adapter, in a ``VecMonitor`` when ``monitor``.
    """
    import eha_gym  # noqa: F401  (registers the ids)

    env = gym.make_vec(
        env_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode="same_step",
        **env_kwargs,
    )
    venv: VecEnv = SB3VecEnvAdapter(
        env,  # type: ignore[arg-type]
        info_keys=info_keys,
        reward_dtype=reward_dtype,
    )
    if seed is not None:
        venv.seed(seed)
    if monitor:
        venv = VecMonitor(venv)
    return venv
