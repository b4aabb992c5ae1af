"""The project's model files (agents.policies.sb3): they load without unpickling anything."""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import re
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

import autopark_env  # noqa: F401  (registers the envs)
from agents.policies.features import EgoFrameFeatures
from agents.policies.registry import LEARNED_AGENTS, make_agent
from agents.policies.sb3 import check_model_format, load_model, save_model

ENV_ID = "autopark/ParallelParking-v0"
CONFIG = {"start": "near", "perception": "ground_truth"}


class Plant:
    """Unpickling one makes the folder ``marker``: the stand-in for the code a planted model
    file would run."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


@pytest.fixture(scope="module")
def env():
    env = gym.make(ENV_ID, config=CONFIG)
    yield env
    env.close()


@pytest.fixture(scope="module")
def observations(env):
    """The observations of 40 steps of random driving."""
    out, obs = [], env.reset(seed=3)[0]
    rng = np.random.default_rng(0)
    for _ in range(40):
        out.append(obs)
        obs, _, done, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if done or truncated:
            obs = env.reset(seed=4)[0]
    return out


@pytest.fixture(scope="module")
def sac_file(env, tmp_path_factory):
    """A tiny SAC with the project's features extractor and a non-default activation."""
    from stable_baselines3 import SAC

    sac = SAC(
        "MultiInputPolicy",
        env,
        buffer_size=10,
        policy_kwargs={
            "net_arch": [16],
            "features_extractor_class": EgoFrameFeatures,
            "features_extractor_kwargs": {"rectangles": 2},
            "activation_fn": torch.nn.Tanh,
        },
        seed=0,
        device="cpu",
    )
    return sac, save_model(sac, tmp_path_factory.mktemp("sac") / "sac")


def _rewrite(src, dst, **entries) -> None:
    """Copy the zip ``src`` to ``dst`` with ``entries`` (name -> bytes) replaced or added."""
    with zipfile.ZipFile(src) as old, zipfile.ZipFile(dst, "w") as new:
        for name in old.namelist():
            if name not in entries:
                new.writestr(name, old.read(name))
        for name, data in entries.items():
            new.writestr(name, data)


def _meta(path) -> dict:
    with zipfile.ZipFile(path) as archive:
        return json.loads(archive.read("autopark_model.json"))


def test_a_model_file_holds_json_and_weights_and_predicts_as_saved(sac_file, observations):
    sac, path = sac_file
    assert path.name == "sac.zip"
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == ["autopark_model.json", "policy.pth"]
    meta = _meta(path)
    assert meta["format"] == "autopark-model" and meta["algo"] == "sac-her"
    kwargs = meta["policy_kwargs"]
    assert kwargs["features_extractor_class"] == {
        "__class__": "agents.policies.features.EgoFrameFeatures"
    }
    assert kwargs["activation_fn"] == {"__class__": "torch.nn.Tanh"}
    again = load_model(path)
    assert again.observation_space == sac.observation_space
    assert again.action_space == sac.action_space
    assert isinstance(again.actor.features_extractor, EgoFrameFeatures)
    for obs in observations:
        np.testing.assert_array_equal(
            again.predict(obs, deterministic=True)[0], sac.predict(obs, deterministic=True)[0]
        )


def test_a_ppo_round_trip_keeps_its_actions(env, observations, tmp_path):
    from stable_baselines3 import PPO

    ppo = PPO(
        "MultiInputPolicy",
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs={"net_arch": {"pi": [16], "vf": [8]}},
        seed=0,
        device="cpu",
    )
    again = load_model(save_model(ppo, tmp_path / "ppo.zip"), algo="ppo")
    assert type(again).__name__ == "PPO"
    for obs in observations:
        np.testing.assert_array_equal(
            again.predict(obs, deterministic=True)[0], ppo.predict(obs, deterministic=True)[0]
        )


class InfiniteBoundsEnv(gym.Env):
    """Observations bounded by +-inf, as many envs declare them."""

    observation_space = spaces.Dict(
        {
            "observation": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            "goal": spaces.Box(
                np.array([-np.inf, 0.0], np.float32), np.array([1.0, np.inf], np.float32)
            ),
        }
    )
    action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return {"observation": np.zeros(3, np.float32), "goal": np.zeros(2, np.float32)}, {}

    def step(self, action):
        return self.reset()[0], 0.0, False, False, {}


