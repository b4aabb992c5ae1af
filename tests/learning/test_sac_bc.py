"""agents/learning/sac_bc.py and finetune.py: SAC + HER from a clone, held near it by a
behaviour-cloning term (train.py --algo sac-her-demo)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import autopark_env  # noqa: F401  (registers the envs)
from agents.learning.envs import make_env_config, make_vec_env
from agents.learning.finetune import clone_policy_kwargs, start_from_clone
from agents.learning.hyperparams import get_hyperparams
from agents.learning.rl import build_model
from agents.learning.runs import TrainConfig
from agents.learning.sac_bc import SACBC, actor_loss_with_bc
from agents.policies.features import EgoFrameFeatures
from agents.policies.registry import make_agent
from agents.policies.sb3 import load_model, save_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = "autopark/PerpendicularParking-v0"
CLONE_KWARGS = {
    "net_arch": [16, 16],
    "features_extractor_class": EgoFrameFeatures,
    "features_extractor_kwargs": {"rectangles": 0},
}


def _env():
    return make_vec_env(ENV_ID, make_env_config(), 1, 0, None, 12)


def _model(env, algo, policy_kwargs, **overrides):
    params = get_hyperparams(
        algo, ENV_ID, {"policy_kwargs": policy_kwargs, "batch_size": 8, **overrides}
    )
    return build_model(algo, env, params, seed=0)


@pytest.fixture(scope="module")
def clone_file(tmp_path_factory):
    """A saved 'clone': a small SAC actor whose input statistics are not the identity."""
    env = _env()
    clone = _model(env, "sac-her", CLONE_KWARGS)
    with torch.no_grad():
        extractor = clone.actor.features_extractor
        extractor.mean.copy_(torch.linspace(-1.0, 1.0, extractor.mean.numel()))
        extractor.std.copy_(torch.linspace(0.5, 2.0, extractor.std.numel()))
    path = save_model(clone, tmp_path_factory.mktemp("clone") / "clone.zip")
    env.close()
    return path


def test_the_bc_gradient_pulls_the_action_toward_the_demonstrated_one():
    rng = np.random.default_rng(0)
    policy = torch.tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32, requires_grad=True)
    demo = torch.tensor(rng.uniform(-1, 1, (32, 2)), dtype=torch.float32)
    q = torch.full((32, 1), -4.0)  # no gradient to the action through Q here
    log_prob = torch.zeros(32, 1)
    loss, bc = actor_loss_with_bc(log_prob, q, policy, demo, 0.01, bc_weight=0.5)
    (grad,) = torch.autograd.grad(loss, policy)
    # d/da of 0.5 * mean|Q| * mean ||a - d||^2 = 0.5 * 4 * 2 (a - d) / B: toward the demo.
    expected = 0.5 * 4.0 * 2.0 * (policy - demo).detach() / 32
    torch.testing.assert_close(grad, expected)
    step = policy.detach() - 0.1 * grad
    assert torch.all((step - demo).norm(dim=1) < (policy.detach() - demo).norm(dim=1))
    assert bc.item() == pytest.approx(((policy - demo) ** 2).sum(1).mean().item())


def test_bc_weight_zero_is_sacs_actor_loss():
    rng = np.random.default_rng(1)
    log_prob = torch.tensor(rng.normal(size=(16, 1)), dtype=torch.float32)
    q = torch.tensor(rng.normal(size=(16, 1)), dtype=torch.float32)
    policy = torch.tensor(rng.uniform(-1, 1, (16, 2)), dtype=torch.float32)
    demo = torch.zeros(16, 2)
    loss, _ = actor_loss_with_bc(log_prob, q, policy, demo, 0.3, bc_weight=0.0)
    assert torch.equal(loss, (0.3 * log_prob - q).mean())  # SB3's SAC.train line
    weighted, _ = actor_loss_with_bc(log_prob, q, policy, demo, 0.3, bc_weight=1.0)
    assert weighted.item() > loss.item()


def test_sacbc_training_moves_the_actor_toward_the_demonstrator(clone_file):
    """With a large weight, a few hundred updates bring the actor's action to a
    demonstrator that drives otherwise (a second network); at weight 0 SACBC is SAC."""
    env = _env()
    kwargs = clone_policy_kwargs(clone_file)
    model = _model(
        env, "sac-her-demo", kwargs, bc_weight=50.0, learning_rate=3e-3, learning_starts=24
    )
    demonstrator = _model(env, "sac-her", kwargs)
    torch.manual_seed(5)
    with torch.no_grad():
        for p in demonstrator.actor.parameters():
            p.add_(torch.randn_like(p))
    model.set_demonstrator(demonstrator.actor)
    model.learn(total_timesteps=40)  # fills the buffer (learning_starts 0: updates too)
    batch = model.replay_buffer.sample(64).observations

    def distance():
        with torch.no_grad():
            a = model.actor(batch, deterministic=True)
            d = model.demonstrator(batch, deterministic=True)
        return (a - d).pow(2).sum(1).mean().item()

    before = distance()
    model.train(gradient_steps=300, batch_size=64)
    assert distance() < 0.25 * before
    assert np.isfinite(model.logger.name_to_value["train/bc_distance"])
    env.close()


def test_the_started_actor_and_the_demonstrator_give_the_clones_actions(clone_file):
    env = _env()
    model = _model(env, "sac-her-demo", clone_policy_kwargs(clone_file))
    assert isinstance(model, SACBC) and model.bc_weight == 1.0
    clone = load_model(clone_file)
    start_from_clone(model, clone_file, initial_action_std=0.1)
    model.set_demonstrator(model.actor)
    obs = env.reset()
    for _ in range(5):
        a_model, _ = model.predict(obs, deterministic=True)
        a_clone, _ = clone.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a_model, a_clone)
        with torch.no_grad():
            tensor = model.policy.obs_to_tensor(obs)[0]
            demo = model.demonstrator(tensor, deterministic=True).numpy()
        np.testing.assert_array_equal(model.policy.unscale_action(demo), a_clone)
        obs, *_ = env.step(a_clone)
    for critic in (model.critic, model.critic_target):
        assert torch.equal(critic.features_extractor.std, clone.actor.features_extractor.std)
    _, log_std, _ = model.actor.get_action_dist_params(model.policy.obs_to_tensor(obs)[0])
    assert torch.allclose(log_std, torch.full_like(log_std, math.log(0.1)))
    # The demonstrator is a frozen copy: training the actor leaves it as it was.
    assert not any(p.requires_grad for p in model.demonstrator.parameters())
    assert model.demonstrator is not model.actor
    env.close()


def test_a_sacbc_model_saves_as_sac_and_loads_with_the_projects_loader(clone_file, tmp_path):
    env = _env()
    model = _model(env, "sac-her-demo", clone_policy_kwargs(clone_file), bc_weight=0.7)
    path = save_model(model, tmp_path / "demo.zip")
    loaded = load_model(path, algo="sac-her")
    assert type(loaded).__name__ == "SAC"
    obs = env.reset()
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    env.close()


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("bc_weight", -0.1),
        ("bc_weight", float("nan")),
        ("bc_weight", float("inf")),
        ("prefill_episodes", -1),
        ("critic_warmup_steps", 2.5),
        ("initial_action_std", 0.0),
        ("initial_action_std", 1.5),
    ],
)
def test_bad_demo_hyperparameters_raise_naming_them(key, value):
    with pytest.raises(ValueError, match=key):
        get_hyperparams("sac-her-demo", ENV_ID, {key: value})


def test_sac_her_demo_needs_a_clone():
    with pytest.raises(ValueError, match="init_from"):
        TrainConfig(algo="sac-her-demo", env=ENV_ID)
    with pytest.raises(ValueError, match="bc_weight"):
        SACBC("MultiInputPolicy", None, bc_weight=-1.0, _init_setup_model=False)


def test_tiny_sac_her_demo_run_writes_a_model_evaluate_py_drives(clone_file, tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train.py"),
            "--algo",
            "sac-her-demo",
            "--env",
            ENV_ID,
            "--init-from",
            str(clone_file),
            "--runs-dir",
            str(tmp_path),
            "--run-name",
            "run",
            "--total-timesteps",
            "300",
            "--max-episode-steps",
            "40",
            "--eval-episodes",
            "1",
            "--eval-max-episode-steps",
            "10",
            "--eval-freq",
            "150",
            "--eval-freq-episodes",
            "1",
            "--checkpoint-minutes",
            "0",
            "--no-progress",
            "--config",
            "batch_size=16",
            "--config",
            "prefill_episodes=2",
            "--config",
            "critic_warmup_steps=20",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "run"
    for name in ("model.zip", "best_model.zip", "eval.json", "prefill.json"):
        assert (run / name).is_file(), name
    assert json.loads((run / "prefill.json").read_text())["steps"] >= 2
    evaluation = json.loads((run / "eval.json").read_text())
    assert evaluation["episodes"][0]["agent"] == "sac-her"
    env = gym.make(ENV_ID, config=make_env_config())
    agent = make_agent(
        "sac-her",
        action_space=env.action_space,
        observation_space=env.observation_space,
        model=run / "best_model.zip",
    )
    obs, _ = env.reset(seed=3)
    action, _ = agent.predict(obs, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=np.float32))
