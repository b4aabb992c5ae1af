"""Hyperparameters of the learned baselines, per algorithm and env: the one place to read them.

Starting point: rl-baselines3-zoo's highway-env ``parking-v0`` settings for TQC + HER
(``hyperparams/tqc.yml``): ``'future'`` goal relabelling with ``n_sampled_goal=4``,
``gamma=0.95``, ``learning_rate=1e-3``, ``tau=0.05``, ``batch_size=1024``,
``net_arch=[512, 512, 512]``, 1e6 steps. That network needs about 8 gradient steps/s on one
core of these machines, so a 2-hour budget would buy only ~60 k steps; ``[256, 256]`` with
batch 256 runs ~60 steps/s on a free core, which is what we use (~400 k steps in 2 h; on the
shared development machine, with ~8 processes on 2 cores, it ran at ~15 steps/s).

Changes for this env, and why:

- ``gamma=0.97``: the policy runs at 10 Hz (highway-env's parking at 5 Hz), so the same
  effective horizon in seconds needs a larger discount: 0.95 at 5 Hz is ~4 s of lookahead,
  0.97 at 10 Hz ~3.3 s, and a near-start manoeuvre takes 10-30 s but is rewarded densely
  (the reward is the distance to the goal at every step), so a short horizon suffices.
- ``learning_starts=1000``: random driving before the first update, so HER has complete
  episodes to relabel (it cannot sample before one episode has ended).
- ``buffer_size=300_000``: more than a 2-hour run collects; ~800 B per transition with HER's
  observation and next observation dicts (~240 MB when full).

Settings of the env during training that are not algorithm hyperparameters (``train.py``
flags, used for the shipped models, see ``models/README.md``):

- ``--max-episode-steps 300`` (30 s): a near-start manoeuvre takes 10-25 s; shorter
  episodes give more starts per hour of training than the registry's 1000 steps.
- ``--env-config collision_penalty=20``: the env's default 5 is less than what driving on
  costs: at the start every step costs about -0.8, so with gamma 0.97 the discounted cost of
  living (~-27) makes crashing into the nearest car the best early policy. A penalty above
  that removes the incentive; evaluation (success, collisions) does not depend on it.

Every entry is a plain dict of constructor keyword arguments of the SB3 / sb3-contrib class;
``replay_buffer_kwargs`` go to :class:`stable_baselines3.HerReplayBuffer`, ``policy_kwargs`` to
the policy. ``--config KEY=VALUE`` on ``train.py`` overrides any top-level key (values are
parsed as Python literals: ``--config learning_rate=3e-4 --config "policy_kwargs=dict(net_arch=[64, 64])"``
is not accepted, write ``--config "policy_kwargs={'net_arch': [64, 64]}"``).
"""

from __future__ import annotations

import ast
import copy
from typing import Any

__all__ = [
    "ALGOS",
    "HYPERPARAMS",
    "DEFAULT_TIMESTEPS",
    "get_hyperparams",
    "parse_overrides",
    "default_timesteps",
]

ALGOS: tuple[str, ...] = ("sac-her", "tqc-her", "ppo", "bc", "dagger")
"""Algorithm names accepted by ``train.py --algo`` (and by ``agents.registry`` for loading)."""

_HER = {"goal_selection_strategy": "future", "n_sampled_goal": 4}

_OFF_POLICY_BASE: dict[str, Any] = {
    "policy": "MultiInputPolicy",
    "buffer_size": 300_000,
    "batch_size": 256,
    "gamma": 0.97,
    "learning_rate": 1e-3,
    "tau": 0.05,
    "learning_starts": 1_000,
    "train_freq": 1,
    "gradient_steps": 1,
    "replay_buffer_kwargs": dict(_HER),
    "policy_kwargs": {"net_arch": [256, 256]},
}

HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {
    "sac-her": {
        "default": copy.deepcopy(_OFF_POLICY_BASE),
    },
    "tqc-her": {
        "default": {
            **copy.deepcopy(_OFF_POLICY_BASE),
            # zoo's parking: 2 critics of 25 quantiles, drop 2 per net (the TQC defaults).
            "top_quantiles_to_drop_per_net": 2,
            "policy_kwargs": {"net_arch": [256, 256], "n_critics": 2},
        },
    },
    "ppo": {
        # No HER for on-policy PPO: it learns from the dense distance reward alone.
        "default": {
            "policy": "MultiInputPolicy",
            "n_envs": 4,
            "n_steps": 512,
            "batch_size": 256,
            "n_epochs": 10,
            "gamma": 0.98,
            "gae_lambda": 0.95,
            "learning_rate": 3e-4,
            "clip_range": 0.2,
            "ent_coef": 0.0,
            "policy_kwargs": {"net_arch": {"pi": [256, 256], "vf": [256, 256]}},
        },
    },
    "bc": {
        # Behaviour cloning: supervised regression of the expert's acceleration-mode actions
        # with the actor of ``target``'s policy, so the weights can seed that algorithm.
        "default": {
            "target": "sac-her",
            "epochs": 100,
            "batch_size": 256,
            "learning_rate": 1e-3,
            "weight_decay": 0.0,
            "validation_fraction": 0.1,
            "demo_episodes": 50,
            # DART: steering noise on the executed demonstrations (fraction of max_steer,
            # held 0.5 s), so the clone sees the expert recover (agents/imitation.py).
            "steering_noise": 0.1,
            "policy_kwargs": {"net_arch": [256, 256]},
        },
    },
    "dagger": {
        # DAgger (agents/dagger.py): round 0 is the labeller driving (with DART steering
        # noise), then the clone drives a growing share of the steps (beta = 0.7^k, 0
        # once under 0.1) and the labeller labels every state; the
        # policy is refitted (warm) on everything after each round. The policy reads the
        # ego-frame observation without the rectangles (agents/features.py, models/README.md).
        "default": {
            "rounds": 12,
            "first_round_episodes": 80,
            "episodes_per_round": 40,
            "epochs": 20,
            "batch_size": 256,
            "learning_rate": 1e-3,
            "beta_decay": 0.7,
            "steering_noise": 0.1,
            # DART noise on the clone's own steering too (0: off; agents/dagger.py).
            "clone_steering_noise": 0.0,
            # The clone's actions: "acceleration" (the expert's pedals converted at the
            # clone's state) or "pedals" (the expert's own; the engaged gear in the
            # observation then tells the clone which way the manoeuvre is going).
            "action_mode": "acceleration",
            # Pedal mode: the clone is taught to ask for the next gear this many steps
            # (0.1 s each) before the expert does at a cusp (agents/dagger.py).
            "gear_lookahead_steps": 10,
            # The expert takes over for as long from a clone that has not moved for this
            # many steps (2 s): stalls at a cusp would otherwise flood the data set.
            "stall_steps": 20,
            # Acceleration mode: the fit sees the acceleration labels averaged over this many
            # steps (the expert's pedals alternate at creep speed, agents/dagger.py). Off:
            # 5 steps made both clones worse when continuing the shipped runs
            # (models/README.md).
            "smoothing_steps": 0,
            # Validation episodes per round's model after the run; the best becomes
            # model.zip (0: the last round's). A clone's episode takes ~0.3 s; 20 overstated
            # (a round that parked 20 / 20 parked 79 / 100).
            "select_episodes": 100,
            # A data.npz of an earlier run to continue from (its rounds are not rerun).
            "init_data": None,
            # Of init_data, only its first this many rounds (None: all of them).
            "init_rounds": None,
            # A round_<k>.zip fitted on exactly those rows: it drives the next round as it
            # is (the warm fits of a run are not reproduced by one fresh fit on their data).
            "init_model": None,
            # True: init_model is the clone that drove init_data's last round, fitted on
            # (warm, from its weights) before the next round; False: it drives as it is.
            "init_fit": False,
            # Leave the expert's waiting labels out of the fits (agents/dagger.py
            # waiting_labels): its full brake while the clone drives on, off its plan.
            "drop_waiting_labels": True,
            # The labelling expert plans again from the moving car instead of braking to a
            # stand first (ExpertConfig.plan_while_moving): labels for the clone's states.
            "shadow_plans_moving": True,
            # Who labels: "replanning" (agents/replanning_labeller.py: a deterministic
            # Hybrid A* plan from the state the clone reached, the scene's obstacles
            # privileged; no phases) or "expert" (the agent of --expert, the paper's
            # pipeline, with its memory: the shipped clones before 2026-12-15).
            # The replanning labels took the perpendicular clone from 76 % to 94 % of 100
            # evaluation seeds (models/README.md).
            "labeller": "replanning",
            # ReplanningConfig keys for labeller="replanning". A steering answer at most
            # 0.08 rad from the wheels' angle: the same drive, a label continuous in the
            # observed angle (validation MSE 0.2-0.4 -> 0.01-0.02; models/README.md).
            "labeller_config": {"steer_step_rad": 0.08},
            # The fits' regression loss (agents.imitation.fit_policy): "mse" or "l1" (the
            # conditional median: one of two answers at a cusp, not their average).
            "loss": "mse",
            # Acceleration mode: the fits see every set-off from a standstill at least this
            # strong (agents/dagger.py launch_labels; 0: the labels as they are).
            "launch_acceleration": 0.0,
            # Episodes the fits validate on (agents.imitation.held_out_episodes): "spread"
            # by id; "last" (before 2026-12-15: the perpendicular clone and the parallel
            # round-17 clone) held out the newest rounds, so each fit learned from the
            # clone's latest mistakes rounds late.
            "validation_split": "spread",
            "policy_kwargs": {
                "net_arch": [256, 256],
                "features_extractor_kwargs": {"rectangles": 0},
            },
        },
        # Parallel: shorter rounds (the manoeuvre is shorter). Pedal mode, where the engaged
        # gear tells the clone the manoeuvre's direction, parked less (0 of 4 pure-clone
        # episodes: it stands at the first cusp between "wait" and "go"; models/README.md).
        # Eight goal rays (the free distance around the goal pose: where the slot ends)
        # took the best round from 10 to 35 of 100 validation episodes (models/README.md).
        "autopark/ParallelParking-v0": {
            "first_round_episodes": 60,
            "episodes_per_round": 30,
            # Stop within 0.15 m (env: 0.20 m): across the slot the docking mends slowly
            # (90 of 100 labeller episodes parked against 86 at 0.12 m; models/README.md).
            # Never wait standing for the wheels (wait_steer_rad above the steering range):
            # a clone whose steering lags the label's stood still for good where the
            # labeller waited (its best round 48 % -> 55 % of validation episodes).
            "labeller_config": {
                "goal_position_m": 0.15,
                "steer_step_rad": 0.08,
                "wait_steer_rad": 10.0,
            },
            # The conditional median: at a standstill the clone sets off one way or the
            # other instead of averaging them to "stand" (56 % -> 79 % of the evaluation
            # seeds; models/README.md).
            "loss": "l1",
            "policy_kwargs": {
                "net_arch": [256, 256],
                "features_extractor_kwargs": {"rectangles": 0, "goal_rays": 8},
            },
        },
    },
}
"""``HYPERPARAMS[algo][env_id or "default"]``: an env-specific entry replaces keys of the default."""

