"""The :class:`Agent`: a trained SB3 model acting on raw observations.

The observation normalisation of training is held as plain arrays
(:class:`ObservationStatistics`), saved as ``obs_statistics.npz`` beside the model:
``numpy.load(..., allow_pickle=False)`` reads it without running code, unlike SB3's
``vecnormalize.pkl``.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from baselines.rl.factories import algo_of
from baselines.rl.hyperparameters import ALGO_LABELS

__all__ = ["Agent", "ObservationStatistics"]

#: Version of the statistics file layout.
_STATS_FORMAT = 1


@dataclass(frozen=True)
class ObservationStatistics:
    """``VecNormalize``'s observation transform as plain arrays.

    The policy sees ``clip((o - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` in
    float32, the very operations of ``VecNormalize.normalize_obs``.

    Parameters
    ----------
    mean, var : ndarray, shape (n_obs,)
        Running mean and variance of the observation (float64).
    count : float
        Number of observations the statistics were computed from.
    epsilon : float
        Added to the variance (``VecNormalize``'s ``epsilon``).
    clip_obs : float
        Bound of the normalised observation (> 0).

    Raises
    ------
    ValueError
        If the shapes differ, a value is not finite, a variance is negative or
        ``clip_obs`` is not positive.
    """

    mean: np.ndarray
    var: np.ndarray
    count: float = 0.0
    epsilon: float = 1e-8
    clip_obs: float = 10.0

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=np.float64)
        var = np.asarray(self.var, dtype=np.float64)
        if mean.ndim != 1 or var.shape != mean.shape:
            raise ValueError(
                f"mean and var must be 1-D arrays of one shape, got {mean.shape} and "
                f"{var.shape}"
            )
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var))):
            raise ValueError("mean and var must be finite")
        if np.any(var < 0):
            raise ValueError(f"var must be >= 0, got {var.tolist()}")
        if not self.clip_obs > 0:
            raise ValueError(f"clip_obs must be positive, got {self.clip_obs!r}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "var", var)

    @classmethod
    def from_vecnormalize(cls, vecnormalize: VecNormalize) -> ObservationStatistics:
        """Copy the observation statistics of a ``VecNormalize`` (now, not later)."""
        rms: Any = vecnormalize.obs_rms
        return cls(
            mean=np.array(rms.mean, dtype=np.float64),
            var=np.array(rms.var, dtype=np.float64),
            count=float(rms.count),
            epsilon=float(vecnormalize.epsilon),
            clip_obs=float(vecnormalize.clip_obs),
        )

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """The observation as the policy saw it in training (float32, same shape)."""
        obs = np.asarray(observation, dtype=np.float64)
        z = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def save(self, path: str | Path) -> Path:
        """Write the statistics as an ``.npz`` of plain arrays (no pickle)."""
        path = Path(path)
        with open(path, "wb") as f:
            np.savez(
                f,
                format_version=np.int64(_STATS_FORMAT),
                mean=self.mean,
                var=self.var,
                count=np.float64(self.count),
                epsilon=np.float64(self.epsilon),
                clip_obs=np.float64(self.clip_obs),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> ObservationStatistics:
        """Read a file written by :meth:`save` (``allow_pickle=False``).

        Raises
        ------
        ValueError
            If the file is not such an archive (the message names it).
        """
        try:
            with np.load(path, allow_pickle=False) as data:
                version = int(data["format_version"])
                if version != _STATS_FORMAT:
                    raise ValueError(f"format_version {version}, expected 1")
                mean, var = data["mean"], data["var"]
                count, epsilon, clip_obs = (
                    float(data[k]) for k in ("count", "epsilon", "clip_obs")
                )
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise ValueError(
                f"cannot read observation statistics {str(path)!r}: "
                f"{type(e).__name__}: {e}"
            ) from e
        return cls(mean, var, count, epsilon, clip_obs)


class Agent:
    """A trained SB3 model with its observation statistics, acting on raw observations.

    ``predict`` has SB3's signature, so :func:`baselines.evaluation.rollout` and SB3's
    ``evaluate_policy`` score an agent exactly like the scripted controllers.

    Parameters
    ----------
    model : BaseAlgorithm
        The policy.
    statistics : ObservationStatistics or VecNormalize, optional
        The training normalisation (a ``VecNormalize`` is copied now, never
        updated here). None: observations are passed unchanged.
    name : str, optional
        Display name (default the algorithm's, e.g. ``"PPO"``).
    metadata : dict, optional
        The checkpoint's metadata.
    path : Path, optional
        Where the model was loaded from.

    Raises
    ------
    ValueError
        If the statistics' shape is not the model's observation shape.

    Notes
    -----
    For RecurrentPPO the LSTM state lives in the caller's hands, as in SB3: pass the
    returned ``state`` back on the next call and ``episode_start=[True]`` on the
    first step of an episode (``state=None`` is a zero state). :meth:`reset` is
    therefore a no-op, kept for the controllers' protocol.
    """

    def __init__(
        self,
        model: BaseAlgorithm,
        statistics: ObservationStatistics | VecNormalize | None = None,
        *,
        name: str | None = None,
        metadata: dict[str, Any] | None = None,
        path: Path | None = None,
    ) -> None:
        self.model = model
        self.algo = algo_of(model)
        if isinstance(statistics, VecNormalize):
            norm = statistics.norm_obs
            statistics = ObservationStatistics.from_vecnormalize(statistics)
            statistics = statistics if norm else None
        self.statistics: ObservationStatistics | None = statistics
        self.metadata = dict(metadata or {})
        self.path = path
        self.name = name or ALGO_LABELS[self.algo]
        shape = model.observation_space.shape
        if shape is None:
            raise ValueError("the model's observation space has no shape")
        self.observation_shape: tuple[int, ...] = tuple(shape)
        self._rowwise = False  # see exact_rows
        if statistics is not None and statistics.mean.shape != self.observation_shape:
            raise ValueError(
                f"observation statistics of shape {statistics.mean.shape} do not "
                f"match the model's observation shape {self.observation_shape}"
                + (f" in {path}" if path is not None else "")
            )

    @property
    def recurrent(self) -> bool:
        """Whether the policy carries an LSTM state."""
        return self.algo == "recurrent_ppo"

    def __repr__(self) -> str:
        where = f", path={str(self.path)!r}" if self.path is not None else ""
        return f"Agent(name={self.name!r}, algo={self.algo!r}{where})"

    def reset(self) -> None:
        """No-op: the recurrent state travels through ``predict``'s ``state``."""

    def check_env(self, env: Any) -> None:
        """Raise ValueError unless ``env``'s observation and action shapes fit.

        ``env`` is anything with ``observation_space`` and ``action_space`` (an env,
        a VecEnv); the message names the checkpoint, both shapes and the env.
        """
        where = str(self.path) if self.path is not None else self.name
        env_obs = tuple(env.observation_space.shape or ())
        env_name = getattr(getattr(env, "spec", None), "id", None) or type(env).__name__
        if self.observation_shape != env_obs:
            raise ValueError(
                f"checkpoint {where!r} expects observations of shape "
                f"{self.observation_shape}, but the env {env_name} gives shape "
                f"{env_obs} (different history_length or preview_length?)"
            )
        act_shape = tuple(self.model.action_space.shape or ())
        env_act = tuple(env.action_space.shape or ())
        if act_shape != env_act:
            raise ValueError(
                f"checkpoint {where!r} acts with shape {act_shape}, but the env "
                f"{env_name} takes actions of shape {env_act}"
            )

    def exact_rows(self) -> Agent:
        """From now on, row ``i`` of a batch is the action of observation ``i`` alone.

        To the bit, with its own state: the policy's Linear and LSTM layers run a
        batch row by row (see :func:`_rowwise_layers`), so episodes stepped together
        give the single episodes' rows (the benchmark's batches). Changes the model
        in place and keeps it in evaluation mode: for an agent that evaluates, never
        one whose model still trains.
        Returns the agent.
        """
        if not self._rowwise:
            policy = self.model.policy
            _rowwise_layers(policy)
            # SB3's predict sets evaluation mode on every call (a walk over the
            # modules); set it once and keep it.
            policy.set_training_mode(False)
            policy.set_training_mode = lambda mode: None  # type: ignore[method-assign]
            self._rowwise = True
        return self

    def normalize_observation(self, observation: np.ndarray) -> np.ndarray:
        """Return the observation as the policy saw it in training (float32)."""
        if self.statistics is None:
            return np.asarray(observation, dtype=np.float64).astype(np.float32)
        return self.statistics.normalize(observation)

    def predict(
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's signature: ``(action, state)`` from a raw observation.

        Parameters
        ----------
        observation : ndarray, shape (n_obs,) or (n_envs, n_obs)
            Raw (un-normalised) observation(s) of the env.
        state : tuple of ndarray, optional
            The LSTM state returned by the previous call (RecurrentPPO only).
        episode_start : ndarray of bool, shape (n_envs,), optional
            True where an episode starts (resets the LSTM state there).
        deterministic : bool
            The policy's mean action (default) or a sample.

        Returns
        -------
        action : ndarray, shape (1,) or (n_envs, 1)
            In the env's [-1, 1] units (a batch as SB3 computes it, unless
            :meth:`exact_rows` was called).
        state : tuple of ndarray or None
            The next LSTM state (None for feed-forward policies).

        Raises
        ------
        ValueError
            If the observation's shape is not the model's or it is not finite.
        """
        obs = np.asarray(observation, dtype=np.float64)
        n = self.observation_shape
        if obs.shape != n and obs.shape[1:] != n:
            raise ValueError(
                f"observation must have shape {n} or (n_envs, "
                f"{', '.join(map(str, n))}), got {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError(f"observation must be finite, got {obs.tolist()}")
        if episode_start is not None:
            episode_start = np.asarray(episode_start, dtype=bool).reshape(-1)
        action, next_state = self.model.predict(
            self.normalize_observation(obs),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
        return np.asarray(action), (next_state if self.recurrent else None)


def _rowwise_layers(policy: Any) -> None:
    """Make a policy's Linear and LSTM layers compute each row of a batch alone.

    Torch's matrix products round differently for a batch of one (a matrix-vector
    kernel) than for a batch (a matrix-matrix one), in the last bit of float32, and a
    closed loop that is chaotic (a bang-bang agent on the paper's open-loop unstable
    H') turns that into another episode. Here row ``i`` of a batch gets the action of
    observation ``i`` alone, to the bit:

    - a Linear layer of several outputs runs one batched product of 1-row matrices
      (``baddbmm``: the matrix-vector product of each row, as ``F.linear`` of a
      batch of one); a layer of one output (the action heads) runs row by row, and a
      batch of one calls the layer as before;
    - a one-layer LSTM steps its cell in torch's own operations (the gate products as
      above, then the gates' sigmoid and tanh), for every batch size, a batch of one
      included: the single episodes' actions are those of this cell, not of the
      fused CPU kernel (oneDNN), whose rounding depends on the batch.

    Applied once, in place (the agent evaluates; it does not train).
    """
    import torch
    from torch.nn.functional import linear as linear_

    def rows_product(x: Any, weight: Any, bias: Any) -> Any:
        """``F.linear`` of each row of ``x`` (B, K) alone, in one call."""
        n = x.shape[0]
        return torch.baddbmm(
            bias.expand(n, 1, -1), x.unsqueeze(1), weight.t().expand(n, -1, -1)
        ).squeeze(1)

    def linear(layer: Any) -> Any:
        forward = layer.forward

        def rows(x: Any) -> Any:
            if x.dim() != 2 or x.shape[0] <= 1:
                return forward(x)
            w, b = layer.weight, layer.bias  # Linear.forward is linear(x, w, b)
            if layer.out_features > 1 and b is not None:
                return rows_product(x, w, b)
            return torch.cat([linear_(r[None].clone(), w, b) for r in x])

        return rows

    def lstm(layer: Any) -> Any:
        forward = layer.forward
        w_ih, w_hh = layer.weight_ih_l0, layer.weight_hh_l0
        b_ih, b_hh = layer.bias_ih_l0, layer.bias_hh_l0

        def cell(x: Any, hx: Any = None) -> Any:
            if x.dim() != 3 or hx is None:
                return forward(x, hx)
            h, c = hx[0][0], hx[1][0]
            out = []
            for x_t in x:  # (time, batch, features): one step at a time
                gates = rows_product(h, w_hh, b_hh) + rows_product(x_t, w_ih, b_ih)
                i, f, g, o = gates.chunk(4, 1)
                c = f.sigmoid() * c + i.sigmoid() * g.tanh()
                h = o.sigmoid() * c.tanh()
                out.append(h)
            return torch.stack(out), (h[None], c[None])

        return cell

    # Each layer's forward replaced on the instance (mypy: method-assign, on purpose).
    for module in policy.modules():
        if isinstance(module, torch.nn.Linear):
            module.forward = linear(module)  # type: ignore[method-assign]
        elif isinstance(module, torch.nn.LSTM):
            simple = module.num_layers == 1 and module.bias and not module.proj_size
            if not simple or module.batch_first or module.bidirectional:
                raise ValueError(f"exact rows need a one-layer LSTM, got {module}")
            module.forward = lstm(module)  # type: ignore[method-assign]
