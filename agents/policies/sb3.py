"""The one Stable-Baselines3 agent and the one model loader, and the project's model files.

Every learned agent of the project (SAC/TQC + HER, PPO, the BC and DAgger clones) is an SB3 /
sb3-contrib model. SB3's own ``save`` writes a zip whose ``data`` entries and ``.pth`` files
are pickles (cloudpickle, ``torch.load`` without ``weights_only``): loading one runs whatever
Python code the file names, so a planted copy of a model runs on ``evaluate.py --model X``.
The project therefore writes its own model file, which loads without unpickling anything.

The model file (:func:`save_model`) is a zip archive of two entries:

- ``autopark_model.json``: ``format`` (``"autopark-model"``) and ``version``; ``algo`` (a key
  of :data:`ALGO_CLASSES`); ``policy``, the algorithm's policy alias (``"MultiInputPolicy"``);
  ``policy_kwargs`` as JSON, a class (a features extractor, an activation function, an
  optimiser) as ``{"__class__": "dotted.name"}`` resolved only from the allow-list
  :data:`ALLOWED_CLASSES`, never by importing a module the file names; the
  ``observation_space`` and ``action_space`` (``Dict`` and ``Box`` spaces; infinite bounds as
  the strings ``"inf"`` / ``"-inf"``, so the JSON holds no NaN or Infinity); ``hyperparams``,
  the algorithm's constructor arguments that are plain values (a schedule as its value when
  saved); ``num_timesteps`` and the library versions that wrote it.
- ``policy.pth``: the policy's ``state_dict`` (its feature statistics included), read with
  ``torch.load(..., weights_only=True)``, which refuses any pickled object but tensors and
  plain containers.

:func:`load_model` builds the algorithm the way SB3's ``load`` does (``_init_setup_model=False``,
the saved attributes, ``_setup_model()``; an off-policy model gets a one-transition plain
replay buffer) and loads the weights, so ``predict``, ``policy``, ``actor`` and the spaces work
as on the trained model. The file holds what prediction and warm starts need, not the
optimisers' state, the entropy coefficient or a replay buffer: it does not resume SB3
training. A foreign SB3 zip (a ``data`` entry, no ``autopark_model.json``) loads only with
``trust=True`` (``--trust-model``); ``save_model(load_model(path, trust=True), new_path)``
converts one you trust. :class:`SB3Agent` puts a loaded model behind the
:class:`~agents.policies.base.Agent` protocol.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.files import atomic_write

__all__ = [
    "ALGO_CLASSES",
    "ALLOWED_CLASSES",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "SB3Agent",
    "algo_class",
    "check_model_format",
    "detect_algo",
    "load_model",
    "model_path",
    "save_model",
]

ALGO_CLASSES: dict[str, tuple[str, str]] = {
    "sac-her": ("stable_baselines3", "SAC"),
    "tqc-her": ("sb3_contrib", "TQC"),
    "ppo": ("stable_baselines3", "PPO"),
}
"""Algorithm name -> (package, class) of the SB3 / sb3-contrib implementation."""

_ALGO_BY_POLICY_MODULE = {
    "stable_baselines3.sac": "sac-her",
    "sb3_contrib.tqc": "tqc-her",
    "stable_baselines3.ppo": "ppo",
    # ActorCriticPolicy: PPO's (shared with A2C; PPO's load reads either for prediction).
    "stable_baselines3.common.policies": "ppo",
}
"""The module of an SB3 zip's saved policy class -> the algorithm that saved it."""

_NO_BUFFER = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
"""Load options of an off-policy model without its training env: a HerReplayBuffer cannot
be rebuilt without the env, and prediction needs no buffer, so a plain one of size 1."""

MODEL_FORMAT = "autopark-model"
"""The ``format`` of a project model file's JSON."""
MODEL_FORMAT_VERSION = 1
"""The ``version`` this module writes and reads."""
_META = "autopark_model.json"
_WEIGHTS = "policy.pth"

ALLOWED_CLASSES = (
    "agents.policies.features.EgoFrameFeatures",
    "stable_baselines3.common.torch_layers.CombinedExtractor",
    "stable_baselines3.common.torch_layers.FlattenExtractor",
    "torch.nn.ELU",
    "torch.nn.GELU",
    "torch.nn.Identity",
    "torch.nn.LeakyReLU",
    "torch.nn.ReLU",
    "torch.nn.SiLU",
    "torch.nn.Sigmoid",
    "torch.nn.Softplus",
    "torch.nn.Tanh",
    "torch.optim.Adam",
    "torch.optim.AdamW",
    "torch.optim.RMSprop",
    "torch.optim.SGD",
)
"""The classes a model file's ``policy_kwargs`` may name (by these dotted names). A class of
``policy_kwargs`` not listed here cannot be saved; add it here (a class whose construction
runs no code of the file) to make it one."""

