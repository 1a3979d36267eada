"""The scenarios of the benchmark and of the RL sweeps: name -> env.

:data:`SCENARIOS` maps a name to an env id and its keyword arguments;
:func:`make_env` builds the env (a fault scenario wraps the paper's env in its
fault of :data:`eha_gym.faults.FAULTS`).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "FAULT_SCENARIOS",
    "MPC_PREVIEW",
    "NOISE_STD",
    "NONLINEAR_SCENARIOS",
    "SCENARIOS",
    "check_scenario",
    "make_env",
]

#: Realistic displacement-sensor noise of the "noise" scenario [m] (50 um std, about
#: the resolution of a wire/draw-wire sensor with a 12-bit reading over 150 mm).
NOISE_STD = 5e-5

#: name -> (env id, env kwargs). Every controller sees the same episodes (same seeds).
SCENARIOS: dict[str, tuple[str, dict[str, Any]]] = {
    "paper": ("EHA-v0", {}),
    "printed": ("EHA-v0", {"model_set": "printed"}),
    "random": ("EHA-Random-v0", {}),
    "noise": ("EHA-v0", {"measurement_noise_std": NOISE_STD}),
    "physical_v1": ("EHA-Physical-v1", {}),
    # EHA-Random-v0's episodes (the same seeds give the same plants, references and
    # noise) with the parameters in force appended to the observation (NS-Gym's
    # "parameters" level): an agent trained here is the learned oracle.
    "random_parameters": ("EHA-Random-v0", {"notification": "parameters"}),
}

#: Fault scenarios: the paper scenario under one default fault of
#: :data:`eha_gym.faults.FAULTS`. Their cost ratio is against the clean episode's
#: optimum (the bound of the fault-free plant and reference).
FAULT_SCENARIOS = {
    f"fault_{name}": name
    for name in ("dropout", "stuck", "spikes", "offset", "dead_zone", "valve_limit")
}
for _name in FAULT_SCENARIOS:
    SCENARIOS[_name] = ("EHA-v0", {})

#: Scenarios whose plant is nonlinear: no clairvoyant QP bound, no oracle MPC; the
#: fixed and self-tuning controllers start from a model identified offline.
NONLINEAR_SCENARIOS = frozenset({"physical_v1"})


#: Preview given to ``oracle_mpc_preview`` (its env sees r(k+1..k+10); the plant,
#: reference and cost are the same episode as everyone else's). ``oracle_mpc`` sees
#: what every other controller sees (no preview): step k is scored on r(k+1), which a
#: causal controller without preview cannot know at a reference step, so its cost is
#: the practical floor for the other controllers.
MPC_PREVIEW = 10


def check_scenario(scenario: str) -> tuple[str, dict[str, Any]]:
    """The env id and keyword arguments of a scenario; ValueError naming the known."""
    if scenario not in SCENARIOS:
        raise ValueError(
            f"unknown scenario {scenario!r}; expected one of {sorted(SCENARIOS)}"
        )
    return SCENARIOS[scenario]


def make_env(scenario: str, *, mpc: bool = False) -> Any:
    """The env of a scenario (with a reference preview for the oracle MPC)."""
    import gymnasium as gym

    import eha_gym  # noqa: F401

    env_id, kwargs = check_scenario(scenario)
    kwargs = dict(kwargs)
    if mpc:
        kwargs["preview_length"] = MPC_PREVIEW
    env = gym.make(env_id, **kwargs)
    if scenario in FAULT_SCENARIOS:
        from eha_gym.faults import FAULTS

        env = FAULTS[FAULT_SCENARIOS[scenario]](env)
    return env