def test_infinite_bounds_are_written_without_nan_or_infinity_in_the_json(tmp_path):
    from stable_baselines3 import PPO

    ppo = PPO("MultiInputPolicy", InfiniteBoundsEnv(), n_steps=8, batch_size=8, device="cpu")
    path = save_model(ppo, tmp_path / "inf.zip")
    with zipfile.ZipFile(path) as archive:
        text = archive.read("autopark_model.json").decode()

    def refuse(constant):
        raise AssertionError(f"JSON constant {constant} in the model file")

    json.loads(text, parse_constant=refuse)
    again = load_model(path)
    assert again.observation_space == ppo.observation_space
    goal = again.observation_space["goal"]
    assert goal.low[0] == -np.inf and goal.high[1] == np.inf and goal.low[1] == 0.0


def _planted_sb3_zip(path, marker) -> None:
    """An SB3-style zip whose ``data`` and ``policy.pth`` carry the payload."""
    payload = base64.b64encode(pickle.dumps(Plant(marker))).decode()
    data = {
        "policy_class": {
            ":type:": "<class 'abc.ABCMeta'>",
            ":serialized:": payload,
            "__module__": "stable_baselines3.sac.policies",
        },
        "observation_space": {":type:": "x", ":serialized:": payload},
        "action_space": {":type:": "x", ":serialized:": payload},
    }
    weights = io.BytesIO()
    torch.save(Plant(marker), weights)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        archive.writestr("policy.pth", weights.getvalue())
        archive.writestr("_stable_baselines3_version", "2.9.2")


def test_a_planted_pickle_in_an_sb3_zip_does_not_run(tmp_path):
    marker = tmp_path / "payload_ran"
    pickle.loads(pickle.dumps(Plant(marker)))  # the payload is live: unpickled, it runs
    assert marker.exists()
    marker.rmdir()
    planted = tmp_path / "planted.zip"
    _planted_sb3_zip(planted, marker)
    with pytest.raises(ValueError, match="pickle-based Stable-Baselines3 zip.*--trust-model"):
        load_model(planted)
    with pytest.raises(ValueError, match="pickle-based"):
        check_model_format(planted)
    with pytest.raises(ValueError, match="pickle-based"):
        make_agent("sac-her", model=planted)
    with pytest.raises(ValueError, match="pickle-based"):
        make_agent("dagger", model=planted)
    assert not marker.exists()
    # trust=True is what it says: SB3's load unpickles the file, and the payload runs.
    with pytest.raises(ValueError):
        load_model(planted, trust=True)
    assert marker.exists()


def test_a_planted_pickle_in_a_model_file_is_refused(sac_file, tmp_path):
    _, path = sac_file
    marker = tmp_path / "payload_ran"
    weights = io.BytesIO()
    torch.save(Plant(marker), weights)
    planted = tmp_path / "planted.zip"
    _rewrite(path, planted, **{"policy.pth": weights.getvalue()})
    with pytest.raises(ValueError, match="planted.zip.*policy.pth is not a weights-only"):
        load_model(planted)
    assert not marker.exists()


@pytest.mark.parametrize(
    "key, name",
    [("features_extractor_class", "os.system"), ("activation_fn", "subprocess.Popen")],
)
def test_a_model_file_naming_a_class_off_the_allow_list_is_refused(sac_file, tmp_path, key, name):
    _, path = sac_file
    meta = _meta(path)
    meta["policy_kwargs"][key] = {"__class__": name}
    bad = tmp_path / "bad.zip"
    _rewrite(path, bad, **{"autopark_model.json": json.dumps(meta)})
    for load in (load_model, check_model_format):
        with pytest.raises(ValueError, match=f"bad.zip.*class '{re.escape(name)}' is not one"):
            load(bad)


def test_a_class_off_the_allow_list_is_not_saved(env, tmp_path):
    from stable_baselines3 import PPO

    class OwnActivation(torch.nn.ReLU):
        pass

    kwargs = {"net_arch": [8], "activation_fn": OwnActivation}
    ppo = PPO("MultiInputPolicy", env, n_steps=8, batch_size=8, device="cpu", policy_kwargs=kwargs)
    with pytest.raises(ValueError, match="policy_kwargs.activation_fn: class .*OwnActivation"):
        save_model(ppo, tmp_path / "own.zip")
    assert not (tmp_path / "own.zip").exists()