_NOT_STORED = frozenset(
    {
        "self",
        "policy",
        "env",
        "policy_kwargs",
        "device",
        "_init_setup_model",
        "verbose",
        "tensorboard_log",
        "stats_window_size",
        "action_noise",
        "buffer_size",
        "replay_buffer_class",
        "replay_buffer_kwargs",
        "rollout_buffer_class",
        "rollout_buffer_kwargs",
    }
)
"""Constructor arguments a model file does not keep: stored elsewhere in the file, objects,
or the training run's (logging, buffers)."""

_UNTRUSTED = (
    "{path!r} is a pickle-based Stable-Baselines3 zip: loading it unpickles Python objects, "
    "which can run arbitrary code. Pass --trust-model (trust=True) only for files you trust "
    "(your own), e.g. to convert it once with "
    "agents.policies.sb3.save_model(load_model(path, trust=True), new_path)"
)


def algo_class(algo: str) -> type:
    """The SB3 / sb3-contrib class of algorithm ``algo`` ('sac-her', 'tqc-her', 'ppo')."""
    if algo not in ALGO_CLASSES:
        raise ValueError(f"no SB3 class for algo {algo!r}; choose one of {list(ALGO_CLASSES)}")
    package, name = ALGO_CLASSES[algo]
    return getattr(importlib.import_module(package), name)


def model_path(model: str | os.PathLike) -> Path:
    """The model file ``model``, with SB3's optional ``.zip`` suffix; ``ValueError`` if absent."""
    path = Path(model)
    if not path.is_file() and path.with_name(path.name + ".zip").is_file():
        path = path.with_name(path.name + ".zip")
    if not path.is_file():
        raise ValueError(f"no such model file: {str(model)!r}")
    return path


# --------------------------------------------------------------------------------------
# JSON of classes, numbers and spaces


def _allowed_class(name: str) -> type:
    """The class of dotted ``name`` from :data:`ALLOWED_CLASSES` (``ValueError`` if not there)."""
    _check_allowed(name)
    module, _, attr = name.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def _check_allowed(name: Any) -> str:
    """``name`` if :data:`ALLOWED_CLASSES` holds it (nothing imported); else ``ValueError``."""
    if name not in ALLOWED_CLASSES:
        raise ValueError(f"class {name!r} is not one a model file may name ({ALLOWED_CLASSES})")
    return name


def _class_name(cls: type, where: str) -> str:
    """The dotted name under which :data:`ALLOWED_CLASSES` lists ``cls``."""
    for name in ALLOWED_CLASSES:
        if _allowed_class(name) is cls:
            return name
    raise ValueError(
        f"{where}: class {cls.__module__}.{cls.__qualname__} cannot be saved in a model file; "
        "only the classes of agents.policies.sb3.ALLOWED_CLASSES can"
    )


