"""The record counts the slots an agent took, and those that were not the scene's free slot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.evaluation.records import EpisodeRecord, summarize, wrong_slots
from agents.evaluation.runner import run_episode
from autopark_env.scene import Slot


class _Taker:
    """Stands still and says it took the slots it is given."""

    def __init__(self, slots):
        self.slots_taken = slots

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, dtype=np.float32), state


def test_the_record_counts_the_slots_taken_outside_the_scene_slot():
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)

    env_id, seed = "autopark/ParallelParking-v0", 4
    env = gym.make(env_id)
    env.reset(seed=seed)
    true = env.unwrapped.scene.slot
    env.close()
    # The slot itself, a gap two slot lengths further along the row, and a slot that spans
    # the free one and the car ahead of it (a car hidden from afar).
    beyond = Slot(true.x + 2 * true.length, true.y, 0.0, 5.0, 2.0, "parallel")
    spanning = Slot(true.x + 2.5, true.y, 0.0, true.length + 5.0, true.depth, "parallel")
    agent = _Taker([true, beyond, spanning])
    record = run_episode(env_id, {}, agent, seed, max_steps=2)
    assert record.slots_taken[0] == pytest.approx(
        [true.x, true.y, true.yaw, true.length, true.depth]
    )
    assert len(record.slots_taken) == 3
    assert record.wrong_slots_taken == 2


def test_an_agent_that_takes_no_slot_counts_none():
    record = run_episode("autopark/ParallelParking-v0", {}, "random", 0, max_steps=2)
    assert record.slots_taken is None and record.wrong_slots_taken is None


def test_wrong_slots_and_their_total():
    true = Slot(1.0, 1.0, 0.0, 2.0, 2.0, "parallel")
    measured = Slot(1.05, 0.95, 0.01, 2.1, 1.9, "parallel")  # the same, measured
    beside = Slot(3.0, 1.0, 0.0, 1.0, 1.0, "parallel")
    spanning = Slot(2.0, 1.0, 0.0, 4.0, 2.0, "parallel")  # half of it is the neighbour
    across = Slot(1.0, 4.0, 0.0, 2.0, 2.0, "parallel")  # another row
    assert wrong_slots([], true) == 0
    assert wrong_slots([true, measured], true) == 0
    assert wrong_slots([beside, spanning, across, [1.0, 1.0, 0.0, 2.0, 2.0]], true) == 3

    def record(wrong):
        nan = math.nan
        return EpisodeRecord(
            "a", "e", 0, "parallel", nan, nan, nan, True, False, False, False, nan, nan, nan,
            nan, nan, 0, nan, nan, 1, 0.1, 0.1, [], slots_taken=None if wrong is None else [],
            wrong_slots_taken=wrong,
        )  # fmt: skip

    assert summarize([record(0), record(1), record(None)])["wrong_slots_taken"] == 1
    assert summarize([record(None)])["wrong_slots_taken"] is None
    # A record written before the field existed reads back as not counted.
    old = record(0).to_dict()
    del old["slots_taken"], old["wrong_slots_taken"]
    assert EpisodeRecord.from_dict(old).wrong_slots_taken is None
