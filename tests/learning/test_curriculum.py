"""The training curriculum: levels, their env config, advancing by measured success."""

from __future__ import annotations

import csv
import math
import types

import pytest

from agents.learning.curriculum import LADDER, Curriculum, CurriculumLevel, level_overrides
from autopark_env.config import EnvConfig


def test_the_last_level_is_the_envs_default_task():
    base = EnvConfig()
    strict = EnvConfig.from_dict(level_overrides(base, LADDER[-1]))
    assert strict == base
    loose = EnvConfig.from_dict(level_overrides(base, LADDER[0]))
    assert loose.success_position_m == 1.0 and loose.slot_tolerance_m == 1.0
    lo, hi = base.scene.near_longitudinal_offset
    assert loose.scene.near_longitudinal_offset == (lo * 0.25, hi * 0.25)
    assert loose.scene.near_yaw_offset_deg == pytest.approx(base.scene.near_yaw_offset_deg / 4)
    # Every level is looser than the next.
    for a, b in zip(LADDER, LADDER[1:], strict=False):
        assert a.position_m > b.position_m and a.heading_deg > b.heading_deg


class _Envs:
    """Records what the callback asks of the training envs."""

    def __init__(self):
        self.calls = []

    def env_method(self, name, *args):
        self.calls.append((name, *args))


class _Logger:
    def record(self, *a):
        pass


def _callback(tmp_path, **kwargs):
    cb = Curriculum(EnvConfig(), tmp_path, **kwargs)
    envs = _Envs()
    cb.model = types.SimpleNamespace(get_env=lambda: envs, logger=_Logger())
    cb.num_timesteps = 0
    return cb


def _episodes(cb, outcomes, steps_each=10):
    for ok in outcomes:
        cb.num_timesteps += steps_each
        cb.locals = {"dones": [True], "infos": [{"is_success": ok}]}
        cb._on_step()


def test_advances_when_the_window_reaches_the_rate_and_stops_at_the_last_level(tmp_path):
    cb = _callback(tmp_path, window=4, advance_at=0.75)
    cb._on_training_start()
    assert cb.training_env.calls[-1][1]["success_position_m"] == LADDER[0].position_m
    _episodes(cb, [True, True, False, False])  # 50 %: stay
    assert cb.level == 0
    _episodes(cb, [True, True])  # the last four: F F T T -> 50 %
    assert cb.level == 0
    _episodes(cb, [True])  # F T T T -> 75 %: advance, the window starts again
    assert cb.level == 1
    assert cb.training_env.calls[-1] == ("reconfigure", level_overrides(EnvConfig(), LADDER[1]))
    _episodes(cb, [True] * 3)  # a window of 3 is not full yet
    assert cb.level == 1
    _episodes(cb, [True] * 20)
    assert cb.level == len(LADDER) - 1  # and no further
    with open(tmp_path / "curriculum.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["level"]) for r in rows] == list(range(len(LADDER)))
    assert math.isnan(float(rows[0]["success_rate"])) and float(rows[1]["success_rate"]) == 0.75
    assert int(rows[1]["episodes"]) == 7 and int(rows[1]["timesteps"]) == 70


def test_bad_curriculum_settings_are_value_errors(tmp_path):
    with pytest.raises(ValueError, match="window"):
        Curriculum(EnvConfig(), tmp_path, window=0)
    with pytest.raises(ValueError, match="advance_at"):
        Curriculum(EnvConfig(), tmp_path, advance_at=1.5)
    with pytest.raises(ValueError, match="start_offsets"):
        level_overrides(EnvConfig(), CurriculumLevel(1.0, 10.0, 1.0, 2.0))


def test_the_training_envs_take_a_level_at_their_next_reset():
    from agents.learning.envs import make_vec_env

    envs = make_vec_env(
        "autopark/ParallelParking-v0", {"start": "near"}, 1, seed=0, monitor_dir=None
    )
    try:
        base = envs.get_attr("config")[0]
        envs.env_method("reconfigure", level_overrides(base, LADDER[0]))
        assert envs.get_attr("config")[0].success_position_m == 0.2  # not before a reset
        envs.reset()
        config = envs.get_attr("config")[0]
        assert config.success_position_m == 1.0 and config.slot_tolerance_m == 1.0
        assert config.scene.near_yaw_offset_deg == pytest.approx(base.scene.near_yaw_offset_deg / 4)
        # The reward's success follows: 0.5 m off, standing, is parked at level 0.
        env = envs.envs[0].unwrapped
        obs, info = env.reset(seed=3)
        goal = obs["desired_goal"]
        off = goal.copy()
        off[0] += 0.05  # 0.5 m along x (goal vectors are in tens of metres)
        assert env.compute_reward(off, goal, {**info, "speed": 0.0}) > 0.0
    finally:
        envs.close()


def test_reconfigure_refuses_what_it_cannot_change():
    from autopark_env.env import ParkingEnv

    env = ParkingEnv({"kind": "parallel"})
    with pytest.raises(ValueError, match="cannot change \\['vehicle'\\]"):
        env.reconfigure({"vehicle": "tpcap"})
    with pytest.raises(ValueError, match="success_position_m"):
        env.reconfigure({"success_position_m": -1.0})
    with pytest.raises(ValueError, match="scene key"):
        env.reconfigure({"scene": {"no_such_key": 1}})


def test_with_a_curriculum_the_best_model_is_chosen_at_its_last_level_only(tmp_path, monkeypatch):
    import agents.learning.rl as rl

    rates = iter([0.9, 0.4, 0.6, 0.5])  # the evaluations' success rates, in order
    saved = []
    monkeypatch.setattr(rl, "SB3Agent", lambda model: None)
    monkeypatch.setattr(rl, "evaluate", lambda *a, **k: [])
    monkeypatch.setattr(
        rl,
        "summarize",
        lambda records, include_series: {
            "success_rate": next(rates),
            "collision_rate": 0.0,
            "final_position_error_m": {"median": 0.1},
        },
    )
    monkeypatch.setattr(rl, "save_model", lambda model, path: saved.append(model.num_timesteps))
    ladder = _callback(tmp_path, window=1, advance_at=1.0)
    evaluation = rl.PeriodicEvaluation(
        tmp_path, "autopark/ParallelParking-v0", {}, [1], freq=10,
        selectable=lambda: ladder.at_last_level,
    )  # fmt: skip
    model = types.SimpleNamespace(num_timesteps=0, logger=_Logger())
    evaluation.model = model
    evaluation._on_training_start()
    ladder._on_training_start()
    for step in (10, 20, 30, 40):
        if step == 30:  # the curriculum reaches its last level before the third evaluation
            _episodes(ladder, [True] * (len(LADDER) - 1))
            assert ladder.at_last_level
        model.num_timesteps = evaluation.num_timesteps = step
        evaluation._on_step()
    # 0.9 at step 10 is the best rate, but on a looser level: not a candidate.
    assert saved == [30]
    with open(tmp_path / "eval_curve.csv") as f:
        assert [float(r["success_rate"]) for r in csv.DictReader(f)] == [0.9, 0.4, 0.6, 0.5]
