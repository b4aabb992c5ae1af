"""agents/learning/dataset.py as Minari datasets: Transitions.to_minari / from_minari, the CLI."""

from __future__ import annotations

import builtins
import dataclasses
import json

import numpy as np
import pytest

minari = pytest.importorskip("minari")

from agents.learning.dataset import MINARI_KEY, Transitions, main  # noqa: E402

ENV_ID = "autopark/ParallelParking-v0"
ENV_CONFIG = {"start": "near", "perception": "ground_truth", "observation_rectangles": 1}
SIZES = {"observation": 19, "achieved_goal": 4, "desired_goal": 4}  # EGO_SIZE + one rectangle


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    """A fresh local Minari root for every test."""
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def _bc_rows(episode_lengths=(3, 2, 4), seed=0) -> Transitions:
    """Full BC-style rows: one trajectory per episode (next observation = next row's)."""
    rng = np.random.default_rng(seed)
    n = sum(episode_lengths)
    obs, nxt = {k: [] for k in SIZES}, {k: [] for k in SIZES}
    for length in episode_lengths:
        for k, size in SIZES.items():
            path = rng.normal(size=(length + 1, size)).astype(np.float32)
            obs[k].append(path[:-1])
            nxt[k].append(path[1:])
    ends = np.cumsum(episode_lengths) - 1
    terminals = np.zeros(n, bool)
    terminals[ends[0]] = True  # episode 0 parks, the others time out
    timeouts = np.zeros(n, bool)
    timeouts[ends[1:]] = True
    return Transitions(
        observations={k: np.concatenate(v) for k, v in obs.items()},
        next_observations={k: np.concatenate(v) for k, v in nxt.items()},
        actions=rng.uniform(-1, 1, (n, 2)),
        episode_ids=np.repeat(np.arange(len(episode_lengths)), episode_lengths),
        rewards=rng.normal(size=n),
        terminals=terminals,
        timeouts=timeouts,
        successes=terminals.copy(),
        collisions=rng.random(n) < 0.3,
        agent_actions=rng.uniform(-1, 1, (n, 2)),
        episode_seeds=2_000_000 + np.arange(len(episode_lengths)),
        episode_success=np.arange(len(episode_lengths)) == 0,
        metadata={
            "env_id": ENV_ID,
            "env_config": ENV_CONFIG,
            "agent": "expert",
            "action_conversion": "none (acceleration mode)",
            "steering_noise": 0.0,
        },
    )


def _dagger_rows() -> Transitions:
    """DAgger-style rows: labels only, two rounds, no next observations or rewards."""
    full = _bc_rows((2, 3, 2), seed=1)
    return Transitions(
        observations=full.observations,
        actions=full.actions,
        episode_ids=full.episode_ids,
        rounds=np.repeat([0, 1, 1], [2, 3, 2]),
        episode_seeds=full.episode_seeds,
        episode_success=[True, False, True],
        metadata={"env_id": ENV_ID, "env_config": ENV_CONFIG, "labeller": "ReplanningLabeller"},
    )


def _assert_same(a: Transitions, b: Transitions) -> None:
    assert set(a.arrays()) == set(b.arrays())
    for name, value in a.arrays().items():
        np.testing.assert_array_equal(b.arrays()[name], value, err_msg=name)
        assert b.arrays()[name].dtype == value.dtype, name
    assert b.metadata == json.loads(json.dumps(a.metadata))


@pytest.mark.parametrize("data_format", ["hdf5", "arrow"])
@pytest.mark.parametrize("rows", [_bc_rows, _dagger_rows])
def test_rows_come_back_from_minari_equal_on_every_key(data_format, rows, minari_root):
    if data_format == "arrow":
        pytest.importorskip("pyarrow")
    data = rows()
    folder = data.to_minari("autopark/rows-v0", data_format=data_format)
    assert folder == minari_root / "autopark" / "rows-v0"
    _assert_same(data, Transitions.from_minari("autopark/rows-v0"))
    _assert_same(data, Transitions.from_minari(folder))  # by folder too
    assert "autopark/rows-v0" in minari.list_local_datasets()
    assert [p.name for p in (minari_root / "autopark").iterdir() if p.name.startswith(".")] == []