def test_truncated_or_corrupt_files_are_value_errors_naming_the_file(sac_file, tmp_path):
    _, path = sac_file
    raw = path.read_bytes()
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(raw[: len(raw) // 2])
    bad_json = tmp_path / "bad_json.zip"
    _rewrite(path, bad_json, **{"autopark_model.json": b"{not json"})
    bad_weights = tmp_path / "bad_weights.zip"
    _rewrite(path, bad_weights, **{"policy.pth": b"garbage"})
    future = tmp_path / "future.zip"
    _rewrite(path, future, **{"autopark_model.json": json.dumps({**_meta(path), "version": 99})})
    other = io.BytesIO()
    torch.save({"w": torch.zeros(3)}, other)
    mismatch = tmp_path / "mismatch.zip"
    _rewrite(path, mismatch, **{"policy.pth": other.getvalue()})
    cases = {
        truncated: "not a model file: not a zip",
        bad_json: "autopark_model.json is not JSON",
        bad_weights: "policy.pth is not a weights-only state dict",
        future: "model format version 99",
        mismatch: "the weights do not fit",
    }
    for bad, why in cases.items():
        with pytest.raises(ValueError, match=f"{bad.name}.*{why}"):
            load_model(bad)
    # The format checks come before any model is built (what evaluate.py runs up front).
    for bad in (truncated, bad_json, future):
        with pytest.raises(ValueError, match=bad.name):
            make_agent("bc", model=bad)


def test_train_init_from_refuses_a_planted_sb3_zip_up_front(tmp_path):
    from agents.learning.runs import TrainConfig

    marker = tmp_path / "payload_ran"
    planted = tmp_path / "planted.zip"
    _planted_sb3_zip(planted, marker)
    with pytest.raises(ValueError, match="init_from: .*planted.zip' is a pickle-based"):
        TrainConfig(algo="sac-her", init_from=str(planted))
    assert TrainConfig(algo="sac-her", init_from=str(planted), trust_model=True).trust_model
    assert not marker.exists()  # the format check reads JSON only, trusted or not


MODELS_DIR = os.path.join(os.path.dirname(__file__), "..", "..", "models")
SHIPPED_MODELS = sorted(name for name in os.listdir(MODELS_DIR) if name.endswith(".zip"))


def _kind_and_agent(name: str) -> tuple[str, str]:
    """``KIND_AGENT[-TAGS].zip`` (models/README.md: ``perpendicular_sac-her.zip``,
    ``parallel_sac-her-demo.zip``, ``perpendicular_dagger-search-lidar.zip``): the kind and
    the learned agent that loads it, the longest name the rest starts with."""
    kind, rest = name[: -len(".zip")].split("_", 1)
    assert kind in ("parallel", "perpendicular"), name
    agents = [a for a in LEARNED_AGENTS if rest == a or rest.startswith(a + "-")]
    assert agents, f"{name}: no learned agent {LEARNED_AGENTS} in its name"
    return kind, max(agents, key=len)


def test_model_file_names_parse_to_their_kind_and_agent():
    assert _kind_and_agent("parallel_sac-her-demo.zip") == ("parallel", "sac-her")
    assert _kind_and_agent("perpendicular_dagger-search-lidar.zip") == ("perpendicular", "dagger")
    assert _kind_and_agent("perpendicular_ppo.zip") == ("perpendicular", "ppo")
    with pytest.raises(AssertionError):
        _kind_and_agent("perpendicular_daggers.zip")


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_every_shipped_model_loads_and_drives_its_kind(name):
    # The file name says the kind and the algorithm (models/README.md); the model must load
    # with the project's loader and act within the env's action space on that kind's env.
    kind, _ = _kind_and_agent(name)
    env = gym.make(
        f"autopark/{kind.capitalize()}Parking-v0",
        config={**CONFIG, "action_mode": "acceleration"},
    )
    _drive_three_steps(env, name)


@pytest.mark.parametrize("name", SHIPPED_MODELS)
def test_every_shipped_model_drives_with_a_perceived_goal(name):
    # With LiDAR perception the goal comes from the detected slot (goal_source="perception")
    # and the observation gains the key goal_detected, which the models were trained
    # without: the agent drops it, and acts on the perceived goal.
    kind, _ = _kind_and_agent(name)
    env = gym.make(
        f"autopark/{kind.capitalize()}Parking-v0",
        config={"start": "near", "perception": "lidar", "lidar_rate_hz": 2.0},
    )
    assert "goal_detected" in env.observation_space.spaces
    _drive_three_steps(env, name)


def _drive_three_steps(env, name: str) -> None:
    """Load shipped model ``name`` as its learned agent and drive ``env`` three steps, each
    action within the action space; closes ``env``."""
    agent = make_agent(
        _kind_and_agent(name)[1],
        action_space=env.action_space,
        observation_space=env.observation_space,
        model=os.path.join(MODELS_DIR, name),
    )
    obs, _ = env.reset(seed=1_000_000)
    for _ in range(3):
        action, _ = agent.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.float32))
        obs, *_ = env.step(action)
    env.close()
