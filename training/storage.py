"""Policy files and run folders that never execute code when opened.

**Policy files.** A policy is two files side by side: ``<stem>.safetensors`` (the SB3 policy's tensors, nothing
else: safetensors is a JSON header plus raw little-endian arrays) and ``<stem>.json`` (the *spec*: format tag,
env id, observation and action spaces, architecture, VecNormalize statistics, provenance, and the SHA-256 of the
weights file). Loading validates the spec, checks the weights' hash, rebuilds the SB3 ``ActorCriticPolicy`` from
the spec and loads the tensors with ``strict=True``. Neither ``pickle`` nor ``torch.load`` is used on any file:
SB3's own ``.zip`` (cloudpickled entries in its ``data``) and VecNormalize's ``.pkl`` are refused with a message
naming the file and the conversion command for a file you trust (``autolycus-mj policy convert OLD
--trust-pickle --out NEW``, see :mod:`.legacy`).

**Run folders.** :class:`RunWriter` holds an exclusive lock (``fcntl.flock`` on ``<run>/.lock``) while a run is
written, so a second writer fails at once with :class:`RunBusyError`. ``status.json`` is written first
(``running``) and rewritten last (``completed`` / ``interrupted`` / ``failed``) with a manifest: the size and
SHA-256 of every file of the run. :func:`verify_run` refuses a run that is not finished (or, for its final policy,
not completed) and any file that differs from the manifest. Before any work the output path is checked
(:func:`check_output_dir`): a file where a folder is expected, a folder that cannot be written, a folder that
holds a finished run (unless ``overwrite``) or files that are not a run's are clear errors. Temporary files left
by a killed write (``.<name>.*.tmp*``) are removed when the next run opens the folder.

This module imports only the standard library and numpy at import time; torch, safetensors and SB3 load inside
the functions that need them.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.atomic import atomic_output, atomic_write_json, sha256_file

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "LEGACY_SUFFIXES",
    "LOCK_FILE",
    "STATUS_FILE",
    "PolicyLoadError",
    "RunBusyError",
    "RunFolderError",
    "RunWriter",
    "build_policy",
    "check_output_dir",
    "check_output_file",
    "describe_vehicle",
    "legacy_refusal",
    "load_policy_files",
    "policy_arch",
    "read_spec",
    "read_status",
    "same_vehicle",
    "save_policy",
    "sha256_file",
    "spec_paths",
    "vecnormalize_stats",
    "vehicle_record",
    "verify_run",
    "write_json",
]

FORMAT = "autolycus-mj-policy"
FORMAT_VERSION = 1
# a residual policy (the spec's "residual" key, training/residual.py); version-1 readers refuse it instead of
# running its network without the classical controller it corrects
RESIDUAL_FORMAT_VERSION = 2
FORMAT_VERSIONS = (FORMAT_VERSION, RESIDUAL_FORMAT_VERSION)
WEIGHTS_SUFFIX = ".safetensors"
SPEC_SUFFIX = ".json"
LEGACY_SUFFIXES = (".zip", ".pkl", ".pickle", ".pth", ".pt")

STATUS_FILE = "status.json"
LOCK_FILE = ".lock"
CONFIG_FILE = "config.json"
METADATA_FILE = "metadata.json"
POLICY_STEM = "policy"  # policy.json + policy.safetensors: the run's final policy
CHECKPOINT_DIR = "checkpoints"  # last.* (periodic / at an interrupt) and best.* (best periodic evaluation)
CHECKPOINT_STEMS = ("last", "best")
FINISHED = ("completed", "interrupted", "failed")
STATUSES = ("running", *FINISHED)

RUN_FILES = (
    STATUS_FILE, CONFIG_FILE, METADATA_FILE, f"{POLICY_STEM}{SPEC_SUFFIX}", f"{POLICY_STEM}{WEIGHTS_SUFFIX}",
    *(f"{CHECKPOINT_DIR}/{s}{x}" for s in CHECKPOINT_STEMS for x in (SPEC_SUFFIX, WEIGHTS_SUFFIX)),
)
# files of a run written before this format (SB3 zips, pickled VecNormalize): never opened, only recognised
LEGACY_RUN_FILES = (
    "model.zip", "vecnormalize.pkl", f"{CHECKPOINT_DIR}/last.zip", f"{CHECKPOINT_DIR}/last_vecnormalize.pkl",
    f"{CHECKPOINT_DIR}/best.zip", f"{CHECKPOINT_DIR}/best_vecnormalize.pkl",
)
_TEMP = re.compile(r"^\..+\.tmp")  # autolycus_mj.atomic's temporary files: .<stem>.<random>.tmp<suffix>

ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
POLICY_CLASSES = ("ActorCriticPolicy",)  # SB3's "MlpPolicy" for PPO
ARCH_KEYS = frozenset({"class", "net_arch", "activation_fn", "ortho_init", "log_std_init", "use_sde", "squash_output",
                       "share_features_extractor", "normalize_images", "angle_features"})


class PolicyLoadError(ValueError):
    """A policy name, file or run cannot be used for the requested task (the message says why)."""


class RunFolderError(ValueError):
    """An output / run folder cannot be used (the message names the path and says what to do)."""


class RunBusyError(RunFolderError):
    """Another process is writing this run folder (it holds the folder's lock)."""


# --------------------------------------------------------------------------------------------- hashing, json






def write_json(path: Path, data: Any) -> None:
    atomic_write_json(path, data)


def _read_json(path: Path, what: str) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise PolicyLoadError(f"{what} {path} is not UTF-8 text: {exc}") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PolicyLoadError(f"{what} {path} is not valid JSON: {exc}") from exc


def legacy_refusal(path: str | Path, what: str = "") -> PolicyLoadError:
    """The error for a pickled policy / statistics file (SB3 .zip, VecNormalize .pkl): names the file and the
    conversion command."""
    p = Path(path)
    kind = what or ("an SB3 .zip model (its 'data' holds cloudpickled objects)" if p.suffix == ".zip"
                    else "a pickle")
    return PolicyLoadError(
        f"refusing to open {p}: it is {kind}, and unpickling a file can run any code it contains. Policies are "
        "stored as <name>.safetensors + <name>.json. If you trust this file (you made it), convert it once: "
        f"autolycus-mj policy convert {p} --trust-pickle --out NEW (then load NEW.json)"
    )


# --------------------------------------------------------------------------------------------- spaces, arch


def space_to_json(space: Any) -> dict[str, Any]:
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise PolicyLoadError(f"only Box spaces can be stored, got {type(space).__name__}")
    return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype),
            "low": np.asarray(space.low, dtype=float).tolist(), "high": np.asarray(space.high, dtype=float).tolist()}


