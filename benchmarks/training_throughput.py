"""Training throughput of the RL baselines: env steps/s and gradient steps/s, per setting.

The env alone steps thousands of times per second, so RL training time is the learner's:
this script measures, in one run, on the same training env (``start="near"``, ground
truth, acceleration mode, 300-step episodes):

- the env alone, random actions (the anchor: what training could reach at best);
- SAC + HER with Stable-Baselines3's own defaults (``MultiInputPolicy``'s flattening
  extractor, [256, 256], batch 256, one gradient step per env step);
- the project's SAC + HER and TQC + HER (:mod:`agents.learning.hyperparams`), and the
  project's SAC with one knob changed: two gradient steps per two env steps
  (``train_freq``), ``n_sampled_goal`` 8, two torch threads, [256, 256];
- PPO, the project's settings (4 envs, one subprocess each) against SB3's defaults (1 env,
  2048 steps).

Each setting first drives its ``learning_starts`` (untimed; SAC's first updates need
finished episodes), then is timed over ``--steps`` env steps of ``learn``. Prints env
steps/s, gradient steps/s and the ratio to SB3's defaults.

    python benchmarks/training_throughput.py --steps 1500 --json runs/training_throughput.json
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch

import autopark_env  # noqa: F401  (registers the envs)
from agents.files import write_text
from agents.learning.envs import make_env_config, make_vec_env
from agents.learning.hyperparams import get_hyperparams
from agents.learning.rl import build_model

ENV_ID = "autopark/PerpendicularParking-v0"
EPISODE_STEPS = 300

SB3_SAC_DEFAULTS: dict[str, Any] = {
    "policy": "MultiInputPolicy",
    "learning_starts": 1_000,  # SB3's 100 would sample HER before the first episode ends
    "replay_buffer_kwargs": {"goal_selection_strategy": "future", "n_sampled_goal": 4},
}
"""SB3's SAC defaults (buffer 1e6, batch 256, [256, 256], lr 3e-4, train_freq 1), HER's."""

SB3_PPO_DEFAULTS: dict[str, Any] = {"policy": "MultiInputPolicy", "n_envs": 1}


def env_alone(steps: int, seed: int) -> dict[str, float]:
    env = gym.make(ENV_ID, config=make_env_config(), max_episode_steps=EPISODE_STEPS)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    wall = time.perf_counter() - t0
    env.close()
    return {"env_steps_per_s": steps / wall, "gradient_steps_per_s": 0.0}


def train_speed(
    algo: str, params: dict[str, Any], steps: int, seed: int, threads: int
) -> dict[str, float]:
    torch.set_num_threads(threads)
    params = copy.deepcopy(params)
    n_envs = int(params.get("n_envs", 1)) if algo == "ppo" else 1
    env = make_vec_env(ENV_ID, make_env_config(), n_envs, seed, None, EPISODE_STEPS)
    try:
        model = build_model(algo, env, params, seed)
        warm = int(params.get("learning_starts", 0)) + 1 if algo != "ppo" else 0
        if warm:
            model.learn(total_timesteps=warm)
        updates = int(getattr(model, "_n_updates", 0))
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        wall = time.perf_counter() - t0
        done = int(model.num_timesteps) - warm
        gradient = int(getattr(model, "_n_updates", 0)) - updates
        if algo == "ppo":  # _n_updates counts epochs; minibatches are the gradient steps
            batches = -(-int(params.get("n_steps", 2048)) * n_envs // params.get("batch_size", 64))
            gradient *= batches
    finally:
        env.close()
        torch.set_num_threads(1)
    return {"env_steps_per_s": done / wall, "gradient_steps_per_s": gradient / wall}


def settings() -> list[tuple[str, str, dict[str, Any], int]]:
    """(name, algo, hyperparameters, torch threads) of each measured setting."""
    sac = get_hyperparams("sac-her", ENV_ID)

    def changed(**kwargs: Any) -> dict[str, Any]:
        out = copy.deepcopy(sac)
        for key, value in kwargs.items():
            if isinstance(value, dict):
                out[key] = {**out[key], **value}
            else:
                out[key] = value
        return out

    return [
        ("SB3 defaults: SAC + HER", "sac-her", SB3_SAC_DEFAULTS, 1),
        ("project: SAC + HER", "sac-her", sac, 1),
        ("project: TQC + HER", "tqc-her", get_hyperparams("tqc-her", ENV_ID), 1),
        ("SAC, train_freq 2, 2 grad steps", "sac-her", changed(train_freq=2, gradient_steps=2), 1),
        (
            "SAC, n_sampled_goal 8",
            "sac-her",
            changed(replay_buffer_kwargs={"n_sampled_goal": 8}),
            1,
        ),
        ("SAC, 2 torch threads", "sac-her", sac, 2),
        ("SAC, [256, 256]", "sac-her", changed(policy_kwargs={"net_arch": [256, 256]}), 1),
        ("SB3 defaults: PPO", "ppo", SB3_PPO_DEFAULTS, 1),
        ("project: PPO", "ppo", get_hyperparams("ppo", ENV_ID), 1),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="timed env steps per setting")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()
    if args.steps < 100:
        raise SystemExit("--steps must be >= 100")

    rows = [("env alone, random actions", "sac-her", env_alone(args.steps, args.seed))]
    for name, algo, params, threads in settings():
        rows.append((name, algo, train_speed(algo, params, args.steps, args.seed, threads)))
        print(f"measured: {name}", flush=True)
    # The anchor of an off-policy setting is SB3's SAC, of a PPO setting SB3's PPO.
    anchors = {algo: figures for name, algo, figures in rows if name.startswith("SB3 defaults")}
    anchors["tqc-her"] = anchors["sac-her"]
    print(f"{'setting':34s} {'env steps/s':>12s} {'grad steps/s':>13s} {'x SB3 default':>14s}")
    for name, algo, figures in rows:
        ratio = figures["env_steps_per_s"] / anchors[algo]["env_steps_per_s"]
        figures["ratio_to_sb3_default"] = ratio
        print(
            f"{name:34s} {figures['env_steps_per_s']:12.1f} "
            f"{figures['gradient_steps_per_s']:13.1f} {ratio:13.2f}x"
        )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        rows_out = {name: {"algo": algo, **figures} for name, algo, figures in rows}
        write_text(path, json.dumps({"args": vars(args), "rows": rows_out}, indent=2))


if __name__ == "__main__":
    main()
