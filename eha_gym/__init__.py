"""eha-gym: Gymnasium environments of an electro-hydraulic actuator position loop.

Importing the package registers the environment ids:

- ``EHA-v0``: the paper's scenario (ARX H, then H' from t = 25 s, the middle of the
  50 s episode; ``change_time`` defaults to ``duration / 2``).
- ``EHA-Random-v0``: a randomised change of A and of B's gain at a random time.
- ``EHA-Physical-v1``: the rig with a catalogue NG6 valve, cavitation, relief valves,
  end-stop contact, faults and drifts (:mod:`eha_gym.core.hydraulics`); the supply
  pressure drops from 40 to 25 bar at t = 25 s, sensor noise on.
"""

from gymnasium.envs.registration import register

from eha_gym.core.config import EnvConfig, UnknownKeywordError
from eha_gym.core.models import (
    ARXModel,
    ModelSchedule,
    RandomChangeSampler,
    paper_models,
    paper_schedule,
)
from eha_gym.core.references import make_reference
from eha_gym.env import EHAEnv, ObservationLayout, RewardWeights

__version__ = "0.1.0"

__all__ = [
    "EHAEnv",
    "EnvConfig",
    "UnknownKeywordError",
    "ObservationLayout",
    "RewardWeights",
    "ARXModel",
    "ModelSchedule",
    "RandomChangeSampler",
    "paper_models",
    "paper_schedule",
    "make_reference",
    "ENV_IDS",
]

# No ``max_episode_steps``: the env truncates itself after ``duration`` (1000 steps by
# default), so ``gym.make("EHA-v0", duration=100.0)`` runs 2000 steps; a registered
# TimeLimit would cut every episode at 1000 whatever the duration. No OrderEnforcing
# wrapper either: EHAEnv raises gym.error.ResetNeeded itself for a step or a render
# before reset (and for a step after the end), so the wrapper only cost time.

#: Every id this package registers.
ENV_IDS = ("EHA-v0", "EHA-Random-v0", "EHA-Physical-v1")

register(
    id="EHA-v0",
    entry_point="eha_gym.env:EHAEnv",
    vector_entry_point="eha_gym.vector_env:EHAVectorEnv",
    order_enforce=False,
)
register(
    id="EHA-Random-v0",
    entry_point="eha_gym.env:EHAEnv",
    vector_entry_point="eha_gym.vector_env:EHAVectorEnv",
    order_enforce=False,
    kwargs={"schedule": "random"},
)
register(
    id="EHA-Physical-v1",
    entry_point="eha_gym.env:EHAEnv",
    vector_entry_point="eha_gym.physical_vector_env:HydraulicVectorEnv",
    order_enforce=False,
    kwargs={
        "plant": "physical",
        # Square wave about mid-stroke (the rod rests at 75 mm), and the displacement
        # sensor's noise (50 um).
        "reference_kwargs": {"low": 0.055, "high": 0.095},
        "measurement_noise_std": 5e-5,
    },
)