def test_the_minari_episodes_hold_the_steps_in_minaris_layout():
    data = _bc_rows()
    data.to_minari("autopark/bc-v0")
    dataset = minari.load_dataset("autopark/bc-v0")
    assert dataset.total_episodes == 3 and dataset.total_steps == 9
    episode = dataset[1]  # rows 3, 4
    assert len(episode) == 2
    for k in SIZES:  # the two observations, then the one after the last step
        np.testing.assert_array_equal(episode.observations[k][:2], data.observations[k][3:5])
        np.testing.assert_array_equal(episode.observations[k][2], data.next_observations[k][4])
    np.testing.assert_array_equal(episode.actions, data.actions[3:5])
    np.testing.assert_array_equal(episode.rewards, data.rewards[3:5])
    np.testing.assert_array_equal(episode.truncations, [False, True])
    np.testing.assert_array_equal(dataset[0].terminations, [False, False, True])
    np.testing.assert_array_equal(episode.infos["collision"], np.r_[False, data.collisions[3:5]])
    assert episode.infos["agent_action"].shape == (3, 2)
    meta = list(dataset.storage.get_episode_metadata([0, 1, 2]))
    assert [m["seed"] for m in meta] == [2_000_000, 2_000_001, 2_000_002]
    assert [bool(m["success"]) for m in meta] == [True, False, False]
    block = dataset.storage.metadata[MINARI_KEY]
    assert block["actions_executed"] is True and block["actions"].startswith("executed")
    assert block["filled"] == {}


def test_the_env_spec_and_spaces_are_the_rows_env_in_acceleration_mode():
    _bc_rows().to_minari("autopark/bc-v0", author="someone")
    dataset = minari.load_dataset("autopark/bc-v0")
    spec = dataset.env_spec
    assert spec.id == ENV_ID and spec.max_episode_steps == 1000
    assert spec.kwargs == {
        "kind": "parallel",
        "config": {**ENV_CONFIG, "action_mode": "acceleration"},
    }
    assert set(dataset.observation_space.spaces) == set(SIZES)
    assert dataset.observation_space["observation"].shape == (19,)
    assert dataset.action_space.shape == (2,) and float(dataset.action_space.high[0]) == 1.0
    assert dataset.storage.metadata["author"] == {"someone"}
    env = dataset.recover_environment()  # what the spec makes is the env of the rows
    try:
        assert env.observation_space == dataset.observation_space
        assert env.action_space == dataset.action_space
    finally:
        env.close()


def test_dagger_labels_are_exported_as_labels_and_missing_fields_as_filled():
    data = _dagger_rows()
    data.to_minari("autopark/dagger-v0")
    dataset = minari.load_dataset("autopark/dagger-v0")
    block = dataset.storage.metadata[MINARI_KEY]
    assert block["actions_executed"] is False and block["actions"].startswith("labels")
    assert "not recorded" in block["actions"]
    assert set(block["filled"]) == {"final_observation", "rewards", "terminations", "truncations"}
    description = dataset.storage.metadata["description"]
    assert "labels" in description and "Not recorded, filled" in description
    episode = dataset[1]
    assert np.isnan(episode.rewards).all() and not episode.terminations.any()
    np.testing.assert_array_equal(episode.truncations, [False, False, True])
    assert np.isnan(episode.observations["observation"][-1]).all()
    assert episode.infos == {}
    assert [int(m["round"]) for m in dataset.storage.get_episode_metadata([0, 1, 2])] == [0, 1, 1]
    back = Transitions.from_minari("autopark/dagger-v0")  # the fills do not come back as data
    assert back.rewards is None and back.next_observations is None and back.terminals is None


def test_labels_of_a_noisy_or_converted_demonstration_are_not_called_executed():
    data = _bc_rows()
    noisy = {**data.metadata, "steering_noise": 0.1}
    dataclasses.replace(data, metadata=noisy).to_minari("autopark/noisy-v0")
    block = minari.load_dataset("autopark/noisy-v0").storage.metadata[MINARI_KEY]
    assert block["actions_executed"] is False and "DART noise" in block["actions"]
    pedals = {**data.metadata, "action_conversion": "acceleration_label"}
    dataclasses.replace(data, metadata=pedals).to_minari("autopark/pedals-v0")
    block = minari.load_dataset("autopark/pedals-v0").storage.metadata[MINARI_KEY]
    assert block["actions_executed"] is False and "infos['agent_action']" in block["actions"]


