"""All registrations in one place, with string entry points and the time limit."""

from __future__ import annotations

MAX_EPISODE_STEPS = 1000
"""100 s at the default 10 Hz policy frequency: long enough to search the row and park."""

TPCAP_MAX_EPISODE_STEPS = 3000
"""300 s at 10 Hz for a TPCAP case: its paths run to tens of metres and a dozen gear shifts."""

TPCAP_ENV_ID = "autopark/TPCAP-v0"
"""The TPCAP cases as scenes; ``gym.make`` needs ``config={"case_file": PATH}``."""

_ENVS = {
    "autopark/ParallelParking-v0": ({"kind": "parallel"}, MAX_EPISODE_STEPS),
    "autopark/PerpendicularParking-v0": ({"kind": "perpendicular"}, MAX_EPISODE_STEPS),
    "autopark/Parking-v0": ({"kind": "random"}, MAX_EPISODE_STEPS),
    TPCAP_ENV_ID: ({"kind": "tpcap"}, TPCAP_MAX_EPISODE_STEPS),
}


def register_envs() -> tuple[str, ...]:
    """Register every autopark env with Gymnasium (once); return their ids."""
    from gymnasium.envs.registration import register, registry

    for env_id, (kwargs, max_steps) in _ENVS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="autopark_env.env:ParkingEnv",
                max_episode_steps=max_steps,
                kwargs=dict(kwargs),
            )
    return tuple(_ENVS)
