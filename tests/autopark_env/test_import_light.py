"""Making and resetting an env loads none of the learning stack, nor the other packages.

Checked in a fresh interpreter: in the test process other tests may have imported anything.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("torch", "stable_baselines3", "sb3_contrib", "ray")
# DESIGN: autopark_env knows nothing of planners, controllers or agents.
DOWNSTREAM = ("planners", "controllers", "agents")

SCRIPT = """
import json, sys
import autopark_env, gymnasium as gym
env = gym.make("autopark/ParallelParking-v0")
env.reset(seed=0)
print(json.dumps(sorted({name.partition(".")[0] for name in sys.modules})))
"""


@pytest.fixture(scope="module")
def loaded() -> set[str]:
    """Top-level names in ``sys.modules`` after making and resetting an env."""
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, check=True
    )
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_env_does_not_import_the_learning_stack(loaded):
    offenders = sorted(loaded.intersection(HEAVY))
    assert not offenders, f"making and resetting an env imported {offenders}"


def test_env_does_not_import_planners_controllers_or_agents(loaded):
    offenders = sorted(loaded.intersection(DOWNSTREAM))
    assert not offenders, f"making and resetting an env imported {offenders}"