def test_an_existing_dataset_is_kept_unless_overwritten():
    first, second = _bc_rows(seed=0), _bc_rows((2, 2), seed=5)
    first.to_minari("autopark/bc-v0")
    with pytest.raises(ValueError, match="exists at .*overwrite"):
        second.to_minari("autopark/bc-v0")
    _assert_same(first, Transitions.from_minari("autopark/bc-v0"))
    second.to_minari("autopark/bc-v0", overwrite=True)
    _assert_same(second, Transitions.from_minari("autopark/bc-v0"))


def test_an_export_cut_short_leaves_no_dataset(monkeypatch, minari_root):
    from minari.dataset._storages.hdf5_storage import HDF5Storage

    def fail(self, episodes):
        raise OSError("disk full")

    monkeypatch.setattr(HDF5Storage, "update_episodes", fail)
    with pytest.raises(OSError, match="disk full"):
        _bc_rows().to_minari("autopark/bc-v0")
    assert list((minari_root / "autopark").iterdir()) == []
    assert minari.list_local_datasets() == {}


@pytest.mark.parametrize(
    ("dataset_id", "options", "message"),
    [
        ("autopark/bc", {}, "must be '\\(namespace/\\)name-vN' with its version"),
        ("autopark/bc-v0", {"data_format": "csv"}, "data_format must be one of"),
        ("autopark/bc-v0", {"env_id": "autopark/Nothing-v0"}, "unknown env 'autopark/Nothing-v0'"),
        ("autopark/bc-v0", {"env_config": {}}, "observation vectors have shape \\(19,\\)"),
        ("autopark/bc-v0", {"env_config": {"observation_rectanglez": 1}}, "observation_rectanglez"),
    ],
)
def test_bad_export_arguments_are_value_errors(dataset_id, options, message, minari_root):
    with pytest.raises(ValueError, match=message):
        _bc_rows().to_minari(dataset_id, **options)
    assert minari.list_local_datasets() == {}


def test_rows_that_are_not_one_trajectory_per_episode_are_refused():
    data = _bc_rows()
    shifted = {k: v + 1.0 for k, v in data.next_observations.items()}
    with pytest.raises(ValueError, match="episode 0: next_observations/.* differ"):
        dataclasses.replace(data, next_observations=shifted).to_minari("autopark/bc-v0")
    with pytest.raises(ValueError, match="no env id"):
        dataclasses.replace(data, metadata={}).to_minari("autopark/bc-v0")


def test_reading_what_is_not_an_exported_dataset_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="no such folder, nor a Minari dataset id"):
        Transitions.from_minari(tmp_path / "missing")
    with pytest.raises(ValueError, match="no local Minari dataset 'autopark/none-v0'"):
        Transitions.from_minari("autopark/none-v0")
    folder = _bc_rows().to_minari("autopark/bc-v0")
    meta_file = folder / "data" / "metadata.json"
    meta = json.loads(meta_file.read_text())
    del meta[MINARI_KEY]
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="not a dataset written by Transitions.to_minari"):
        Transitions.from_minari("autopark/bc-v0")


def test_without_minari_the_export_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_minari(name, *args, **kwargs):
        if name == "minari" or name.startswith("minari."):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_minari)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[minari\]"'):
        _bc_rows().to_minari("autopark/bc-v0")


def test_the_command_line_exports_a_file_and_reads_it_back(tmp_path, capsys):
    data = _dagger_rows()
    path = data.save(tmp_path / "data.npz")
    assert main(["to-minari", str(path), "--id", "autopark/parallel-dagger-v0"]) == 0
    printed = capsys.readouterr().out
    assert "wrote autopark/parallel-dagger-v0 (7 steps, 3 episodes)" in printed
    assert "actions: labels" in printed and "filled rewards: NaN" in printed
    out = tmp_path / "back.npz"
    assert main(["from-minari", "autopark/parallel-dagger-v0", "--out", str(out)]) == 0
    _assert_same(Transitions.load(path), Transitions.load(out))
    with pytest.raises(SystemExit) as exit_info:
        main(["from-minari", "autopark/parallel-dagger-v0", "--out", str(out)])
    assert exit_info.value.code == 2 and "exists" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["to-minari", str(tmp_path / "none.npz"), "--id", "autopark/x-v0"])
    assert exit_info.value.code == 2 and "no such transitions file" in capsys.readouterr().err
