"""Hyperparameters of the learned baselines, per algorithm and env: the one place to read them.

``HYPERPARAMS[algo]["default"]``, then ``HYPERPARAMS[algo][env_id]`` over it, then the
``--config KEY=VALUE`` overrides of ``train.py`` (values are Python literals:
``--config learning_rate=3e-4 --config "policy_kwargs={'net_arch': [64, 64]}"``). For
SAC/TQC/PPO a dict override is merged into the table's dict key by key, at every depth:
``"policy_kwargs={'features_extractor_kwargs': {'goal_rays': 8}}"`` keeps the table's
extractor class, its other arguments and the network.
SAC/TQC/PPO entries are keyword arguments of the SB3 / sb3-contrib class
(``replay_buffer_kwargs`` go to :class:`stable_baselines3.HerReplayBuffer`, ``policy_kwargs``
to the policy). BC and DAgger entries are fields of :class:`agents.learning.bc.BCConfig`
and :class:`agents.learning.dagger.DaggerConfig`: those dataclasses hold their defaults
(with a docstring per field) and reject an unknown key, so their tables list only what
differs per env.

Starting point: rl-baselines3-zoo's ``parking-v0`` entry for TQC + HER
(``hyperparams/tqc.yml``), with a smaller network and batch for one CPU core and a discount
for this env's 10 Hz policy.
"""

from __future__ import annotations

import copy
from typing import Any

from agents.policies.features import EgoFrameFeatures

__all__ = [
    "ALGOS",
    "CONFIG_ALGOS",
    "HYPERPARAMS",
    "DEFAULT_TIMESTEPS",
    "DEMO_KEYS",
    "get_hyperparams",
    "default_timesteps",
]

ALGOS: tuple[str, ...] = ("sac-her", "tqc-her", "ppo", "bc", "dagger", "sac-her-demo")
"""Algorithm names accepted by ``train.py --algo``."""

_HER = {"goal_selection_strategy": "future", "n_sampled_goal": 4}

_OFF_POLICY_BASE: dict[str, Any] = {
    "policy": "MultiInputPolicy",
    "buffer_size": 300_000,
    "batch_size": 256,
    # zoo's 0.95 at highway-env's 5 Hz; this policy runs at 10 Hz.
    "gamma": 0.97,
    "learning_rate": 1e-3,
    "tau": 0.05,
    # HER relabels finished episodes only: drive a few before the first update.
    "learning_starts": 1_000,
    "train_freq": 1,
    "gradient_steps": 1,
    "replay_buffer_kwargs": dict(_HER),
    "policy_kwargs": {
        # zoo's [512, 512, 512] with batch 1024 runs a few gradient steps/s on one core;
        # [256, 256] 27/s, [128, 128] 51/s, [64, 64] 55/s; 8 goal rays: 48 -> 30/s.
        "net_arch": [128, 128],
        # The goal and the nearest cars in the ego frame (the DAgger clones' input), the
        # goal read from desired_goal so that HER's relabelled goals reach the policy.
        "features_extractor_class": EgoFrameFeatures,
        "features_extractor_kwargs": {"rectangles": 4, "goal_from_desired": True},
    },
}

