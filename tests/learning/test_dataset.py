"""agents/learning/dataset.py: the one transitions dataset, its file, its subsets."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from agents.learning.dataset import FORMAT, Transitions

OBS = 19  # EGO_SIZE + one rectangle row


def _rows(episode_lengths, rounds=None, full=False, seed=0) -> Transitions:
    """Rows whose observation[0] is the row index; episode e of ``episode_lengths[e]`` steps."""
    rng = np.random.default_rng(seed)
    ids = np.repeat(np.arange(len(episode_lengths)), episode_lengths)
    n = len(ids)
    obs = {
        "observation": rng.normal(size=(n, OBS)).astype(np.float32),
        "achieved_goal": rng.normal(size=(n, 4)).astype(np.float32),
        "desired_goal": rng.normal(size=(n, 4)).astype(np.float32),
    }
    obs["observation"][:, 0] = np.arange(n)
    values = {
        "observations": obs,
        "actions": rng.uniform(-1, 1, (n, 2)),
        "episode_ids": ids,
        "rounds": None if rounds is None else np.repeat(rounds, episode_lengths),
        "episode_seeds": 100 + np.arange(len(episode_lengths)),
        "episode_success": np.arange(len(episode_lengths)) % 2 == 0,
        "metadata": {"env_id": "autopark/ParallelParking-v0", "note": [1, 2]},
    }
    if full:
        values.update(
            next_observations={k: v + 1.0 for k, v in obs.items()},
            rewards=rng.normal(size=n),
            terminals=np.zeros(n, bool),
            timeouts=np.r_[np.zeros(n - 1, bool), True],
            successes=np.zeros(n, bool),
            collisions=np.zeros(n, bool),
            agent_actions=rng.uniform(0, 70, (n, 4)),
        )
    return Transitions(**values)


def _assert_same(a: Transitions, b: Transitions) -> None:
    for name, value in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[name], value, err_msg=name)
    assert set(a.arrays()) == set(b.arrays())


@pytest.mark.parametrize("full", [False, True])
def test_a_saved_file_loads_back_the_same_rows(tmp_path, full):
    data = _rows([3, 2, 4], rounds=[0, 0, 1], full=full)
    path = data.save(tmp_path / "sub" / "rows")
    assert path == tmp_path / "sub" / "rows.npz"
    again = Transitions.load(path)
    _assert_same(data, again)
    assert again.metadata == {**json.loads(json.dumps(data.metadata)), "format": FORMAT}
    assert (again.next_observations is not None) == full and (again.rewards is not None) == full
    assert again.actions.dtype == np.float32 and again.episode_ids.dtype == np.int64
    assert len(again) == 9 and again.n_episodes == 3 and again.n_rounds == 2
    np.testing.assert_array_equal(again.episode_rounds, [0, 0, 1])
    assert list(tmp_path.glob("sub/.*")) == []  # no temporary file left behind


def test_rounds_default_to_zero_and_an_empty_set_has_none():
    data = _rows([2, 2])
    np.testing.assert_array_equal(data.rounds, 0)
    empty = data.select(np.zeros(2, dtype=bool))
    assert len(empty) == 0 and empty.n_episodes == 0 and empty.n_rounds == 0


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        ({"actions": np.zeros((3, 2))}, "no metadata entry"),
        ({"metadata": np.array("{not json")}, "metadata is not JSON"),
        ({"metadata": np.array(json.dumps({"format": "autopark-demos-v1"}))}, "format 'autopark"),
        ({"metadata": np.array(json.dumps({"format": FORMAT}))}, "missing \\['observations/"),
    ],
)
def test_a_malformed_file_is_a_value_error_naming_the_problem(tmp_path, entries, message):
    np.savez(tmp_path / "bad.npz", **entries)
    with pytest.raises(ValueError, match=message):
        Transitions.load(tmp_path / "bad.npz")


def test_inconsistent_rows_are_refused_on_load_and_construction(tmp_path):
    data = _rows([3, 2])
    arrays = data.arrays()
    meta = np.array(json.dumps({"format": FORMAT}))
    np.savez(tmp_path / "short.npz", metadata=meta, **{**arrays, "episode_ids": np.zeros(2)})
    with pytest.raises(ValueError, match=r"short.npz: episode_ids has 2 rows, actions 5"):
        Transitions.load(tmp_path / "short.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not an .npz file"):
        Transitions.load(tmp_path / "text.npz")
    with pytest.raises(ValueError, match="no such transitions file"):
        Transitions.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="episode_ids must count"):
        dataclasses.replace(data, episode_ids=np.array([0, 0, 2, 2, 2]))
    with pytest.raises(ValueError, match="rounds must be >= 0 and never decrease"):
        dataclasses.replace(data, rounds=np.array([1, 1, 1, 0, 0]))
    with pytest.raises(ValueError, match="observations must have keys"):
        dataclasses.replace(data, observations={"observation": data.observations["observation"]})
    with pytest.raises(ValueError, match="episode_seeds has 3 entries, the rows 2 episodes"):
        dataclasses.replace(data, episode_seeds=np.arange(3))
    with pytest.raises(ValueError, match=r"shape \(N, A\)"):
        dataclasses.replace(data, actions=np.zeros(5))


def test_save_replaces_the_file_atomically(tmp_path, monkeypatch):
    path = _rows([2, 2], seed=1).save(tmp_path / "data.npz")
    before = path.read_bytes()

    def fail_midway(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", fail_midway)
    with pytest.raises(OSError, match="disk full"):
        _rows([3], seed=2).save(path)
    assert path.read_bytes() == before  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.npz"]  # no temporary file
    monkeypatch.undo()
    _assert_same(_rows([3], seed=2), Transitions.load(_rows([3], seed=2).save(path)))


def test_successful_only_keeps_the_parked_episodes_renumbered():
    data = _rows([3, 2, 4, 1], full=True)  # episodes 0 and 2 parked
    parked = data.successful_only()
    assert parked.n_episodes == 2 and len(parked) == 7
    np.testing.assert_array_equal(parked.episode_ids, [0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(parked.episode_seeds, [100, 102])
    np.testing.assert_array_equal(parked.observations["observation"][:, 0], [0, 1, 2, 5, 6, 7, 8])
    np.testing.assert_array_equal(parked.rewards, data.rewards[[0, 1, 2, 5, 6, 7, 8]])
    with pytest.raises(ValueError, match="episode_success"):
        dataclasses.replace(data, episode_success=None).successful_only()


def test_first_rounds_keeps_the_prefix_of_rounds():
    data = _rows([3] * 6, rounds=[0, 0, 1, 1, 2, 2])
    first_two = data.first_rounds(2)
    assert first_two.n_rounds == 2 and first_two.n_episodes == 4
    assert len(first_two) == int((data.rounds < 2).sum())
    np.testing.assert_array_equal(first_two.actions, data.actions[: len(first_two)])
    with pytest.raises(ValueError, match="holds 3 rounds"):
        data.first_rounds(4)
    with pytest.raises(ValueError, match="integer >= 1"):
        data.first_rounds(0)


def test_concatenation_continues_the_episode_ids_and_keeps_the_rounds():
    a, b = _rows([2, 1], rounds=[0, 0]), _rows([2], rounds=[1], seed=3)
    both = Transitions.concatenate([a, b], metadata={"merged": True})
    np.testing.assert_array_equal(both.episode_ids, [0, 0, 1, 2, 2])
    np.testing.assert_array_equal(both.rounds, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(both.episode_seeds, [100, 101, 100])
    np.testing.assert_array_equal(both.actions, np.concatenate([a.actions, b.actions]))
    assert both.metadata == {"merged": True}
    assert Transitions.concatenate([a, b]).metadata == a.metadata
    with pytest.raises(ValueError, match="next_observations is recorded in some of the parts only"):
        Transitions.concatenate([a, _rows([2], full=True)])
    wide = dataclasses.replace(
        b, observations={**b.observations, "observation": np.zeros((2, OBS + 7))}
    )
    with pytest.raises(ValueError, match="observation vectors of different sizes"):
        Transitions.concatenate([a, wide])
