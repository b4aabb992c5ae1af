"""Soak of the env's contract: random valid configs, counted failures of every kind.

Three runs, each over configs drawn at random across the full valid range of every
:class:`~autopark_env.config.EnvConfig` field, the vehicle's and the scene's included
(log-uniform over wide ranges, and one end of a range every so often, so the extremes come
up: speed and acceleration ratios of 100, position scales of a millimetre, aisles of
2.5 m, lateral offsets of 2 m, 45 deg yaw offsets, 40 parked cars, cars 1-12 m long):

* ``--episodes`` ground-truth episodes driven by random actions, held for a random
  number of steps so the car reaches its speed limits (at most ``--max-steps``);
* ``--lidar-episodes`` episodes with LiDAR perception and a random LiDAR, the same way (a
  quarter of them with ``perception="scan"``: the classified returns only, no pipeline);
* ``--expert-episodes`` episodes of the expert (``make_agent("expert")``, driven by
  :func:`agents.evaluation.episode.rollout`, at most ``--expert-max-steps``).

Counted per run: episodes, steps, exceptions (at make, reset or step; the first few
messages kept), observations outside ``observation_space``, observations holding a NaN,
and starts in collision (the env's collision checker at the reset pose: touching an
obstacle or leaving the bounds). Every count but episodes and steps must be 0. A config
draw refused with a ``ValueError`` before its episode (by :class:`EnvConfig`'s validation,
or by the expert, whose method cannot park every car) is drawn again and listed apart.

    python benchmarks/soak.py --seed 0 --json runs/soak.json
    python benchmarks/soak.py --episodes 200 --lidar-episodes 10 --expert-episodes 4
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

import autopark_env  # noqa: F401  (registers the envs)
from agents.files import write_json
from autopark_env.config import EnvConfig

ENV_IDS = {
    "parallel": "autopark/ParallelParking-v0",
    "perpendicular": "autopark/PerpendicularParking-v0",
    "random": "autopark/Parking-v0",
}


@dataclass
class Args:
    seed: int = 0
    """Seed of the config draws; episode i of a run uses seed + i."""
    episodes: int = 10_000
    """Ground-truth episodes with random actions."""
    lidar_episodes: int = 200
    """LiDAR-perception episodes with random actions."""
    expert_episodes: int = 200
    """Episodes of the expert."""
    max_steps: int = 200
    """Time limit of a random-action episode [steps] (most end earlier, on contact)."""
    expert_max_steps: int = 1000
    """Time limit of an expert episode [steps] (the registry's: time to search and park)."""
    json: str | None = None
    """Write the counts to this JSON file."""


@dataclass
class Counts:
    """What one run found."""

    run: str
    episodes: int = 0
    steps: int = 0
    exceptions: int = 0
    out_of_space: int = 0
    nans: int = 0
    starts_in_collision: int = 0
    rejections: dict = field(default_factory=dict)
    """Config draws refused with a ``ValueError`` before the episode (by validation or by
    the expert), by the first words of the message; drawn again, not a failure."""
    wall_s: float = 0.0
    examples: list = field(default_factory=list)
    """The first few failures: what, where, the episode's seed and config."""

    def reject(self, exc: Exception) -> None:
        """Count a config draw refused before its episode, by the message's first words."""
        why = re.sub(r"-?\d[\d.e+-]*", "#", " ".join(str(exc).split()[:10]))
        self.rejections[why] = self.rejections.get(why, 0) + 1

    def note(self, what: str, seed: int, config: dict, detail: str) -> None:
        if len(self.examples) < 5:
            self.examples.append(
                {"what": what, "seed": seed, "detail": detail, "config": repr(config)}
            )


# Random configs ---------------------------------------------------------------------------
def _uniform(rng: np.random.Generator, low: float, high: float, edge: float = 0.1) -> float:
    """Uniform in [low, high], or (with probability ``edge``) one of its ends."""
    if rng.uniform() < edge:
        return float(low if rng.uniform() < 0.5 else high)
    return float(rng.uniform(low, high))


def _log_uniform(rng: np.random.Generator, low: float, high: float, edge: float = 0.1) -> float:
    value = math.exp(_uniform(rng, math.log(low), math.log(high), edge))
    return float(min(max(value, low), high))  # exp(log(x)) may round past x


def _interval(rng: np.random.Generator, low: float, high: float) -> tuple[float, float]:
    """A random (min, max) within [low, high]; now and then a single value or the whole range."""
    u = rng.uniform()
    if u < 0.1:
        return (low, high)
    if u < 0.2:
        v = _uniform(rng, low, high, edge=0.5)
        return (v, v)
    a, b = sorted(_uniform(rng, low, high) for _ in range(2))
    return (a, b)


def _int_interval(rng: np.random.Generator, low: int, high: int) -> tuple[int, int]:
    a, b = sorted(int(rng.integers(low, high + 1)) for _ in range(2))
    return (a, b)


def random_vehicle(rng: np.random.Generator) -> dict:
    """VehicleParams fields: a car 1-12 m long and 0.3-4 m wide, limits across wide ranges."""
    length = _uniform(rng, 1.0, 12.0)
    wheelbase = length * _uniform(rng, 0.3, 0.95)
    front = (length - wheelbase) * _uniform(rng, 0.0, 1.0)
    return {
        "length": length,
        "width": _uniform(rng, 0.3, min(length, 4.0)),
        "wheelbase": wheelbase,
        "front_overhang": front,
        "rear_overhang": max(length - wheelbase - front, 0.0),
        "max_steer": _uniform(rng, 0.05, math.radians(79.9)),
        "max_steer_rate": _log_uniform(rng, 0.01, 10.0),
        "max_speed": _log_uniform(rng, 0.1, 15.0),
        "max_reverse_speed": _log_uniform(rng, 0.1, 15.0),
        "max_acceleration": _log_uniform(rng, 0.05, 10.0),
        "max_deceleration": _log_uniform(rng, 0.05, 10.0),
        "height": _uniform(rng, 0.5, 4.0),
    }


def random_scene(rng: np.random.Generator) -> dict:
    """SceneConfig fields across their whole valid ranges."""
    before = _int_interval(rng, 1, 20)
    after = _int_interval(rng, 1, 20)
    return {
        "parallel_slot_length": _interval(rng, 0.8, 4.0),
        "perpendicular_slot_width": _interval(rng, 0.8, 4.0),
        "parallel_aisle_width": _interval(rng, 2.5, 20.0),
        "perpendicular_aisle_width": _interval(rng, 2.5, 20.0),
        "cars_before_slot": before,
        "cars_after_slot": after,
        "trees": _int_interval(rng, 0, 20),
        "poles": _int_interval(rng, 0, 20),
        "near_longitudinal_offset": _interval(rng, -5.0, 5.0),
        "near_lateral_offset": _interval(rng, -2.0, 2.0),
        "near_yaw_offset_deg": _uniform(rng, 0.0, 45.0),
        "search_start_distance": _interval(rng, 0.5, 30.0),
    }


def random_lidar(rng: np.random.Generator) -> dict:
    """LidarConfig fields: coarse to fine resolutions, few to many lasers, any mounting."""
    n_lasers = int(rng.integers(1, 33))
    lo = _uniform(rng, -89.0, 0.0)
    hi = _uniform(rng, lo + 0.1 * n_lasers, 89.0) if lo + 0.1 * n_lasers < 89.0 else 89.0
    min_range = _uniform(rng, 0.0, 3.0)
    return {
        "azimuth_resolution_deg": _log_uniform(rng, 0.1, 10.0),
        "elevation_angles_deg": tuple(np.linspace(lo, hi, n_lasers).tolist()),
        "mount_x": _uniform(rng, -10.0, 10.0),
        "mount_y": _uniform(rng, -10.0, 10.0),
        "mount_height": _uniform(rng, 0.01, 10.0),
        "mount_yaw_deg": _uniform(rng, -180.0, 180.0),
        "min_range": min_range,
        "max_range": _uniform(rng, min_range + 0.5, 1000.0),
        "range_noise_std": _uniform(rng, 0.0, 1.0),
        "dropout": _uniform(rng, 0.0, 0.99),
        "intensity_noise_std": _uniform(rng, 0.0, 1.0),
    }


def random_config(rng: np.random.Generator, perception: str = "ground_truth") -> dict:
    """An env config dict drawn across the valid ranges; ``ValueError`` if :class:`EnvConfig`
    rejects the combination (a car too wide for an aisle the scene can draw, say)."""
    policy = _log_uniform(rng, 0.5, 100.0)
    substeps = int(rng.integers(1, min(10, int(1000.0 / policy)) + 1))
    config = {
        "kind": str(rng.choice(["parallel", "perpendicular", "random"])),
        "start": str(rng.choice(["near", "search"])),
        "perception": perception,
        "action_mode": str(rng.choice(["acceleration", "pedals"])),
        "vehicle": random_vehicle(rng) if rng.uniform() < 0.8 else "default",
        "scene": random_scene(rng) if rng.uniform() < 0.8 else {},
        "policy_frequency": policy,
        "simulation_frequency": policy * substeps,
        "steering_lag_s": _uniform(rng, 0.0, 2.0),
        "pedal_lag_s": _uniform(rng, 0.0, 2.0),
        "localization_noise_m": _uniform(rng, 0.0, 5.0, edge=0.3),
        "localization_noise_deg": _uniform(rng, 0.0, 45.0, edge=0.3),
        "rectangle_noise_m": _uniform(rng, 0.0, 5.0, edge=0.3),
        "observation_rectangles": int(rng.integers(0, 65)),
        "position_scale_m": _log_uniform(rng, 1e-3, 1000.0),
        "success_position_m": _uniform(rng, 1e-3, 5.0),
        "success_heading_deg": _uniform(rng, 1e-3, 90.0),
        "success_speed_mps": _uniform(rng, 1e-3, 1.0),
        "slot_tolerance_m": _uniform(rng, 0.0, 1.0),
        "reward_weights": tuple(_uniform(rng, 0.0, 10.0) for _ in range(4)),
        "reward_p": _uniform(rng, 1e-3, 2.0),
        "collision_penalty": _log_uniform(rng, 1e-3, 1e6),
        "success_reward": _log_uniform(rng, 1e-3, 1e6),
    }
    if perception == "lidar":
        config["lidar"] = random_lidar(rng) if rng.uniform() < 0.7 else {}
        # A quarter of the LiDAR episodes classify the returns only (no pipeline, no goal).
        if rng.uniform() < 0.25:
            config["perception"] = "scan"
            config["expose_scan"] = str(rng.choice(["info", "observation"]))
        else:
            config["expose_scan"] = str(rng.choice(["none", "info", "observation"]))
        config["lidar_rate_hz"] = policy * _uniform(rng, 0.01, 1.0)
    else:
        config["lidar_rate_hz"] = _log_uniform(rng, 0.01, 100.0)
    EnvConfig.from_dict(config)  # ValueError: a combination validation rejects
    return config


# Episodes -----------------------------------------------------------------------------------
def _check_observation(counts: Counts, space, obs, seed: int, config: dict, step: int) -> None:
    nan = any(np.isnan(np.asarray(v, dtype=np.float64)).any() for v in obs.values())
    if nan:
        counts.nans += 1
        counts.note("nan", seed, config, f"step {step}")
    if not space.contains(obs):
        counts.out_of_space += 1
        counts.note("out_of_space", seed, config, f"step {step}: {_outside(space, obs)}")


def _outside(space, obs) -> str:
    """Which entries of ``obs`` lie outside the Dict ``space``, for the report."""
    parts = []
    for key, sub in space.spaces.items():
        value = np.asarray(obs[key])
        bad = np.argwhere((value < sub.low) | (value > sub.high) | np.isnan(value))
        if len(bad):
            idx = tuple(bad[0])
            parts.append(f"{key}{list(idx)}={value[idx]} not in [{sub.low[idx]}, {sub.high[idx]}]")
    return "; ".join(parts) or "dtype or shape"


class _HeldRandomActions:
    """Random actions, each held for 1-20 steps; a third of them at the corners of the box."""

    def __init__(self, space, rng: np.random.Generator) -> None:
        self.space, self.rng = space, rng
        self.action, self.left = None, 0

    def __call__(self) -> np.ndarray:
        if self.left == 0:
            low, high = self.space.low, self.space.high
            if self.rng.uniform() < 1 / 3:
                a = np.where(self.rng.uniform(size=low.shape) < 0.5, low, high)
            else:
                a = self.rng.uniform(low, high)
            self.action = a.astype(np.float32)
            self.left = int(self.rng.integers(1, 21))
        self.left -= 1
        return self.action


def random_episode(counts: Counts, config: dict, seed: int, max_steps: int) -> bool:
    """One episode of random held actions, every observation checked; True (ran)."""
    env = None
    where = "make"
    try:
        env = gym.make(ENV_IDS[config["kind"]], config=config, max_episode_steps=max_steps)
        where = "reset"
        obs, _ = env.reset(seed=seed)
        space = env.observation_space
        _count_start(counts, env, obs, seed, config)
        actions = _HeldRandomActions(env.action_space, np.random.default_rng(seed))
        where = "step"
        for step in range(1, max_steps + 1):
            obs, _, terminated, truncated, _ = env.step(actions())
            counts.steps += 1
            _check_observation(counts, space, obs, seed, config, step)
            if terminated or truncated:
                break
    except Exception as exc:  # noqa: BLE001 (counted and reported, not hidden)
        counts.exceptions += 1
        counts.note(f"exception at {where}", seed, config, _describe(exc))
    finally:
        if env is not None:
            env.close()
    return True


def expert_episode(counts: Counts, config: dict, seed: int, max_steps: int) -> bool:
    """One episode of the expert, through the project's one episode loop.

    False, and nothing counted, when the expert refuses the config at construction with a
    ``ValueError`` (the paper's method cannot park some vehicles: a turning radius too small
    for its two-arc exit, say); the caller draws another.
    """
    from agents.evaluation.episode import rollout
    from agents.policies.registry import make_agent

    try:
        agent = make_agent("expert", env_config=config, seed=seed)
    except ValueError as exc:
        counts.reject(exc)
        return False
    env = None
    where = "make"
    try:
        env_config = {**config, **agent.env_overrides}
        env = gym.make(ENV_IDS[config["kind"]], config=env_config, max_episode_steps=max_steps)
        space = env.observation_space

        def on_reset(obs, info) -> None:
            _count_start(counts, env, obs, seed, config)

        def on_step(step) -> None:
            counts.steps += 1
            _check_observation(counts, space, step.next_observation, seed, config, step.index + 1)

        where = "episode"
        rollout(env, agent, seed, on_reset=on_reset, on_step=on_step)
    except Exception as exc:  # noqa: BLE001
        counts.exceptions += 1
        counts.note(f"exception at {where}", seed, config, _describe(exc))
    finally:
        if env is not None:
            env.close()
    return True


def _count_start(counts: Counts, env, obs, seed: int, config: dict) -> None:
    """Count an episode that reset: its first observation and its start pose."""
    counts.episodes += 1
    _check_observation(counts, env.observation_space, obs, seed, config, 0)
    base = env.unwrapped
    if base.collision_checker.check(*base.rear_axle_pose):
        counts.starts_in_collision += 1
        counts.note("start_in_collision", seed, config, str(base.rear_axle_pose))


def _describe(exc: Exception) -> str:
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    return f"{type(exc).__name__}: {exc} ({Path(frame.filename).name}:{frame.lineno})"


def run(name: str, stream: int, n: int, args: Args, perception: str, episode, max_steps: int):
    """``n`` episodes of ``episode``; configs from the generator ``(seed, stream)``."""
    counts = Counts(run=name)
    rng = np.random.default_rng([args.seed, stream])
    t0 = time.perf_counter()
    for i in range(n):
        while True:
            try:
                config = random_config(rng, perception)
            except ValueError as exc:
                counts.reject(exc)
                continue
            if episode(counts, config, args.seed + i, max_steps):
                break
        if (i + 1) % max(1, n // 10) == 0:
            elapsed = time.perf_counter() - t0
            print(f"{name}: {i + 1}/{n} episodes, {elapsed:.0f} s", file=sys.stderr, flush=True)
    counts.wall_s = time.perf_counter() - t0
    return counts


COLUMNS = ("episodes", "steps", "exceptions", "out_of_space", "nans", "starts_in_collision")


def print_table(results: list[Counts]) -> None:
    print(f"{'run':14s} " + " ".join(f"{c:>19s}" for c in COLUMNS) + f" {'wall s':>8s}")
    for r in results:
        cells = " ".join(f"{getattr(r, c):19d}" for c in COLUMNS)
        print(f"{r.run:14s} {cells} {r.wall_s:8.1f}")
    for r in results:
        for why, k in sorted(r.rejections.items(), key=lambda item: -item[1]):
            print(f"  {r.run}: {k} config draws refused before the episode (drawn again): {why}")
    for r in results:
        for ex in r.examples:
            print(f"  {r.run}: {ex['what']} (seed {ex['seed']}): {ex['detail']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--episodes", type=int, default=Args.episodes)
    parser.add_argument("--lidar-episodes", type=int, default=Args.lidar_episodes)
    parser.add_argument("--expert-episodes", type=int, default=Args.expert_episodes)
    parser.add_argument("--max-steps", type=int, default=Args.max_steps)
    parser.add_argument("--expert-max-steps", type=int, default=Args.expert_max_steps)
    parser.add_argument("--json", type=str, default=None)
    ns = parser.parse_args()
    args = Args(
        seed=ns.seed,
        episodes=ns.episodes,
        lidar_episodes=ns.lidar_episodes,
        expert_episodes=ns.expert_episodes,
        max_steps=ns.max_steps,
        expert_max_steps=ns.expert_max_steps,
        json=ns.json,
    )
    steps, expert_steps = args.max_steps, args.expert_max_steps
    t0 = time.perf_counter()
    results = [
        run("ground_truth", 0, args.episodes, args, "ground_truth", random_episode, steps),
        run("lidar", 1, args.lidar_episodes, args, "lidar", random_episode, steps),
        run("expert", 2, args.expert_episodes, args, "lidar", expert_episode, expert_steps),
    ]
    print_table(results)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, {"args": asdict(args), "results": [asdict(r) for r in results]})


if __name__ == "__main__":
    main()