HYPERPARAMS: dict[str, dict[str, dict[str, Any]]] = {
    "sac-her": {
        "default": copy.deepcopy(_OFF_POLICY_BASE),
    },
    "sac-her-demo": {
        # SAC + HER from a clone (--init-from), BC term in the actor loss
        # (agents.learning.sac_bc); the network is the clone's (agents.learning.finetune).
        "default": {
            **copy.deepcopy(_OFF_POLICY_BASE),
            "learning_rate": 3e-4,
            # "auto" starts at 1 and pays the clone to drive at random.
            "ent_coef": "auto_0.01",
            # The clone's episodes are in the buffer: update from the first step.
            "learning_starts": 0,
            # TD3+BC's alpha 2.5 is 0.4; 1.0 holds the clone closer (a 94 % driver).
            "bc_weight": 1.0,
            # agents.learning.finetune, not SB3 arguments:
            "prefill_episodes": 20,
            "critic_warmup_steps": 5_000,
            "initial_action_std": 0.1,
        },
    },
    "tqc-her": {
        "default": {
            **copy.deepcopy(_OFF_POLICY_BASE),
            "top_quantiles_to_drop_per_net": 2,
            "policy_kwargs": {**copy.deepcopy(_OFF_POLICY_BASE["policy_kwargs"]), "n_critics": 2},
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
        "default": {},
    },
    "dagger": {
        "default": {},
        "autopark/ParallelParking-v0": {
            "first_round_episodes": 60,
            "episodes_per_round": 30,
            # Never wait standing for the wheels (wait_steer_rad above the steering range):
            # a clone whose steering lags the label's would stand where the labeller waits.
            "labeller_config": {
                "goal_position_m": 0.15,
                "steer_step_rad": 0.08,
                "wait_steer_rad": 10.0,
            },
            # The conditional median: at a standstill the clone sets off one way or the
            # other instead of averaging the two to "stand".
            "loss": "l1",
            "policy_kwargs": {
                "net_arch": [256, 256],
                "features_extractor_kwargs": {"rectangles": 0, "goal_rays": 8},
            },
        },
    },
}
"""``HYPERPARAMS[algo][env_id or "default"]``: an env-specific entry replaces keys of the default."""

DEMO_KEYS = ("prefill_episodes", "critic_warmup_steps", "initial_action_std")
"""The entries of ``sac-her-demo`` that :mod:`agents.learning.finetune` takes (not SB3's)."""

DEFAULT_TIMESTEPS: dict[str, int] = {
    "sac-her": 400_000,
    "sac-her-demo": 100_000,
    "tqc-her": 300_000,
    "ppo": 2_000_000,
    # BC's budget is its epochs over the demonstrations, DAgger's its rounds.
    "bc": 0,
    "dagger": 0,
}
"""Environment steps of a run when ``train.py --total-timesteps`` is not given."""

CONFIG_ALGOS = ("bc", "dagger")
"""Algorithms whose hyperparameters are the fields of a config dataclass, which checks the
keys itself."""


def get_hyperparams(
    algo: str, env_id: str, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The hyperparameters of ``algo`` on ``env_id``: default, env entry, then ``overrides``.

    SAC/TQC/PPO dict overrides merge into the table's dicts (:func:`_merged`). Raises
    ``ValueError`` for an unknown algorithm or, for SAC/TQC/PPO, an override key the
    algorithm does not have (a misspelled key must not be silently ignored; the BC and
    DAgger configs check theirs) or a value of another kind than the default's (a string
    for a number, a float for an integer).
    """
    if algo not in HYPERPARAMS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    table = HYPERPARAMS[algo]
    params = copy.deepcopy(table["default"])
    params.update(copy.deepcopy(table.get(env_id, {})))
    for key, value in (overrides or {}).items():
        if algo not in CONFIG_ALGOS and key not in params and key not in _EXTRA_KEYS[algo]:
            raise ValueError(
                f"unknown hyperparameter {key!r} for {algo}; known: {sorted(params)} "
                f"(and {sorted(_EXTRA_KEYS[algo])})"
            )
        if algo not in CONFIG_ALGOS and key in params:
            _check_like_default(algo, key, value, params[key])
            params[key] = _merged(params[key], value)
        else:
            params[key] = copy.deepcopy(value)
    if algo == "sac-her-demo":
        _check_demo(params)
    return params


def _merged(default: Any, value: Any) -> Any:
    """``value`` over ``default``: dicts key by key, recursively; anything else replaced.
    ``default`` is the caller's own deep copy of the table, so its entries are not copied."""
    if not (isinstance(default, dict) and isinstance(value, dict)):
        return copy.deepcopy(value)
    return {**default, **{key: _merged(default.get(key), item) for key, item in value.items()}}


def _check_demo(params: dict[str, Any]) -> None:
    """``ValueError`` naming a ``sac-her-demo`` entry out of its range."""
    weight = params["bc_weight"]
    if (
        isinstance(weight, bool)
        or not isinstance(weight, (int, float))
        or not 0 <= weight < float("inf")
    ):
        raise ValueError(f"hyperparameter 'bc_weight' must be a finite number >= 0, got {weight!r}")
    for key in ("prefill_episodes", "critic_warmup_steps"):
        value = params[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"hyperparameter {key!r} must be an integer >= 0, got {value!r}")
    std = params["initial_action_std"]
    if isinstance(std, bool) or not isinstance(std, (int, float)) or not 0 < std <= 1:
        raise ValueError(f"hyperparameter 'initial_action_std' must lie in (0, 1], got {std!r}")


def _check_like_default(algo: str, key: str, value: Any, default: Any) -> None:
    """``ValueError`` if ``value`` cannot stand for ``default``: a string (a command-line
    value that is not a Python literal) for a number, flag or container, or a float or
    flag for an integer (a count: ``n_steps=1e3`` is a float)."""
    if isinstance(value, str) and not isinstance(default, str):
        raise ValueError(
            f"hyperparameter {key!r} for {algo}: {value!r} is not a Python literal "
            f"(the default is {default!r})"
        )
    counts = isinstance(default, int) and not isinstance(default, bool)
    if counts and isinstance(value, (float, bool)):
        raise ValueError(f"hyperparameter {key!r} for {algo} must be an integer, got {value!r}")


# Constructor arguments that are valid overrides though absent from the defaults.
_EXTRA_KEYS: dict[str, tuple[str, ...]] = {
    "sac-her": ("ent_coef", "target_entropy", "use_sde", "target_update_interval"),
    "tqc-her": ("ent_coef", "target_entropy", "use_sde", "target_update_interval"),
    "sac-her-demo": ("target_entropy", "target_update_interval"),
    "ppo": ("vf_coef", "max_grad_norm", "use_sde", "normalize_advantage", "target_kl"),
}


def default_timesteps(algo: str) -> int:
    """The documented training budget of ``algo`` (steps), used when none is given."""
    if algo not in DEFAULT_TIMESTEPS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    return DEFAULT_TIMESTEPS[algo]