def space_from_json(d: Any, where: str) -> Any:
    from gymnasium import spaces

    if not isinstance(d, Mapping) or d.get("type") != "Box":
        raise PolicyLoadError(f"{where}: only a Box space is supported, got {d!r:.200}")
    try:
        shape = tuple(int(n) for n in d["shape"])
        dtype = np.dtype(d["dtype"])
        low = np.asarray(d["low"], dtype=np.float64).reshape(shape)
        high = np.asarray(d["high"], dtype=np.float64).reshape(shape)
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyLoadError(f"{where}: malformed Box space ({exc})") from exc
    if dtype.kind != "f" or np.any(np.isnan(low)) or np.any(np.isnan(high)) or np.any(low > high):
        raise PolicyLoadError(f"{where}: bad Box space (dtype {dtype}, low <= high required, no NaN)")
    return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), shape=shape, dtype=dtype)


def _activation_name(cls: Any) -> str:
    import torch

    names = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu", torch.nn.ELU: "elu", torch.nn.LeakyReLU: "leaky_relu"}
    if cls not in names:
        raise PolicyLoadError(f"activation {cls!r} cannot be stored (supported: {', '.join(ACTIVATIONS)})")
    return names[cls]


def _activation_class(name: str) -> Any:
    import torch

    return {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU, "leaky_relu": torch.nn.LeakyReLU}[name]


def policy_arch(policy: Any) -> dict[str, Any]:
    """The architecture of an SB3 ``ActorCriticPolicy`` as JSON (refuses what :func:`build_policy` can't rebuild)."""
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if type(policy) is not ActorCriticPolicy:
        raise PolicyLoadError(f"only SB3 ActorCriticPolicy (MlpPolicy) can be stored, got {type(policy).__name__}")
    from .features import AngleFeaturesExtractor

    p = policy._get_constructor_parameters()
    angle: list[dict[str, int]] | None = None
    if p["features_extractor_class"] is AngleFeaturesExtractor:  # derived angle inputs (training/features.py)
        angle = [{"sin": int(a), "cos": int(b)} for a, b in p["features_extractor_kwargs"]["pairs"]]
    elif p["features_extractor_class"] is not FlattenExtractor or p.get("features_extractor_kwargs"):
        raise PolicyLoadError("only the FlattenExtractor (MlpPolicy) or the AngleFeaturesExtractor can be stored")
    arch = p["net_arch"]
    net_arch: Any = {k: [int(n) for n in v] for k, v in arch.items()} if isinstance(arch, dict) else [
        int(n) for n in (arch or [])]
    out = {
        "class": "ActorCriticPolicy",
        "net_arch": net_arch,
        "activation_fn": _activation_name(p["activation_fn"]),
        "ortho_init": bool(p["ortho_init"]),
        "log_std_init": float(p["log_std_init"]),
        "use_sde": bool(p["use_sde"]),
        "squash_output": bool(p["squash_output"] or False),
        "share_features_extractor": bool(policy.share_features_extractor),
        "normalize_images": bool(policy.normalize_images),
    }
    if angle is not None:
        out["angle_features"] = angle
    return out