def _encode_kwarg(value: Any, where: str) -> Any:
    """``value`` (of ``policy_kwargs``) as JSON: a class as ``{"__class__": name}``."""
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: {value} cannot be saved (finite numbers only)")
        return value
    if isinstance(value, type):
        return {"__class__": _class_name(value, where)}
    if isinstance(value, (list, tuple)):
        return [_encode_kwarg(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        if "__class__" in value or not all(isinstance(k, str) for k in value):
            raise ValueError(f"{where}: keys must be strings other than '__class__'")
        return {k: _encode_kwarg(v, f"{where}.{k}") for k, v in value.items()}
    raise ValueError(f"{where}: a {type(value).__name__} cannot be saved in a model file")


def _decode_kwarg(value: Any, resolve: Any, where: str) -> Any:
    """The value :func:`_encode_kwarg` wrote; a class name goes through ``resolve``."""
    if isinstance(value, dict):
        if set(value) == {"__class__"}:
            return resolve(value["__class__"])
        return {k: _decode_kwarg(v, resolve, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_decode_kwarg(v, resolve, f"{where}[{i}]") for i, v in enumerate(value)]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"{where}: unexpected {value!r}")


def _encode_numbers(values: Any) -> Any:
    """Nested lists of numbers (``ndarray.tolist()``) with infinities as ``"inf"``/``"-inf"``."""
    if isinstance(values, list):
        return [_encode_numbers(v) for v in values]
    if isinstance(values, float) and not math.isfinite(values):
        if math.isnan(values):
            raise ValueError("a space bound is NaN")
        return "inf" if values > 0 else "-inf"
    return values


def _decode_numbers(values: Any) -> Any:
    """The nested lists :func:`_encode_numbers` wrote, infinities as floats again."""
    if isinstance(values, list):
        return [_decode_numbers(v) for v in values]
    if values in ("inf", "-inf"):
        return float(values)
    if isinstance(values, bool) or not isinstance(values, (int, float)):
        raise ValueError(f"a space bound must be a number, 'inf' or '-inf', got {values!r}")
    return values


def _encode_space(space: Any) -> dict[str, Any]:
    """A ``Dict`` or ``Box`` space as JSON (``Dict``: its keys in order)."""
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        items = [[k, _encode_space(s)] for k, s in space.spaces.items()]
        return {"type": "Dict", "spaces": items}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "dtype": str(space.dtype),
            "shape": list(space.shape),
            "low": _encode_numbers(space.low.tolist()),
            "high": _encode_numbers(space.high.tolist()),
        }
    raise ValueError(f"a model file holds Dict and Box spaces only, not {space}")


def _decode_space(data: Any) -> Any:
    """The space :func:`_encode_space` wrote (``ValueError`` for anything else)."""
    from gymnasium import spaces

    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "Dict":
        return spaces.Dict([(str(k), _decode_space(s)) for k, s in data["spaces"]])
    if kind == "Box":
        dtype = np.dtype(data["dtype"])
        if dtype.kind not in "biuf":
            raise ValueError(f"a Box of dtype {dtype} is not one a model file holds")
        shape = tuple(int(n) for n in data["shape"])
        low, high = (
            np.array(_decode_numbers(data[k]), dtype=dtype).reshape(shape) for k in ("low", "high")
        )
        return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)
    raise ValueError(f"not a Dict or Box space: {data!r}")


def _plain(value: Any) -> bool:
    """Whether ``value`` is a JSON value without NaN or infinity."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_plain(v) for v in value)
    return value is None or isinstance(value, (bool, int, str))


# --------------------------------------------------------------------------------------
# Writing


def _algo_of(model: Any) -> str:
    """The :data:`ALGO_CLASSES` key of ``model``'s class or of the first such class it derives
    from (a subclass that changes training, ``agents.learning.sac_bc.SACBC``, keeps the
    algorithm's policy, so its file is the algorithm's)."""
    for cls in type(model).__mro__:
        for algo, (package, name) in ALGO_CLASSES.items():
            if cls.__name__ == name and cls.__module__.split(".")[0] == package:
                return algo
    raise ValueError(f"cannot save a {type(model).__name__}: model files hold {list(ALGO_CLASSES)}")


def _policy_alias(model: Any) -> str:
    """The name under which ``model``'s algorithm knows its policy class (``MultiInputPolicy``)."""
    for alias, cls in type(model).policy_aliases.items():
        if cls is model.policy_class:
            return alias
    raise ValueError(
        f"cannot save policy class {model.policy_class.__name__}: not one of "
        f"{type(model).__name__}'s {list(type(model).policy_aliases)}"
    )


def _hyperparams(model: Any) -> dict[str, Any]:
    """The algorithm's constructor arguments that are plain values, as ``model`` holds them.

    A schedule (PPO's ``clip_range`` after setup, a learning-rate schedule) is stored as its
    value at the model's progress; ``train_freq`` as ``[frequency, unit]``; anything else
    that is not plain JSON is left to the algorithm's default.
    """
    out: dict[str, Any] = {}
    # The algorithm's arguments, not a subclass's own: the file loads as the algorithm.
    for name in inspect.signature(algo_class(_algo_of(model)).__init__).parameters:
        if name in _NOT_STORED or not hasattr(model, name):
            continue
        value = getattr(model, name)
        if name == "train_freq" and hasattr(value, "unit"):
            value = [int(value.frequency), value.unit.value]
        elif callable(value):
            value = float(value(model._current_progress_remaining))
        elif isinstance(value, np.generic):
            value = value.item()
        if _plain(value):
            out[name] = value
    return out


