"""All registrations in one place, with string entry points and the time limit."""

from __future__ import annotations

MAX_EPISODE_STEPS = 1000
"""100 s at the default 10 Hz policy frequency: long enough to search the row and park."""

_ENVS = {
    "autopark/ParallelParking-v0": {"kind": "parallel"},
    "autopark/PerpendicularParking-v0": {"kind": "perpendicular"},
    "autopark/Parking-v0": {"kind": "random"},
}


def register_envs() -> tuple[str, ...]:
    from gymnasium.envs.registration import register, registry

    for env_id, kwargs in _ENVS.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="autopark_env.env:ParkingEnv",
                max_episode_steps=MAX_EPISODE_STEPS,
                kwargs=dict(kwargs),
            )
    return tuple(_ENVS)