def _check_arch(a: Any, where: str) -> dict[str, Any]:
    if not isinstance(a, Mapping):
        raise PolicyLoadError(f"{where}: 'policy' must be an object, got {a!r:.200}")
    if a.get("class") not in POLICY_CLASSES:
        raise PolicyLoadError(f"{where}: policy class {a.get('class')!r} is not supported "
                              f"({', '.join(POLICY_CLASSES)})")
    if a.get("activation_fn") not in ACTIVATIONS:
        raise PolicyLoadError(f"{where}: activation {a.get('activation_fn')!r} is not one of {', '.join(ACTIVATIONS)}")
    arch = a.get("net_arch")
    layers = [*arch.get("pi", []), *arch.get("vf", [])] if isinstance(arch, Mapping) else arch
    ok_keys = not isinstance(arch, Mapping) or set(arch) <= {"pi", "vf"}
    if not ok_keys or not isinstance(layers, list) or not all(
        isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096 for n in layers
    ):
        raise PolicyLoadError(f"{where}: net_arch {arch!r:.200} is not a list of widths (or {{pi, vf}})")
    for key in ("ortho_init", "use_sde", "squash_output", "share_features_extractor", "normalize_images"):
        if not isinstance(a.get(key), bool):
            raise PolicyLoadError(f"{where}: policy.{key} must be true or false, got {a.get(key)!r}")
    if a["use_sde"] or a["squash_output"]:
        raise PolicyLoadError(f"{where}: gSDE / squashed outputs are not supported")
    unknown = sorted(set(a) - ARCH_KEYS)
    if unknown:
        raise PolicyLoadError(f"{where}: unknown key 'policy.{unknown[0]}' (valid: {', '.join(sorted(ARCH_KEYS))})")
    lsi = a.get("log_std_init")
    if not isinstance(lsi, int | float) or isinstance(lsi, bool) or not math.isfinite(lsi):
        raise PolicyLoadError(f"{where}: policy.log_std_init must be a finite number, got {lsi!r}")
    return dict(a)


# ------------------------------------------------------------------------------------------- normalisation


def vecnormalize_stats(vecnorm: Any) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """(observation, reward) statistics of a VecNormalize as JSON-able dicts (None where not normalised)."""
    if vecnorm is None:
        return None, None
    obs = rew = None
    if vecnorm.norm_obs:
        rms = vecnorm.obs_rms
        obs = {"obs_mean": np.asarray(rms.mean, np.float64).tolist(),
               "obs_var": np.asarray(rms.var, np.float64).tolist(),
               "count": float(rms.count), "clip_obs": float(vecnorm.clip_obs), "epsilon": float(vecnorm.epsilon)}
    if vecnorm.norm_reward:
        r = vecnorm.ret_rms
        rew = {"mean": float(np.asarray(r.mean)), "var": float(np.asarray(r.var)), "count": float(r.count),
               "clip_reward": float(vecnorm.clip_reward), "gamma": float(vecnorm.gamma),
               "epsilon": float(vecnorm.epsilon)}
    return obs, rew


def _check_obs_stats(s: Any, n: int, where: str) -> dict[str, Any] | None:
    if s is None:
        return None
    if not isinstance(s, Mapping):
        raise PolicyLoadError(f"{where}: obs_normalization must be an object or null")
    try:
        mean = np.asarray(s["obs_mean"], dtype=np.float64)
        var = np.asarray(s["obs_var"], dtype=np.float64)
        clip, eps = float(s["clip_obs"]), float(s["epsilon"])
    except (KeyError, TypeError, ValueError) as exc:
        raise PolicyLoadError(f"{where}: malformed obs_normalization ({exc!r})") from exc
    if mean.shape != (n,) or var.shape != (n,):
        raise PolicyLoadError(f"{where}: obs_normalization has {mean.shape} / {var.shape} entries, the observation "
                              f"space has {n}")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
        raise PolicyLoadError(f"{where}: obs_normalization mean/var must be finite, var >= 0")
    if not (clip > 0 and math.isfinite(clip) and eps > 0 and math.isfinite(eps)):
        raise PolicyLoadError(f"{where}: obs_normalization clip_obs {clip} / epsilon {eps} must be positive")
    return {"obs_mean": mean, "obs_var": var, "clip_obs": clip, "epsilon": eps}