def _metadata(model: Any) -> dict[str, Any]:
    """The ``autopark_model.json`` of ``model``."""
    import stable_baselines3
    import torch

    algo = _algo_of(model)
    versions = {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__}
    if ALGO_CLASSES[algo][0] != "stable_baselines3":
        package = ALGO_CLASSES[algo][0]
        versions[package] = importlib.import_module(package).__version__
    return {
        "format": MODEL_FORMAT,
        "version": MODEL_FORMAT_VERSION,
        "algo": algo,
        "policy": _policy_alias(model),
        "policy_kwargs": _encode_kwarg(dict(model.policy_kwargs), "policy_kwargs"),
        "observation_space": _encode_space(model.observation_space),
        "action_space": _encode_space(model.action_space),
        "hyperparams": _hyperparams(model),
        "num_timesteps": int(model.num_timesteps),
        "versions": versions,
    }


def save_model(model: Any, path: str | os.PathLike) -> Path:
    """Write ``model`` (SAC, TQC or PPO) to ``path`` as a project model file, atomically.

    A path without a suffix gets ``.zip``, as SB3's ``save`` gives it. ``ValueError`` (and no
    file) if the model holds what the format cannot keep: a class of ``policy_kwargs`` not in
    :data:`ALLOWED_CLASSES`, a space other than ``Dict`` / ``Box``. Returns the path written.
    """
    import torch

    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".zip")
    meta = json.dumps(_metadata(model), indent=2, allow_nan=False) + "\n"
    weights = io.BytesIO()
    torch.save({k: v.detach().cpu() for k, v in model.policy.state_dict().items()}, weights)
    with atomic_write(path) as handle, zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(_META, meta)
        zf.writestr(_WEIGHTS, weights.getvalue())
    return path


# --------------------------------------------------------------------------------------
# Reading


def _format_of(path: Path) -> str:
    """``"autopark"`` (a project model file) or ``"sb3"`` (an SB3 zip); ``ValueError`` else."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{str(path)!r} is not a model file: not a zip archive ({exc})") from None
    if _META in names:
        return "autopark"
    if "data" in names:
        return "sb3"
    raise ValueError(
        f"{str(path)!r} is not a model file: a zip with neither {_META} (a project model) "
        "nor data (a Stable-Baselines3 zip)"
    )


def _read_entry(path: Path, name: str) -> bytes:
    """The bytes of entry ``name`` of the zip at ``path`` (``ValueError`` naming the file)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return archive.read(name)
    except KeyError:
        raise ValueError(f"{str(path)!r}: the model file has no {name}") from None
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error) as exc:
        raise ValueError(f"{str(path)!r}: corrupt model file, {name} unreadable ({exc})") from None


def _read_meta(path: Path) -> dict[str, Any]:
    """The checked ``autopark_model.json`` of the project model file at ``path``.

    Checks the format and version, the algorithm, that every class named is allowed
    (without importing it), the spaces and the hyperparameters, and that the weights are
    there; ``ValueError`` naming the file and what is wrong.
    """
    try:
        meta = json.loads(_read_entry(path, _META))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r}: {_META} is not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ValueError(f"{str(path)!r}: {_META} is not of format {MODEL_FORMAT!r}")
    if meta.get("version") != MODEL_FORMAT_VERSION:
        raise ValueError(
            f"{str(path)!r}: model format version {meta.get('version')!r}; "
            f"this code reads version {MODEL_FORMAT_VERSION}"
        )
    try:
        if meta["algo"] not in ALGO_CLASSES:
            raise ValueError(f"algo {meta['algo']!r} is not one of {list(ALGO_CLASSES)}")
        if not isinstance(meta["policy"], str):
            raise ValueError(f"policy must be a name, got {meta['policy']!r}")
        if not isinstance(meta["policy_kwargs"], dict):
            raise ValueError("policy_kwargs must be an object")
        _decode_kwarg(meta["policy_kwargs"], _check_allowed, "policy_kwargs")
        for key in ("observation_space", "action_space"):
            _decode_space(meta[key])
        hyperparams = meta["hyperparams"]
        if not isinstance(hyperparams, dict) or not all(map(_plain, hyperparams.values())):
            raise ValueError("hyperparams must be an object of plain values")
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{str(path)!r}: bad {_META}: {exc}") from None
    _read_entry(path, _WEIGHTS)
    return meta


