"""agents/learning/dagger_runs.py merge: one DAgger data set from several runs' rows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.learning.dagger_runs import main, merge
from agents.learning.dataset import Transitions

OBS = 19  # EGO_SIZE + one rectangle row


def _run(path, rounds, episodes_per_round, tag, **hyper):
    """A run folder whose rows say where they came from: observation[0] = tag, [1] = row."""
    n_episodes = rounds * episodes_per_round
    n = 3 * n_episodes
    obs = np.zeros((n, OBS), np.float32)
    obs[:, 0], obs[:, 1] = tag, np.arange(n)
    episode_rounds = np.repeat(np.arange(rounds), episodes_per_round)
    data = Transitions(
        observations={
            "observation": obs,
            "achieved_goal": np.zeros((n, 4), np.float32),
            "desired_goal": np.zeros((n, 4), np.float32),
        },
        actions=np.column_stack([0.1 * np.repeat(episode_rounds, 3), np.full(n, -0.1)]),
        episode_ids=np.repeat(np.arange(n_episodes), 3),
        rounds=np.repeat(episode_rounds, 3),
    )
    path.mkdir()
    data.save(path / "data.npz")
    args = {"env": "autopark/ParallelParking-v0", "seed": 0}
    params = {"labeller_config": {"goal_position_m": 0.15}, **hyper}
    saved = {"env_config": {"start": "near"}, "hyperparams": params}
    (path / "args.json").write_text(json.dumps(args))
    (path / "hyperparams.json").write_text(json.dumps(saved))
    return path


def test_merge_keeps_the_first_run_and_only_the_rounds_each_other_run_drove(tmp_path):
    base = _run(tmp_path / "base", 3, 2, tag=1)  # rounds 0-2, 18 rows
    more = _run(tmp_path / "more", 4, 2, tag=2, loss="l1")  # round 0 + rounds 1-3, 18 rows
    scratch = _run(tmp_path / "scratch", 2, 1, tag=3)  # round 0 (the labeller's) + round 1
    out = tmp_path / "merged"
    report = merge([base, more, scratch], out)
    assert [(r["rows"], r["rounds"]) for r in report] == [(18, 3), (18, 3), (3, 1)]
    merged = Transitions.load(out / "data.npz")
    tags = merged.observations["observation"][:, 0]
    np.testing.assert_array_equal(tags, [1] * 18 + [2] * 18 + [3] * 3)
    # The second run's own rounds 1-3 (rows 6-23 of its file), the scratch run's round 1.
    np.testing.assert_array_equal(merged.observations["observation"][18:36, 1], np.arange(6, 24))
    np.testing.assert_array_equal(merged.observations["observation"][36:, 1], [3, 4, 5])
    np.testing.assert_allclose(merged.actions[18:36, 0], [0.1] * 6 + [0.2] * 6 + [0.3] * 6)
    assert merged.rounds.tolist() == [r for r in range(6) for _ in range(6)] + [6] * 3
    assert merged.episode_ids[18:].tolist() == [e for e in range(6, 13) for _ in range(3)]
    saved = json.loads((out / "hyperparams.json").read_text())
    assert saved == json.loads((base / "hyperparams.json").read_text())
    assert json.loads((out / "merge.json").read_text()) == report
    assert merged.first_rounds(3).observations["observation"].shape == (18, OBS)


def test_merge_refuses_runs_of_another_labeller_or_env(tmp_path):
    base = _run(tmp_path / "base", 2, 1, tag=1)
    other = _run(tmp_path / "other", 2, 1, tag=2, labeller_config={"goal_position_m": 0.12})
    with pytest.raises(ValueError, match="labeller_config"):
        merge([base, other], tmp_path / "out")
    with pytest.raises(ValueError, match="at least two"):
        merge([base], tmp_path / "out")
    with pytest.raises(ValueError, match="one of the merged runs"):
        merge([base, other], base)
    with pytest.raises(ValueError, match="no data.npz"):
        merge([base, tmp_path], tmp_path / "out")
    # The command line: the same merge, and a clear error for a missing --out.
    same = _run(tmp_path / "same", 2, 1, tag=3)
    assert main(["merge", str(base), str(same), "--out", str(tmp_path / "m")]) == 0
    assert len(Transitions.load(tmp_path / "m" / "data.npz")) == 6 + 3
    with pytest.raises(SystemExit):
        main(["merge", str(base), str(same)])
    with pytest.raises(SystemExit):
        main(["merge", str(base), str(other), "--out", str(tmp_path / "n")])