# ---------------------------------------------------------------------------------------------- policy files


def spec_paths(path: str | Path) -> tuple[Path, Path]:
    """(spec.json, weights.safetensors) for a path given as ``stem``, ``stem.json`` or ``stem.safetensors``."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (SPEC_SUFFIX, WEIGHTS_SUFFIX) else p
    return stem.with_name(stem.name + SPEC_SUFFIX), stem.with_name(stem.name + WEIGHTS_SUFFIX)


def save_policy(
    policy: Any,
    path: str | Path,
    *,
    env_id: str,
    obs_normalization: Mapping[str, Any] | None = None,
    reward_normalization: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    residual: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``policy`` (an SB3 ActorCriticPolicy) as ``<stem>.safetensors`` + ``<stem>.json``, each atomically,
    weights first (the spec records their hash, so a write killed between the two leaves a pair the loader
    refuses). Returns the spec. ``residual``: the policy's action is a correction to a classical controller's
    (``{base, scale}``, training/residual.py), recorded as the spec's ``residual`` (format_version 2)."""
    from .residual import check_residual

    residual = check_residual(residual, f"policy {path}")
    from safetensors.torch import save_file

    spec_path, weights_path = spec_paths(path)
    arch = policy_arch(policy)
    tensors = {k: v.detach().cpu().clone().contiguous() for k, v in policy.state_dict().items()}
    with atomic_output(weights_path) as tmp:
        save_file(tensors, str(tmp), metadata={"format": FORMAT, "env_id": env_id})
    spec = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION if residual is None else RESIDUAL_FORMAT_VERSION,
        "env_id": env_id,
        "algorithm": "PPO",
        **({} if residual is None else {"residual": residual}),
        "policy": arch,
        "observation_space": space_to_json(policy.observation_space),
        "action_space": space_to_json(policy.action_space),
        "obs_normalization": None if obs_normalization is None else dict(obs_normalization),
        "reward_normalization": None if reward_normalization is None else dict(reward_normalization),
        "weights": {"file": weights_path.name, "sha256": sha256_file(weights_path),
                    "bytes": weights_path.stat().st_size,
                    "tensors": {k: list(v.shape) for k, v in tensors.items()}},
        "provenance": with_vehicle_file(provenance),
    }
    write_json(spec_path, spec)
    return spec


def with_vehicle_file(provenance: Mapping[str, Any] | None) -> dict[str, Any]:
    """``provenance`` plus ``vehicle_file`` ({path, sha256, randomized}) when its config trained on a vehicle file
    (env kwargs ``plant`` / ``plant_sha256`` / ``plant_randomize``, set by ``train --vehicle``; envs/plant.py)."""
    prov = dict(provenance or {})
    cfg = prov.get("config")
    kw = cfg.get("env_kwargs") if isinstance(cfg, Mapping) else None
    if isinstance(kw, Mapping) and kw.get("plant") is not None and "vehicle_file" not in prov:
        prov["vehicle_file"] = {"path": str(kw["plant"]), "sha256": kw.get("plant_sha256"),
                                "randomized": bool(kw.get("plant_randomize", False))}
    return prov


def vehicle_record(vehicle: Any = None) -> dict[str, Any]:
    """What a run records about the vehicle it trains on: ``{name, path, sha256, thrusters}``, ``path`` the
    resolved vehicle file (``vehicle`` is a NAME | PATH as the tasks' ``vehicle=`` kwarg takes, or a loaded
    :class:`~autolycus_mj.vehicle.Vehicle`; None: the default vehicle) and ``sha256`` that file's hash."""
    from autolycus_mj.vehicle import Vehicle, load_vehicle

    veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    path = Path(veh.path).resolve()
    rec = {"name": veh.name, "path": str(path), "sha256": sha256_file(path), "thrusters": list(veh.thruster_names)}
    model = getattr(veh, "model_path", None)
    if model is not None and Path(model).is_file():  # provenance only: the identity is the vehicle file's hash
        rec["mjcf"] = {"path": str(Path(model).resolve()), "sha256": sha256_file(model)}
    return rec


