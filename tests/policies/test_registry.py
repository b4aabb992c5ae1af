"""agents.policies: agents by name (registry), behind one protocol (base), the random agent,
and the one SB3 agent and model loader (sb3)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.evaluation.runner import evaluate, run_episode
from agents.policies.base import Agent, agent_attribute
from agents.policies.random_agent import RandomAgent
from agents.policies.registry import AGENT_NAMES, LEARNED_AGENTS, make_agent, needs_model
from agents.policies.sb3 import SB3Agent, detect_algo, load_model, save_model

ENV_ID = "autopark/ParallelParking-v0"
CONFIG = {"start": "near", "perception": "ground_truth"}


def test_names_cover_the_expert_the_baselines_and_random():
    for name in ("expert", "expert-hybrid-astar", "random", "sac-her", "tqc-her", "ppo", "bc"):
        assert name in AGENT_NAMES
    assert needs_model("sac-her") and not needs_model("expert")
    assert set(LEARNED_AGENTS) <= set(AGENT_NAMES)


def test_unknown_agent_is_a_value_error_naming_the_known_ones():
    with pytest.raises(ValueError, match="unknown agent 'nope'.*expert"):
        make_agent("nope")


def test_learned_agents_need_an_existing_model_file(tmp_path):
    with pytest.raises(ValueError, match="needs a model file"):
        make_agent("ppo")
    with pytest.raises(ValueError, match="not found"):
        make_agent("sac-her", model=tmp_path / "absent.zip")
    bad = tmp_path / "bad.zip"
    bad.write_text("not a zip")
    with pytest.raises(ValueError, match="bad.zip' is not a model file: not a zip"):
        make_agent("bc", model=bad)


def test_random_agent_is_seeded_bounded_and_an_agent():
    space = gym.spaces.Box(
        np.array([0.0, -1.0], np.float32), np.array([220.0, 1.0], np.float32), dtype=np.float32
    )
    a, b = RandomAgent(space, seed=5), RandomAgent(space, seed=5)
    assert isinstance(a, Agent)
    first = [a.predict(None)[0] for _ in range(50)]
    assert all(np.array_equal(x, b.predict(None)[0]) for x in first)
    assert all(space.contains(x) for x in first)
    a.reset(5)
    np.testing.assert_array_equal(a.predict(None)[0], first[0])
    with pytest.raises(ValueError, match="finite bounds"):
        RandomAgent(gym.spaces.Box(-np.inf, np.inf, (2,)), seed=0)


def test_agent_attribute_reads_optional_attributes_safely():
    class Planner:
        planned_path = np.zeros((3, 3))

        @property
        def planning_time_s(self):
            raise RuntimeError("not yet")

    agent = Planner()
    assert agent_attribute(agent, "planned_path").shape == (3, 3)
    assert agent_attribute(agent, "planning_time_s", -1.0) == -1.0
    assert agent_attribute(agent, "desired_speed") is None
    with pytest.raises(ValueError, match="unknown optional agent attribute"):
        agent_attribute(agent, "colour")


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    """A tiny untrained SAC + HER and PPO on the env, saved as train.py saves them (and the
    SAC as SB3 saves it, ``sb3_sac.zip``)."""
    from stable_baselines3 import PPO, SAC, HerReplayBuffer

    folder = tmp_path_factory.mktemp("models")
    env = gym.make(ENV_ID, config=CONFIG)
    sac = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        buffer_size=500,
        learning_starts=10,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    save_model(sac, folder / "sac")
    sac.save(folder / "sb3_sac.zip")
    ppo = PPO(
        "MultiInputPolicy",
        env,
        n_steps=16,
        batch_size=16,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    save_model(ppo, folder / "ppo.zip")
    obs, _ = env.reset(seed=0)
    expected = {
        "sac": sac.predict(obs, deterministic=True)[0],
        "ppo": ppo.predict(obs, deterministic=True)[0],
    }
    env.close()
    return folder, obs, expected


def test_sb3_models_load_by_name_and_predict_as_saved(saved_models):
    folder, obs, expected = saved_models
    # SAC + HER loads without its training env; "sac" without ".zip" as SB3 accepts it.
    sac = make_agent("sac-her", model=folder / "sac")
    np.testing.assert_allclose(sac.predict(obs)[0], expected["sac"], rtol=1e-6)
    ppo = make_agent("ppo", model=folder / "ppo.zip")
    np.testing.assert_allclose(ppo.predict(obs)[0], expected["ppo"], rtol=1e-6)
    # "bc" finds the algorithm from the zip.
    for stem in ("sac.zip", "ppo.zip"):
        bc = make_agent("bc", model=folder / stem)
        np.testing.assert_allclose(bc.predict(obs)[0], expected[stem[:3]], rtol=1e-6)
    # Extra observation keys (an exposed scan) are dropped before the model sees them.
    extra = {**obs, "lidar": np.zeros((5, 4), dtype=np.float32)}
    np.testing.assert_allclose(sac.predict(extra)[0], expected["sac"], rtol=1e-6)


def test_sb3_agent_rejects_an_env_of_other_spaces(saved_models):
    folder, _, _ = saved_models
    pedals = gym.make(ENV_ID, config={**CONFIG, "action_mode": "pedals"})
    with pytest.raises(ValueError, match="action_space .* does not match"):
        make_agent(
            "sac-her",
            model=folder / "sac.zip",
            action_space=pedals.action_space,
            observation_space=pedals.observation_space,
        )
    pedals.close()


def test_a_learned_agent_runs_through_the_evaluation(saved_models):
    folder, _, _ = saved_models
    record = run_episode(ENV_ID, CONFIG, "sac-her", 2, model=str(folder / "sac.zip"), max_steps=8)
    assert record.error is None and record.steps == 8 and record.agent == "sac-her"
    assert isinstance(make_agent("ppo", model=folder / "ppo.zip"), SB3Agent)


def test_the_one_loader_reads_every_algorithm_without_its_env(saved_models):
    folder, obs, expected = saved_models
    assert detect_algo(folder / "sac.zip") == "sac-her"
    assert detect_algo(folder / "ppo") == "ppo"
    for stem in ("sac", "ppo"):
        model = load_model(folder / f"{stem}.zip")
        np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], expected[stem])
    with pytest.raises(ValueError, match="no such model file"):
        load_model(folder / "absent.zip")
    with pytest.raises(ValueError, match="no SB3 class for algo 'dqn'"):
        load_model(folder / "sac.zip", algo="dqn")


def test_an_in_memory_model_is_evaluated_like_a_saved_one(saved_models):
    folder, _, _ = saved_models
    agent = SB3Agent(load_model(folder / "sac.zip"), name="sac-her")
    records = evaluate(agent, ENV_ID, CONFIG, [2, 3], max_steps=8)
    saved = evaluate("sac-her", ENV_ID, CONFIG, [2, 3], model=folder / "sac.zip", max_steps=8)
    assert [r.seed for r in records] == [2, 3]
    for a, b in zip(records, saved, strict=True):
        assert a.agent == b.agent == "sac-her"
        assert a.series["driven"] == b.series["driven"] and a.steps == b.steps == 8


def test_a_foreign_sb3_zip_loads_only_when_trusted(saved_models):
    folder, obs, expected = saved_models
    with pytest.raises(ValueError, match="pickle-based Stable-Baselines3 zip.*--trust-model"):
        load_model(folder / "sb3_sac.zip")
    with pytest.raises(ValueError, match="pickle-based"):
        make_agent("sac-her", model=folder / "sb3_sac.zip")
    assert detect_algo(folder / "sb3_sac.zip") == "sac-her"  # read from its JSON, no pickle
    agent = make_agent("sac-her", model=folder / "sb3_sac.zip", trust_model=True)
    np.testing.assert_allclose(agent.predict(obs)[0], expected["sac"], rtol=1e-6)
    # Converted once, it loads without trust and acts the same.
    converted = save_model(load_model(folder / "sb3_sac.zip", trust=True), folder / "conv.zip")
    again = load_model(converted).predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(again, agent.predict(obs)[0])


def test_a_model_of_another_algorithm_is_refused_by_name(saved_models):
    folder, _, _ = saved_models
    with pytest.raises(ValueError, match="holds a sac-her model, not a ppo one"):
        make_agent("ppo", model=folder / "sac.zip")
    with pytest.raises(ValueError, match="holds a ppo model, not a sac-her one"):
        load_model(folder / "ppo.zip", algo="sac-her")
