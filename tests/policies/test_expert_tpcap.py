"""The expert on a known map: a small TPCAP case the test writes, driven closed loop."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluation.runner import REALISTIC_IMPERFECTIONS, run_episode
from agents.policies.expert import ExpertAgent, ExpertConfig

ROOT = Path(__file__).resolve().parents[2]
TPCAP = "autopark/TPCAP-v0"
# evaluate.py's imperfections, with ground-truth perception (the expert has the case's map).
IMPERFECT = {"perception": "ground_truth", **REALISTIC_IMPERFECTIONS}
# A bay 2.6 m wide between two blocks (the car is 1.94 m wide), a wall across the aisle;
# the goal is reversed into the bay, the car starts in the aisle heading past it.
BLOCKS = [
    [(-5.0, -6.5), (-1.3, -6.5), (-1.3, -1.0), (-5.0, -1.0)],
    [(1.3, -6.5), (5.0, -6.5), (5.0, -1.0), (1.3, -1.0)],
    [(-12.0, 6.5), (12.0, 6.5), (12.0, 7.5), (-12.0, 7.5)],
]
START, GOAL = (-9.0, 2.5, 0.0), (0.0, -4.8, math.pi / 2)


def _write(tmp_path) -> str:
    values = [*START, *GOAL, len(BLOCKS), *(len(b) for b in BLOCKS)]
    for block in BLOCKS:
        for x, y in block:
            values += [x, y]
    path = tmp_path / "Bay.csv"
    path.write_text(",".join(str(v) for v in values) + "\n")
    return str(path)


def test_the_expert_has_the_map_and_asks_for_no_scans(tmp_path):
    agent = ExpertAgent({"case_file": _write(tmp_path)}, planner="hybrid_astar")
    assert agent.env_overrides == {
        "perception": "ground_truth",
        "expose_scan": "none",
        "action_mode": "pedals",
    }
    assert agent.phase == "plan"
    world = agent.setup.known_map
    np.testing.assert_allclose(world.goal, GOAL)
    assert len(world.obstacles) == 3
    # Elsewhere the expert searches, with its LiDAR.
    assert ExpertAgent({}).phase == "search" and ExpertAgent({}).setup.known_map is None


def test_the_expert_parks_a_small_case_under_the_imperfections(tmp_path):
    config = {"case_file": _write(tmp_path), **IMPERFECT}
    record = run_episode(TPCAP, config, "expert-hybrid-astar", seed=1000000)
    assert record.error is None
    assert record.success and not record.collision
    assert record.final_position_error_m <= 0.20 and record.final_heading_error_deg <= 3.0
    assert record.gear_shifts >= 1  # forward past the bay, then reversed in
    assert record.max_tracking_error_m < 0.15
    assert 5.0 < record.time_to_park_s < 120.0


def test_no_clearance_left_is_a_failure_standing_not_a_collision(tmp_path):
    # Clearances the bay cannot give: no plan, the car holds the brake where it starts.
    config = {"case_file": _write(tmp_path), **IMPERFECT}
    agent = ExpertAgent(
        config,
        planner="hybrid_astar",
        config=ExpertConfig(
            map_clearances=(0.5,), map_shuffle=None, plan_attempts=1, map_planner_time_s=1.0
        ),
    )
    record = run_episode(TPCAP, config, agent, seed=0, max_steps=20)
    assert not record.success and not record.collision
    assert agent.phase == "failed" and "no path" in agent.last_error
    assert record.path_length_m < 0.05


@pytest.mark.parametrize("bad", [(), (0.1, -0.1)])
def test_bad_map_clearances_raise(bad):
    with pytest.raises(ValueError, match="map_clearances"):
        ExpertConfig(map_clearances=bad)


@pytest.mark.parametrize("bad", [(0.02,), (0.02, -0.01), "wide", (0.02, math.nan)])
def test_bad_map_shuffle_raises(bad):
    with pytest.raises(ValueError, match="map_shuffle"):
        ExpertConfig(map_shuffle=bad)


def _write_tight_slot(tmp_path) -> str:
    """The planner tests' slot of TPCAP case 7's kind (:func:`tight_slot`), as a case file."""
    from tests.planners.test_shuffle import tight_slot

    problem = tight_slot()
    values = [*problem.start, *problem.goal, len(problem.obstacles)]
    values += [len(b) for b in problem.obstacles]
    values += [float(v) for b in problem.obstacles for v in np.ravel(b)]
    path = tmp_path / "Tight.csv"
    path.write_text(",".join(repr(float(v)) for v in values) + "\n")
    return str(path)


def test_the_expert_shuffles_into_a_slot_half_a_metre_longer_than_the_car(tmp_path):
    # No clearance of map_clearances gives a path here; the shuffle does, and the car
    # drives it under the imperfections, replanning from wherever a move ends off its cusp.
    config = {"case_file": _write_tight_slot(tmp_path), **IMPERFECT}
    agent = ExpertAgent(config, planner="hybrid_astar")
    record = run_episode(TPCAP, config, agent, seed=1000000)
    assert record.error is None
    assert record.success and not record.collision, agent.events[-5:]
    assert agent.episode.drive.shuffling
    assert record.gear_shifts >= 8


def test_evaluate_runs_any_agent_on_a_case(tmp_path):
    out = tmp_path / "results.json"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "evaluate.py"),
            "--no-progress",
            "--agent",
            "random",
            "--env",
            TPCAP,
            "--perception",
            "ground_truth",
            "--env-config",
            f"case_file={_write(tmp_path)}",
            "--episodes",
            "1",
            "--max-steps",
            "15",
            "--workers",
            "1",
            "--json",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    (record,) = json.loads(out.read_text())["agents"]["random"]["episodes"]
    assert record["env_id"] == TPCAP and record["kind"] == "tpcap"
    assert record["steps"] == 15 and not record["collision"]