def check_model_format(path: str | os.PathLike, trust: bool = False) -> str:
    """The algorithm of the model file at ``path``, after checking its format up front.

    A project model file must carry a well-formed JSON (:func:`_read_meta`); an SB3 zip is
    accepted only with ``trust`` (it is not unpickled here either way). ``ValueError`` for a
    missing, malformed or untrusted file, naming it.
    """
    path = model_path(path)
    if _format_of(path) == "sb3":
        if not trust:
            raise ValueError(_UNTRUSTED.format(path=str(path)))
        return detect_algo(path)
    return _read_meta(path)["algo"]


def detect_algo(path: str | os.PathLike) -> str:
    """Which algorithm saved the model file at ``path``: a project file's ``algo``, or for an
    SB3 zip the module of its policy class (read from its JSON, nothing unpickled)."""
    path = model_path(path)
    if _format_of(path) == "autopark":
        return _read_meta(path)["algo"]
    try:
        data = json.loads(_read_entry(path, "data"))
        module = data["policy_class"]["__module__"]
    except (KeyError, json.JSONDecodeError, TypeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r} is not a Stable-Baselines3 model zip ({exc})") from None
    for prefix, algo in _ALGO_BY_POLICY_MODULE.items():
        if module == prefix or module.startswith(prefix + "."):
            return algo
    raise ValueError(
        f"{str(path)!r}: not a SAC, TQC or PPO model (policy class from module {module!r})"
    )


def _stored_hyperparams(cls: type, hyperparams: dict[str, Any]) -> dict[str, Any]:
    """A file's ``hyperparams`` as attributes of ``cls`` (``ValueError`` for a name that is
    not one of its constructor's plain arguments)."""
    known = set(inspect.signature(cls.__init__).parameters) - _NOT_STORED
    unknown = sorted(set(hyperparams) - known)
    if unknown:
        raise ValueError(f"hyperparams {unknown} are not {cls.__name__} arguments")
    out = dict(hyperparams)
    if isinstance(out.get("train_freq"), list):
        out["train_freq"] = tuple(out["train_freq"])
    return out


def _build_model(meta: dict[str, Any], device: str) -> Any:
    """The untrained algorithm object that ``meta`` describes, set up as SB3's ``load`` does."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    cls = algo_class(meta["algo"])
    if meta["policy"] not in cls.policy_aliases:
        raise ValueError(f"policy {meta['policy']!r} is not one of {list(cls.policy_aliases)}")
    model = cls(policy=meta["policy"], env=None, device=device, _init_setup_model=False)
    model.__dict__.update(_stored_hyperparams(cls, meta["hyperparams"]))
    model.policy_kwargs = _decode_kwarg(meta["policy_kwargs"], _allowed_class, "policy_kwargs")
    model.observation_space = _decode_space(meta["observation_space"])
    model.action_space = _decode_space(meta["action_space"])
    model.n_envs = 1
    model.num_timesteps = int(meta.get("num_timesteps", 0))
    if issubclass(cls, OffPolicyAlgorithm):
        model.__dict__.update(_NO_BUFFER, replay_buffer_kwargs={})
    model._setup_model()
    return model


def _load_project_model(path: Path, device: str) -> Any:
    """The model of the project model file at ``path``: built from its JSON, then its weights
    loaded ``weights_only`` (nothing unpickled)."""
    import torch

    meta = _read_meta(path)
    try:
        model = _build_model(meta, device)
    except Exception as exc:  # noqa: BLE001  (SB3 asserts and raises many kinds)
        raise ValueError(f"{str(path)!r}: cannot build the {meta['algo']} model ({exc})") from None
    raw = _read_entry(path, _WEIGHTS)
    try:
        state = torch.load(io.BytesIO(raw), map_location=device, weights_only=True)
    except Exception as exc:  # noqa: BLE001  (torch raises many kinds on a bad file)
        raise ValueError(
            f"{str(path)!r}: {_WEIGHTS} is not a weights-only state dict ({exc})"
        ) from None
    try:
        model.policy.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        raise ValueError(
            f"{str(path)!r}: the weights do not fit the network its JSON describes ({exc})"
        ) from None
    if model.use_sde:
        model.policy.reset_noise()
    return model


def _load_sb3_zip(path: Path, algo: str, device: str) -> Any:
    """The model of a (trusted) SB3 zip, through SB3's own ``load``: it unpickles."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    cls = algo_class(algo)
    kwargs = _NO_BUFFER if issubclass(cls, OffPolicyAlgorithm) else {}
    try:
        return cls.load(str(path), device=device, **kwargs)
    except Exception as exc:  # noqa: BLE001  (SB3 raises many kinds on a bad zip)
        raise ValueError(f"could not load {cls.__name__} model {str(path)!r}: {exc}") from exc