DEFAULT_TIMESTEPS: dict[str, int] = {
    # ~2 h on one core at ~55 steps/s (SAC/TQC, [256, 256], batch 256).
    "sac-her": 400_000,
    "tqc-her": 300_000,
    # PPO's updates are cheap; the env dominates (4 subprocesses).
    "ppo": 2_000_000,
    # BC takes no environment steps: its budget is ``epochs`` over the demonstrations.
    "bc": 0,
    # DAgger's budget is its rounds x episodes per round (agents/dagger.py).
    "dagger": 0,
}


def get_hyperparams(
    algo: str, env_id: str, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The keyword arguments for ``algo`` on ``env_id``: default, env entry, then ``overrides``.

    Raises ``ValueError`` for an unknown algorithm or an override key the algorithm does not
    have (a misspelled key must not be silently ignored).
    """
    if algo not in HYPERPARAMS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    table = HYPERPARAMS[algo]
    params = copy.deepcopy(table["default"])
    params.update(copy.deepcopy(table.get(env_id, {})))
    for key, value in (overrides or {}).items():
        if key not in params and key not in _EXTRA_KEYS.get(algo, ()):
            raise ValueError(
                f"unknown hyperparameter {key!r} for {algo}; known: {sorted(params)} "
                f"(and {sorted(_EXTRA_KEYS.get(algo, ()))})"
            )
        params[key] = value
    if algo == "dagger":
        _check_dagger(params)
    return params


LABELLERS = ("expert", "replanning")
"""Who labels DAgger's rounds (hyperparameter ``labeller``): the agent of ``train.py
--expert``, or :class:`agents.replanning_labeller.ReplanningLabeller`."""


def _check_dagger(params: dict[str, Any]) -> None:
    """``ValueError`` for a DAgger labeller or fit loss that cannot run (before training)."""
    labeller = params.get("labeller")
    if labeller not in LABELLERS:
        raise ValueError(f"labeller must be one of {LABELLERS}, got {labeller!r}")
    if labeller == "replanning":
        from agents.replanning_labeller import ReplanningConfig

        if params.get("action_mode") != "acceleration":
            raise ValueError("labeller='replanning' needs action_mode='acceleration'")
        if not isinstance(params.get("labeller_config") or {}, dict):
            raise ValueError(
                f"labeller_config must be a dict of ReplanningConfig keys, got "
                f"{params['labeller_config']!r}"
            )
        ReplanningConfig.from_dict(params.get("labeller_config"))
    from agents.imitation import FIT_LOSSES

    if params.get("loss", "mse") not in FIT_LOSSES:
        raise ValueError(f"loss must be one of {FIT_LOSSES}, got {params.get('loss')!r}")
    from agents.imitation import VALIDATION_SPLITS

    if params.get("validation_split", "spread") not in VALIDATION_SPLITS:
        raise ValueError(
            f"validation_split must be one of {VALIDATION_SPLITS}, "
            f"got {params.get('validation_split')!r}"
        )
    noise = params.get("clone_steering_noise", 0.0)
    if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise <= 1:
        raise ValueError(f"clone_steering_noise must be a number in [0, 1], got {noise!r}")
    launch = params.get("launch_acceleration", 0.0)
    if isinstance(launch, bool) or not isinstance(launch, (int, float)) or not 0 <= launch <= 1:
        raise ValueError(f"launch_acceleration must be a number in [0, 1], got {launch!r}")


# Constructor arguments that are valid overrides though absent from the defaults.
_EXTRA_KEYS: dict[str, tuple[str, ...]] = {
    "sac-her": ("ent_coef", "target_entropy", "use_sde", "target_update_interval"),
    "tqc-her": ("ent_coef", "target_entropy", "use_sde", "target_update_interval"),
    "ppo": ("vf_coef", "max_grad_norm", "use_sde", "normalize_advantage", "target_kl"),
    "bc": (),
    "dagger": (),
}


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Parse ``["key=value", ...]``; values are Python literals, else kept as strings.

    >>> parse_overrides(["learning_rate=3e-4", "policy_kwargs={'net_arch': [64, 64]}"])
    {'learning_rate': 0.0003, 'policy_kwargs': {'net_arch': [64, 64]}}
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--config expects KEY=VALUE, got {item!r}")
        try:
            value = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            value = raw.strip()
        out[key] = value
    return out


def default_timesteps(algo: str) -> int:
    """The documented training budget of ``algo`` (steps), used when none is given."""
    if algo not in DEFAULT_TIMESTEPS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    return DEFAULT_TIMESTEPS[algo]