def same_vehicle(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two :func:`vehicle_record` s name the same vehicle: the same vehicle file content (SHA-256) where
    both record one, else the same resolved path."""
    if a.get("sha256") and b.get("sha256"):
        return a["sha256"] == b["sha256"]
    return bool(a.get("path")) and Path(str(a["path"])).resolve() == Path(str(b.get("path", ""))).resolve()


def describe_vehicle(rec: Mapping[str, Any]) -> str:
    """``NAME (PATH, sha256 ABCD..., N thrusters)`` for messages."""
    sha = rec.get("sha256")
    bits = [str(rec.get("path", "?")), f"sha256 {sha[:12]}..." if sha else "no sha256 recorded"]
    if rec.get("thrusters") is not None:
        bits.append(f"{len(rec['thrusters'])} thrusters")
    return f"{rec.get('name', '?')!s} ({', '.join(bits)})"


def read_spec(spec_path: str | Path) -> dict[str, Any]:
    """The validated spec of a policy file (JSON only; nothing is executed)."""
    p = Path(spec_path)
    if not p.is_file():
        raise FileNotFoundError(f"policy spec not found: {p}")
    spec = _read_json(p, "policy spec")
    where = str(p)
    if isinstance(spec, dict) and "format" not in spec and p.with_suffix(".zip").is_file():
        raise legacy_refusal(p.with_suffix(".zip"), "an SB3 .zip model (the old format: this JSON is its sidecar)")
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        got = spec.get("format") if isinstance(spec, dict) else type(spec).__name__
        raise PolicyLoadError(f"{where} is not a policy spec (format {got!r}, expected {FORMAT!r})")
    version = spec.get("format_version")
    if version not in FORMAT_VERSIONS or isinstance(version, bool):
        raise PolicyLoadError(f"{where}: format_version {version!r} is not supported "
                              f"(this version reads {', '.join(map(str, FORMAT_VERSIONS))})")
    if ("residual" in spec) != (version == RESIDUAL_FORMAT_VERSION):
        raise PolicyLoadError(f"{where}: a 'residual' key needs format_version {RESIDUAL_FORMAT_VERSION}, and "
                              f"version {RESIDUAL_FORMAT_VERSION} needs it "
                              f"(format_version {version!r}, residual {spec.get('residual')!r})")
    from .residual import check_residual

    try:
        spec["_residual"] = check_residual(spec.get("residual"), where)
    except ValueError as exc:
        raise PolicyLoadError(str(exc)) from exc
    if not isinstance(spec.get("env_id"), str):
        raise PolicyLoadError(f"{where}: env_id must be a string, got {spec.get('env_id')!r}")
    spec["policy"] = _check_arch(spec.get("policy"), where)
    spec["_observation_space"] = space_from_json(spec.get("observation_space"), f"{where}: observation_space")
    spec["_action_space"] = space_from_json(spec.get("action_space"), f"{where}: action_space")
    n_obs = int(np.prod(spec["_observation_space"].shape))
    spec["_obs_stats"] = _check_obs_stats(spec.get("obs_normalization"), n_obs, where)
    if "angle_features" in spec["policy"]:
        from .features import check_angle_features

        try:
            spec["policy"]["angle_features"] = check_angle_features(spec["policy"]["angle_features"], n_obs, where)
        except ValueError as exc:
            raise PolicyLoadError(str(exc)) from exc
    w = spec.get("weights")
    if not isinstance(w, Mapping) or not isinstance(w.get("file"), str) or not isinstance(w.get("sha256"), str):
        raise PolicyLoadError(f"{where}: 'weights' must name the file and its sha256")
    name = w["file"]
    if name != Path(name).name or not name.endswith(WEIGHTS_SUFFIX) or name.startswith("."):
        raise PolicyLoadError(f"{where}: weights file {name!r} must be a plain *{WEIGHTS_SUFFIX} name beside the spec")
    spec["_weights_path"] = p.with_name(name)
    return spec


def build_policy(spec: Mapping[str, Any]) -> Any:
    """Rebuild the SB3 policy of a validated spec and load its weights (hash checked; ``strict`` state dict)."""
    import torch
    from safetensors import SafetensorError
    from safetensors.torch import load_file
    from stable_baselines3.common.policies import ActorCriticPolicy

    wp: Path = spec["_weights_path"]
    if not wp.is_file():
        raise FileNotFoundError(f"policy weights not found: {wp} (named by its spec)")
    digest = sha256_file(wp)
    if digest != spec["weights"]["sha256"]:
        raise PolicyLoadError(f"{wp} does not match its spec (sha256 {digest[:16]}..., the spec records "
                              f"{spec['weights']['sha256'][:16]}...): the two files come from different writes")
    try:
        tensors = load_file(str(wp), device="cpu")
    except (SafetensorError, OSError, ValueError) as exc:
        raise PolicyLoadError(f"{wp}: not a readable safetensors file: {exc}") from exc
    for k, v in tensors.items():
        if not torch.is_floating_point(v) or not bool(torch.isfinite(v).all()):
            raise PolicyLoadError(f"{wp}: tensor {k!r} is not finite floating point")
    a = spec["policy"]
    arch = a["net_arch"]
    net_arch = {k: list(v) for k, v in arch.items()} if isinstance(arch, Mapping) else list(arch)
    extractor: dict[str, Any] = {}
    if "angle_features" in a:  # derived angle inputs, no weights (training/features.py; checked by read_spec)
        from .features import extractor_kwargs

        extractor = extractor_kwargs(a["angle_features"])
    with torch.random.fork_rng(devices=[]):  # the throw-away initial weights must not move the global RNG
        policy = ActorCriticPolicy(
            spec["_observation_space"], spec["_action_space"], lambda _: 0.0, net_arch=net_arch,
            activation_fn=_activation_class(a["activation_fn"]), ortho_init=a["ortho_init"],
            log_std_init=float(a["log_std_init"]), share_features_extractor=a["share_features_extractor"],
            normalize_images=a["normalize_images"], **extractor,
        )
    try:
        policy.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise PolicyLoadError(f"{wp}: weights do not fit the architecture in its spec: {exc}") from exc
    policy.set_training_mode(False)
    return policy


def load_policy_files(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """(SB3 policy, validated spec) from ``<stem>.json`` + ``<stem>.safetensors``."""
    spec_path, _ = spec_paths(path)
    spec = read_spec(spec_path)
    return build_policy(spec), spec


# ------------------------------------------------------------------------------------------------ run folders


def _is_temp(name: str) -> bool:
    return bool(_TEMP.match(name))


def _run_entries(run_dir: Path) -> list[str]:
    """Relative names of the files in a run folder and its checkpoints/ (not the lock)."""
    out = []
    for p in sorted(run_dir.iterdir()):
        if p.name == LOCK_FILE:
            continue
        if p.name == CHECKPOINT_DIR and p.is_dir():
            out += [f"{CHECKPOINT_DIR}/{q.name}" for q in sorted(p.iterdir())]
        else:
            out.append(p.name + ("/" if p.is_dir() else ""))
    return out


def read_status(run_dir: str | Path) -> dict[str, Any] | None:
    """The run's ``status.json`` (None when the folder has none)."""
    p = Path(run_dir) / STATUS_FILE
    if not p.is_file():
        return None
    st = _read_json(p, "run status")
    if not isinstance(st, dict) or st.get("status") not in STATUSES:
        raise PolicyLoadError(f"{p}: 'status' must be one of {', '.join(STATUSES)}, got {st!r:.200}")
    return st


def _lock_is_held(run_dir: Path) -> bool:
    lock = run_dir / LOCK_FILE
    if not lock.exists():
        return False
    try:
        import fcntl
    except ImportError:  # no flock: a lock file left behind counts as held
        return True
    fd = os.open(lock, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases the probe's lock
    return False


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists():
        if p.parent == p:
            break
        p = p.parent
    return p


def _probe_writable(folder: Path, out: Path) -> None:
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".write-probe.", suffix=".tmp")
    except OSError as exc:
        raise RunFolderError(f"cannot write {out}: {folder} is not writable ({exc.strerror})") from exc
    os.close(fd)
    os.unlink(name)


def _inspect(run_dir: Path, overwrite: bool, *, ours: bool = False) -> list[str]:
    """Check an existing folder's contents; return the files to remove before a new run (never unknown ones)."""
    entries = _run_entries(run_dir)
    known = set(RUN_FILES) | set(LEGACY_RUN_FILES)
    unknown = [e for e in entries if e not in known and not _is_temp(Path(e).name)]
    if unknown:
        shown = ", ".join(unknown[:6]) + (f" (+{len(unknown) - 6} more)" if len(unknown) > 6 else "")
        raise RunFolderError(
            f"{run_dir} is not empty and holds files that are not a run's ({shown}); training writes only into a "
            "new folder, an empty one or an earlier run's folder: choose another --out"
        )
    try:
        status = read_status(run_dir)
    except PolicyLoadError as exc:
        if not overwrite:
            raise RunFolderError(f"{exc}; pass --overwrite (overwrite=True) to replace this run") from exc
        status = None
    legacy = [e for e in entries if e in LEGACY_RUN_FILES]
    if status is not None and status["status"] == "running":
        if not ours and _lock_is_held(run_dir):
            raise RunBusyError(f"{run_dir} is being written by another process (status 'running', lock held: "
                               f"{_lock_owner(run_dir)}); wait for it or choose another --out")
        # killed while running: nothing in it is a finished result; its files are removed below
    elif (status is not None or legacy or any(e in (CONFIG_FILE, METADATA_FILE) for e in entries)) and not overwrite:
        what = (f"a {status['status']} run (finished {status.get('finished_at', '?')})" if status is not None
                else "a run in the old pickled format" if legacy else "an earlier run without a status file")
        raise RunFolderError(f"{run_dir} holds {what}; pass --overwrite (train(..., overwrite=True)) to replace "
                             "it, or choose another --out")
    return [e for e in entries if not e.endswith("/")]


def _lock_owner(run_dir: Path) -> str:
    try:
        return (run_dir / LOCK_FILE).read_text(encoding="utf-8", errors="replace").strip() or "unknown process"
    except OSError:
        return "unknown process"


def check_output_dir(path: str | Path, overwrite: bool = False) -> Path:
    """Pre-flight check of a run folder, before any work; creates nothing. Raises :class:`RunFolderError`
    (a ValueError) naming the path: a file where the folder should be, a parent that is a file, a folder that
    cannot be written, a folder holding a finished run (unless ``overwrite``) or foreign files, a run being
    written (:class:`RunBusyError`)."""
    run_dir = Path(path)
    if run_dir.exists() and not run_dir.is_dir():
        raise RunFolderError(f"the run folder {run_dir} is an existing file, not a folder; choose another --out")
    base = _nearest_existing(run_dir)
    if not base.is_dir():
        raise RunFolderError(f"cannot create the run folder {run_dir}: {base} is a file, not a folder")
    _probe_writable(base, run_dir)
    if run_dir.is_dir():
        cks = run_dir / CHECKPOINT_DIR
        if cks.exists() and not cks.is_dir():
            raise RunFolderError(f"{cks} is a file where the run's checkpoint folder goes")
        _inspect(run_dir, overwrite)
        if cks.is_dir():
            _probe_writable(cks, run_dir)
    return run_dir


def check_output_file(path: str | Path, overwrite: bool = False) -> Path:
    """Pre-flight check of an output file (creates nothing): not a folder, not existing unless ``overwrite``,
    and its folder (or the nearest existing ancestor) writable. Raises :class:`RunFolderError`."""
    p = Path(path)
    if p.is_dir():
        raise RunFolderError(f"output {p} is a folder, not a file")
    if p.exists() and not overwrite:
        raise RunFolderError(f"output {p} exists; pass --overwrite to replace it")
    base = _nearest_existing(p.parent)
    if not base.is_dir():
        raise RunFolderError(f"cannot write {p}: {base} is a file, not a folder")
    _probe_writable(base, p)
    return p


def _manifest(run_dir: Path) -> dict[str, dict[str, Any]]:
    files = {}
    for e in _run_entries(run_dir):
        if e == STATUS_FILE or e.endswith("/") or _is_temp(Path(e).name) or e not in RUN_FILES:
            continue
        p = run_dir / e
        files[e] = {"bytes": p.stat().st_size, "sha256": sha256_file(p)}
    return files


class RunWriter:
    """Context manager for writing one run folder: pre-flight check, exclusive lock, clean-up of an earlier
    run's files (with ``overwrite``) and of temporary files of a killed write, ``status.json`` = running, and at
    the end :meth:`finish` (or, on an exception, ``failed`` / ``interrupted``) with the manifest."""

    def __init__(self, run_dir: str | Path, *, overwrite: bool = False) -> None:
        self.run_dir = Path(run_dir)
        self.overwrite = overwrite
        self.started_at = ""
        self.finished = False
        self._fd: int | None = None
        self.removed: list[str] = []

    def __enter__(self) -> RunWriter:
        check_output_dir(self.run_dir, self.overwrite)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            stale = _inspect(self.run_dir, self.overwrite, ours=True)  # again, under our lock
            for e in stale:
                with contextlib.suppress(FileNotFoundError):
                    (self.run_dir / e).unlink()
            self.removed = stale
            self.started_at = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            write_json(self.run_dir / STATUS_FILE, {"status": "running", "pid": os.getpid(),
                                                     "started_at": self.started_at})
        except BaseException:
            self._unlock()
            raise
        return self

    def _lock(self) -> None:
        path = self.run_dir / LOCK_FILE
        try:
            import fcntl
        except ImportError:  # pragma: no cover - no flock (Windows): an exclusive create
            try:
                self._fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError as exc:
                raise RunBusyError(f"{self.run_dir} is locked by {_lock_owner(self.run_dir)} ({path}); if no "
                                   "training is running, remove that file") from exc
            os.write(self._fd, f"pid {os.getpid()}\n".encode())
            return
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            os.close(fd)
            raise RunBusyError(f"{self.run_dir} is being written by another process ({_lock_owner(self.run_dir)}); "
                               "wait for it to finish or choose another --out") from exc
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} since {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n".encode())
        self._fd = fd

    def _unlock(self) -> None:
        if self._fd is None:
            return
        try:
            import fcntl
        except ImportError:  # pragma: no cover
            os.close(self._fd)
            with contextlib.suppress(FileNotFoundError):
                (self.run_dir / LOCK_FILE).unlink()
        else:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
        self._fd = None

    def finish(self, status: str, **extra: Any) -> dict[str, Any]:
        """Write ``status.json`` last: the status, the manifest of every run file, and ``extra``."""
        if status not in FINISHED:
            raise ValueError(f"status must be one of {', '.join(FINISHED)}, got {status!r}")
        data = {"status": status, "started_at": self.started_at,
                "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **extra, "files": _manifest(self.run_dir)}
        write_json(self.run_dir / STATUS_FILE, data)
        self.finished = True
        return data

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if not self.finished:
                status = "interrupted" if exc_type is KeyboardInterrupt else "failed"
                err = None if exc is None else f"{exc_type.__name__}: {exc}"
                self.finish(status, error=err)
        finally:
            self._unlock()


def verify_run(run_dir: str | Path, *, need: str = "completed") -> dict[str, Any]:
    """The status of a run folder after checking it: ``need`` = "completed" (its final policy) or "finished"
    (a checkpoint of an interrupted / failed run is fine too). Every file in the manifest must exist with the
    recorded size and SHA-256. Raises :class:`PolicyLoadError` otherwise."""
    run = Path(run_dir)
    legacy = [e for e in LEGACY_RUN_FILES if (run / e).is_file()]
    st = read_status(run)
    if st is None:
        if legacy:
            raise legacy_refusal(run / legacy[0], "a run folder in the old pickled format (SB3 model.zip, "
                                 "VecNormalize .pkl)")
        raise PolicyLoadError(f"{run} is not a run folder (no {STATUS_FILE}); a run written by `autolycus-mj train` "
                              "has one")
    s = st["status"]
    if s == "running":
        live = _lock_is_held(run)
        why = "it is being written now" if live else "no process holds its lock: the training was killed"
        raise PolicyLoadError(f"run {run} is not completed (status 'running': {why}); nothing in it is loaded")
    if need == "completed" and s != "completed":
        hint = (f"; its checkpoint {run / CHECKPOINT_DIR / 'last.json'} holds the policy at the stop"
                if (run / CHECKPOINT_DIR / "last.json").is_file() else "")
        err = f", {st['error']}" if st.get("error") else ""
        raise PolicyLoadError(f"run {run} is not completed (status {s!r}{err}){hint}")
    files = st.get("files")
    if not isinstance(files, Mapping) or not files:
        raise PolicyLoadError(f"{run / STATUS_FILE}: no manifest of the run's files")
    for name, rec in files.items():
        p = run / name
        if name not in RUN_FILES:
            raise PolicyLoadError(f"{run / STATUS_FILE}: manifest names {name!r}, not a run file")
        if not p.is_file():
            raise PolicyLoadError(f"run {run}: {name} is missing (listed in {STATUS_FILE})")
        if p.stat().st_size != rec.get("bytes") or sha256_file(p) != rec.get("sha256"):
            raise PolicyLoadError(f"run {run}: {name} differs from the manifest in {STATUS_FILE} (changed after the "
                                  "run finished, or written by another run); refusing the run")
    for name in RUN_FILES:  # a run file not in the manifest was written after it (another writer)
        if name != STATUS_FILE and name not in files and (run / name).is_file():
            raise PolicyLoadError(f"run {run}: {name} is not in the manifest of {STATUS_FILE}: the folder holds "
                                  "files of another run")
    return st