def load_model(
    path: str | os.PathLike, algo: str | None = None, device: str = "cpu", trust: bool = False
) -> Any:
    """Load the model saved at ``path``: a project model file, or with ``trust`` an SB3 zip.

    ``algo``: the algorithm the caller expects (None: whichever saved the file); a file of
    another algorithm is a ``ValueError``. The model comes without an env and, off-policy,
    with a one-transition plain replay buffer (prediction and warm starts, not resumed SB3
    training). ``ValueError`` for a missing, malformed or, without ``trust``, pickle-based
    file, before anything of it is unpickled.
    """
    path = model_path(path)
    kind = _format_of(path)
    if kind == "sb3" and not trust:
        raise ValueError(_UNTRUSTED.format(path=str(path)))
    if algo is not None:
        algo_class(algo)  # an unknown algo: ValueError
    saved = detect_algo(path)
    if algo is not None and algo != saved:
        raise ValueError(
            f"{str(path)!r} holds a {saved} model, not a {algo} one; load it as {saved!r} "
            "(or as 'bc' / 'dagger', which take the algorithm from the file)"
        )
    if kind == "sb3":
        return _load_sb3_zip(path, saved, device)
    return _load_project_model(path, device)


@functools.lru_cache(maxsize=8)
def _cached(path: str, mtime_ns: int, algo: str | None, trust: bool) -> Any:
    """One load per process and file version (loading takes about a second)."""
    return load_model(path, algo, trust=trust)


@dataclass
class SB3Agent:
    """A loaded Stable-Baselines3 model behind the :class:`~agents.policies.base.Agent` protocol.

    ``predict`` is the model's own; keys of a ``Dict`` observation that the model does not
    know (a ``lidar`` scan the env exposes) are dropped first. Deterministic SB3 policies
    keep no state between calls, so one loaded model serves every episode.

    :param model: the loaded SB3 model
    :param name: the agent's name in errors and results
    :param observation_space: the env's, checked against the model's when given
    :param action_space: the env's, checked against the model's when given
    """

    model: Any
    name: str = "sb3"
    observation_space: Any = None
    action_space: Any = None

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike,
        name: str = "sb3",
        algo: str | None = None,
        trust: bool = False,
        **spaces: Any,
    ) -> SB3Agent:
        """The agent of the model file at ``path`` (loaded once per process and file version;
        ``algo`` and ``trust`` as in :func:`load_model`)."""
        path = model_path(path)
        model = _cached(str(path.resolve()), path.stat().st_mtime_ns, algo, trust)
        return cls(model, name=name, **spaces)

    @property
    def env_overrides(self) -> dict[str, str]:
        """The action mode the model acts in, read from its action space: 2 numbers are the
        ``"acceleration"`` mode, 4 the ``"pedals"``."""
        shape = getattr(getattr(self.model, "action_space", None), "shape", None)
        return {"action_mode": "pedals" if shape == (4,) else "acceleration"}

    def __post_init__(self) -> None:
        if self.observation_space is not None or self.action_space is not None:
            self.check_spaces(self.observation_space, self.action_space)

    def check_spaces(self, observation_space: Any, action_space: Any) -> None:
        """Raise ``ValueError`` if the env's spaces (None: not checked) differ from the model's."""
        from gymnasium import spaces

        model_obs = self.model.observation_space
        if isinstance(observation_space, spaces.Dict) and isinstance(model_obs, spaces.Dict):
            missing = sorted(set(model_obs.spaces) - set(observation_space.spaces))
            if not missing:
                observation_space = spaces.Dict(
                    {k: observation_space.spaces[k] for k in model_obs.spaces}
                )
        for which, env_space in (
            ("observation_space", observation_space),
            ("action_space", action_space),
        ):
            model_space = getattr(self.model, which)
            if env_space is not None and not _same_space(env_space, model_space):
                raise ValueError(
                    f"agent {self.name!r}: the model's {which} {model_space} does not match the "
                    f"env's {env_space}; evaluate it with the env config it was trained with "
                    "(perception, observation_rectangles, action_mode)"
                )

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: deterministic SB3 policies are stateless."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        keys = getattr(self.model.observation_space, "spaces", None)
        if isinstance(observation, dict) and isinstance(keys, dict):
            observation = {k: observation[k] for k in keys}
        return self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )


def _same_space(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001  (numpy comparisons of odd spaces)
        return False
