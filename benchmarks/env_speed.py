"""Speed of the autopark env against highway-env's ``parking-v0``, measured in the same run.

Random actions (the action space seeded), ground-truth perception, resets included in the
wall time, after a short untimed warm-up of each env (imports, compiled kernels). Prints, per env, agent steps per wall second and simulated seconds per wall
second (the two envs step different time spans: ours 1 / policy_frequency = 0.1 s,
parking-v0 1 / 5 s), and the ratios to parking-v0. Required: >= 20x on both.

    python benchmarks/env_speed.py --seed 0 --episodes 5 --json runs/env_speed.json
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym

import autopark_env  # noqa: F401  (registers the envs)
from agents.files import write_text


@dataclass
class Args:
    seed: int = 0
    """Seed of the first episode (episode i uses seed + i) and of the action sampler."""
    episodes: int = 5
    """Episodes per env."""
    json: str | None = None
    """Write the figures to this JSON file."""
    max_steps: int = 1000
    """Cap of the steps of one episode (both envs)."""
    ours: tuple[str, ...] = (
        "autopark/ParallelParking-v0",
        "autopark/PerpendicularParking-v0",
        "autopark/Parking-v0",
    )
    """The autopark ids measured."""


def measure(env_id: str, args: Args, **make_kwargs) -> dict:
    env = gym.make(env_id, **make_kwargs)
    env.action_space.seed(args.seed)
    base = env.unwrapped
    policy_dt = (
        1.0 / float(base.config["policy_frequency"])
        if isinstance(base.config, dict)
        else base.config.policy_dt
    )
    # Warm up outside the timing: imports, numba kernels loaded from their cache, pygame.
    env.reset(seed=args.seed)
    for _ in range(5):
        env.step(env.action_space.sample())
    steps = 0
    t0 = time.perf_counter()
    for ep in range(args.episodes):
        env.reset(seed=args.seed + ep)
        for _ in range(args.max_steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            if terminated or truncated:
                break
    wall = time.perf_counter() - t0
    env.close()
    return {
        "env_id": env_id,
        "episodes": args.episodes,
        "steps": steps,
        "wall_s": wall,
        "policy_dt_s": policy_dt,
        "steps_per_s": steps / wall,
        "sim_s_per_wall_s": steps * policy_dt / wall,
        "us_per_step": 1e6 * wall / steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--episodes", type=int, default=Args.episodes)
    parser.add_argument("--json", type=str, default=None)
    parser.add_argument("--max-steps", type=int, default=Args.max_steps)
    ns = parser.parse_args()
    args = Args(seed=ns.seed, episodes=ns.episodes, json=ns.json, max_steps=ns.max_steps)

    import highway_env  # noqa: F401  (registers parking-v0)

    # The machine may be shared: measure the anchor before and after ours and pool the two.
    before = measure("parking-v0", args)
    results = [measure(env_id, args) for env_id in args.ours]
    after = measure("parking-v0", args)
    steps, wall = before["steps"] + after["steps"], before["wall_s"] + after["wall_s"]
    anchor = {
        **before,
        "episodes": 2 * args.episodes,
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "sim_s_per_wall_s": steps * before["policy_dt_s"] / wall,
        "us_per_step": 1e6 * wall / steps,
        "steps_per_s_before_after": (before["steps_per_s"], after["steps_per_s"]),
    }
    print(
        f"parking-v0 steps/s before / after ours: {before['steps_per_s']:.0f} / "
        f"{after['steps_per_s']:.0f} (pooled below)"
    )
    print(
        f"{'env':36s} {'steps':>7s} {'steps/s':>9s} {'sim s/s':>9s} {'us/step':>9s} "
        f"{'x steps':>8s} {'x sim':>7s}"
    )
    for r in [anchor, *results]:
        r["ratio_steps"] = r["steps_per_s"] / anchor["steps_per_s"]
        r["ratio_sim_time"] = r["sim_s_per_wall_s"] / anchor["sim_s_per_wall_s"]
        print(
            f"{r['env_id']:36s} {r['steps']:7d} {r['steps_per_s']:9.0f} "
            f"{r['sim_s_per_wall_s']:9.1f} {r['us_per_step']:9.1f} "
            f"{r['ratio_steps']:7.1f}x {r['ratio_sim_time']:6.1f}x"
        )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        report = {"args": asdict(args), "anchor": anchor, "results": results}
        write_text(path, json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
