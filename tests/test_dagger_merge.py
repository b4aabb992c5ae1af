"""agents/dagger_merge.py: one DAgger data set from several runs' rows."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.dagger import DaggerData
from agents.dagger import main as dagger_main
from agents.dagger_merge import merge_runs

OBS = 19  # EGO_SIZE + one rectangle row


def _run(path, rounds, episodes_per_round, tag, init_data=None, init_rounds=None, **hyper):
    """A run folder whose rows say where they came from: observation[0] = tag, [1] = row."""
    data = DaggerData()
    row = 0
    for k in range(rounds):
        for _ in range(episodes_per_round):
            episode = data.n_episodes
            data.n_episodes += 1
            for _ in range(3):
                obs = np.zeros(OBS, np.float32)
                obs[0], obs[1] = tag, row
                data.observations["observation"].append(obs)
                data.observations["achieved_goal"].append(np.zeros(4, np.float32))
                data.observations["desired_goal"].append(np.zeros(4, np.float32))
                data.labels.append(np.array([0.1 * k, -0.1], np.float32))
                data.episode_ids.append(episode)
                data.rounds.append(k)
                row += 1
    path.mkdir()
    data.save(path / "data.npz")
    args = {"env": "autopark/ParallelParking-v0", "seed": 0}
    params = {"labeller": "replanning", "labeller_config": {"goal_position_m": 0.15}}
    params.update(action_mode="acceleration", init_data=init_data, init_rounds=init_rounds)
    params.update(hyper)
    saved = {"env_config": {"start": "near"}, "hyperparams": params}
    (path / "args.json").write_text(json.dumps(args))
    (path / "hyperparams.json").write_text(json.dumps(saved))
    return path


def test_merge_keeps_the_first_run_and_only_the_rounds_each_other_run_drove(tmp_path):
    base = _run(tmp_path / "base", 3, 2, tag=1)  # rounds 0-2, 18 rows
    # A continuation of the base's first two rounds: its rows start with those 12 rows.
    cont = DaggerData.load(base / "data.npz").first_rounds(2)
    more = _run(tmp_path / "more", 4, 2, tag=2, init_data=str(base / "data.npz"), init_rounds=2)
    data = DaggerData.load(more / "data.npz")
    for i, o in enumerate(cont.observations["observation"]):
        data.observations["observation"][i] = o  # the prefix is the base's rows
    data.save(more / "data.npz")
    scratch = _run(tmp_path / "scratch", 2, 1, tag=3)  # round 0 (the labeller's) + round 1
    out = tmp_path / "merged"
    report = merge_runs([base, more, scratch], out)
    assert [(r["rows"], r["rounds"]) for r in report] == [(18, 3), (12, 2), (3, 1)]
    merged = DaggerData.load(out / "data.npz")
    obs, labels, ids = merged.arrays()
    tags = obs["observation"][:, 0]
    np.testing.assert_array_equal(tags, [1] * 18 + [2] * 12 + [3] * 3)
    # The continuation's own rounds 2-3 (rows 12-23 of its file), the scratch run's round 1.
    np.testing.assert_array_equal(obs["observation"][18:30, 1], np.arange(12, 24))
    np.testing.assert_array_equal(obs["observation"][30:, 1], [3, 4, 5])
    np.testing.assert_allclose(labels[18:30, 0], [0.2] * 6 + [0.3] * 6, atol=1e-6)
    assert merged.rounds == [0] * 6 + [1] * 6 + [2] * 6 + [3] * 6 + [4] * 6 + [5] * 3
    assert list(ids[18:]) == [6] * 3 + [7] * 3 + [8] * 3 + [9] * 3 + [10] * 3  # base: 0-5
    saved = json.loads((out / "hyperparams.json").read_text())
    assert saved["hyperparams"]["validation_split"] == "spread"
    assert json.loads((out / "merge.json").read_text()) == report
    assert merged.first_rounds(3).arrays()[0]["observation"].shape == (18, OBS)


def test_merge_refuses_runs_of_another_labeller_or_env(tmp_path):
    base = _run(tmp_path / "base", 2, 1, tag=1)
    other = _run(tmp_path / "other", 2, 1, tag=2, labeller_config={"goal_position_m": 0.12})
    with pytest.raises(ValueError, match="labeller_config"):
        merge_runs([base, other], tmp_path / "out")
    with pytest.raises(ValueError, match="at least two"):
        merge_runs([base], tmp_path / "out")
    with pytest.raises(ValueError, match="one of the merged runs"):
        merge_runs([base, other], base)
    with pytest.raises(ValueError, match="no data.npz"):
        merge_runs([base, tmp_path], tmp_path / "out")
    # The command line: the same merge, and a clear error for a missing --out.
    same = _run(tmp_path / "same", 2, 1, tag=3)
    assert dagger_main(["merge", str(base), str(same), "--out", str(tmp_path / "m")]) == 0
    assert len(DaggerData.load(tmp_path / "m" / "data.npz")) == 6 + 3
    with pytest.raises(SystemExit):
        dagger_main(["merge", str(base), str(same)])
    with pytest.raises(SystemExit):
        dagger_main(["merge", str(base), str(other), "--out", str(tmp_path / "n")])
