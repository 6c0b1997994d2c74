"""Load a controller by name: the shipped PPO policies, a saved training run, or a classical controller.

The one entry point is :func:`load_policy`. Every predictor it returns has the SB3 signature
``predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)`` and takes raw
observations (one, or a batch): for PPO the saved VecNormalize observation statistics are applied inside.

Importing this module registers ``"ppo"`` in ``autolycus_mj.envs.controllers``' policy registry (when present),
so ``get_policy("ppo", env_id)`` and the ``evaluate`` CLI can use the shipped policies. It imports neither torch
nor stable-baselines3 until a PPO policy is actually loaded.
"""

from __future__ import annotations

import difflib
import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SHIPPED", "SHIPPED_DIR", "PPOPredictor", "PolicyLoadError", "export_policy", "load_policy"]

SHIPPED_DIR = Path(__file__).with_name("policies")
# env id -> file stem in SHIPPED_DIR: <stem>_ppo.zip (SB3 model) + <stem>_ppo.json (env id, obs statistics, ...)
SHIPPED: dict[str, str] = {"Autolycus-Depth-v0": "depth", "Autolycus-Heading-v0": "heading"}
CLASSICAL_FALLBACK = ("pid", "thesis", "thesis-bangbang", "random")


class PolicyLoadError(ValueError):
    """A policy name, file or run cannot be used for the requested task (the message says why)."""


class PPOPredictor:
    """A PPO policy with its observation normalisation: ``predict(raw_obs)`` like an SB3 model's ``predict``."""

    def __init__(
        self,
        policy: Any,
        *,
        env_id: str | None,
        obs_mean: np.ndarray | None = None,
        obs_var: np.ndarray | None = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        source: str = "",
    ) -> None:
        self.policy = policy
        self.env_id = env_id
        self.observation_space = policy.observation_space
        self.action_space = policy.action_space
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.source = source
        policy.set_training_mode(False)

    def __repr__(self) -> str:
        return f"PPOPredictor(env_id={self.env_id!r}, source={self.source!r})"

    @classmethod
    def from_model(cls, model: Any, vecnormalize: Any = None, *, env_id: str | None, source: str = "") -> PPOPredictor:
        """Wrap an in-memory SB3 model and (optionally) its VecNormalize; statistics are copied (frozen)."""
        if vecnormalize is not None and vecnormalize.norm_obs:
            rms = vecnormalize.obs_rms
            return cls(model.policy, env_id=env_id, obs_mean=rms.mean.copy(), obs_var=rms.var.copy(),
                       clip_obs=vecnormalize.clip_obs, epsilon=vecnormalize.epsilon, source=source)
        return cls(model.policy, env_id=env_id, source=source)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if self.obs_mean is None or self.obs_var is None:
            return obs.astype(np.float32)
        z = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        action, _ = self.policy.predict(self.normalize(observation), deterministic=deterministic)
        return action, state

    def stats(self) -> dict[str, Any] | None:
        if self.obs_mean is None or self.obs_var is None:
            return None
        return {"obs_mean": self.obs_mean.tolist(), "obs_var": self.obs_var.tolist(), "clip_obs": self.clip_obs,
                "epsilon": self.epsilon}


# ------------------------------------------------------------------------------------------------- loading


def _env_spaces(env_id: str) -> tuple[Any, Any]:
    import gymnasium

    from .config import check_env_id

    check_env_id(env_id)
    env = gymnasium.make(env_id)
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def _check_spaces(model_obs: Any, model_act: Any, env_id: str, where: str) -> None:
    obs_space, act_space = _env_spaces(env_id)
    problems = []
    if tuple(model_obs.shape) != tuple(obs_space.shape):
        problems.append(f"observation shape {tuple(model_obs.shape)} vs the task's {tuple(obs_space.shape)}")
    if tuple(model_act.shape) != tuple(act_space.shape):
        problems.append(f"action shape {tuple(model_act.shape)} vs the task's {tuple(act_space.shape)}")
    elif hasattr(act_space, "low") and not (
        np.allclose(model_act.low, act_space.low) and np.allclose(model_act.high, act_space.high)
    ):
        problems.append("action bounds differ from the task's")
    if problems:
        raise PolicyLoadError(f"{where} does not fit {env_id}: " + "; ".join(problems))


def _load_sb3(zip_path: Path) -> Any:
    from stable_baselines3 import PPO

    if not zip_path.is_file():
        raise FileNotFoundError(f"model file not found: {zip_path}")
    try:
        return PPO.load(str(zip_path), device="cpu")
    except Exception as exc:  # a truncated or foreign zip
        raise PolicyLoadError(f"cannot load a PPO model from {zip_path}: {exc}") from exc


def _load_vecnormalize_stats(pkl_path: Path) -> dict[str, Any] | None:
    if not pkl_path.is_file():
        return None
    with pkl_path.open("rb") as f:
        vn = pickle.load(f)  # a VecNormalize without its venv (SB3's own format; trusted run files only)
    if not vn.norm_obs:
        return None
    return {"obs_mean": vn.obs_rms.mean, "obs_var": vn.obs_rms.var, "clip_obs": vn.clip_obs, "epsilon": vn.epsilon}


def _check_env_id(stored: str | None, wanted: str | None, where: str) -> str:
    if stored is not None and wanted is not None and stored != wanted:
        raise PolicyLoadError(f"{where} was trained for {stored}, not {wanted}")
    env_id = wanted or stored
    if env_id is None:
        raise PolicyLoadError(f"{where} records no env id; pass env_id")
    return env_id


def _from_sidecar(zip_path: Path, env_id: str | None) -> PPOPredictor:
    """An exported policy: ``<stem>.zip`` with ``<stem>.json`` (env id, spaces, obs statistics)."""
    sidecar = zip_path.with_suffix(".json")
    meta = json.loads(sidecar.read_text()) if sidecar.is_file() else {}
    env_id = _check_env_id(meta.get("env_id"), env_id, str(zip_path))
    model = _load_sb3(zip_path)
    _check_spaces(model.observation_space, model.action_space, env_id, str(zip_path))
    stats = meta.get("obs_normalization") or {}
    return PPOPredictor(model.policy, env_id=env_id, source=str(zip_path), **stats)


def _from_run(run_dir: Path, env_id: str | None, which: str = "model") -> PPOPredictor:
    from .train import BEST_MODEL, BEST_VECNORM, CHECKPOINT_DIR, CHECKPOINT_MODEL, CHECKPOINT_VECNORM, METADATA_FILE

    files = {
        "model": ("model.zip", "vecnormalize.pkl"),
        "best": (f"{CHECKPOINT_DIR}/{BEST_MODEL}", f"{CHECKPOINT_DIR}/{BEST_VECNORM}"),
        "last": (f"{CHECKPOINT_DIR}/{CHECKPOINT_MODEL}", f"{CHECKPOINT_DIR}/{CHECKPOINT_VECNORM}"),
    }[which]
    meta_path = run_dir / METADATA_FILE
    stored = None
    if meta_path.is_file():
        stored = json.loads(meta_path.read_text()).get("env_id")
    else:
        cfg_path = run_dir / "config.json"
        stored = json.loads(cfg_path.read_text()).get("env_id") if cfg_path.is_file() else None
    env_id = _check_env_id(stored, env_id, f"run {run_dir}")
    model = _load_sb3(run_dir / files[0])
    _check_spaces(model.observation_space, model.action_space, env_id, f"run {run_dir}")
    stats = _load_vecnormalize_stats(run_dir / files[1]) or {}
    return PPOPredictor(model.policy, env_id=env_id, source=str(run_dir / files[0]), **stats)


def load_path(path: str | Path, env_id: str | None = None) -> PPOPredictor:
    """A PPO predictor from a run directory, a run's ``model.zip`` / checkpoint, or an exported ``.zip``."""
    p = Path(path)
    if p.is_dir():
        return _from_run(p, env_id)
    if not p.exists():
        raise FileNotFoundError(f"no model at {p} (expected a run directory or a .zip model file)")
    if p.name == "model.zip" and (p.parent / "metadata.json").is_file():
        return _from_run(p.parent, env_id)
    if p.parent.name == "checkpoints" and p.name in ("last.zip", "best.zip"):
        return _from_run(p.parent.parent, env_id, which=p.stem)
    return _from_sidecar(p, env_id)


def _looks_like_path(name: str) -> bool:
    return name.endswith(".zip") or "/" in name or "\\" in name or Path(name).exists()


def _classical_names() -> list[str]:
    try:
        from autolycus_mj.envs.controllers import POLICIES
    except ImportError:
        return list(CLASSICAL_FALLBACK)
    return [n for n in POLICIES if n != "ppo"]


def load_policy(name: str, env_id: str | None = None) -> Any:
    """A predictor for ``env_id`` by name.

    ``name`` is ``"ppo"`` (the policy shipped in training/policies/ for ``env_id``), a path to a training run
    (its directory, its ``model.zip``, ``checkpoints/last.zip`` / ``best.zip``) or to an exported ``.zip``, or a
    classical controller from ``autolycus_mj.envs.controllers`` (``"pid"``, ``"thesis"``, ``"thesis-bangbang"``,
    ``"random"``, ...). Raises :class:`PolicyLoadError` (a ValueError) for an unknown name, a model trained for
    another task or with other spaces, and FileNotFoundError for a missing model file.
    """
    if name == "ppo":
        if env_id is None:
            raise PolicyLoadError("load_policy('ppo') needs env_id (shipped for: " + ", ".join(SHIPPED) + ")")
        if env_id not in SHIPPED:
            from .config import check_env_id

            check_env_id(env_id)
            raise PolicyLoadError(f"no shipped PPO policy for {env_id} (shipped for: {', '.join(SHIPPED)})")
        zip_path = SHIPPED_DIR / f"{SHIPPED[env_id]}_ppo.zip"
        if not zip_path.is_file():
            raise FileNotFoundError(f"shipped policy file missing: {zip_path} (reinstall, or train one)")
        return _from_sidecar(zip_path, env_id)
    names = _classical_names()
    if name not in names:
        if _looks_like_path(name):
            return load_path(name, env_id)
        choices = ["ppo", *names]
        close = difflib.get_close_matches(name, choices, n=1, cutoff=0.5)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise PolicyLoadError(f"unknown policy {name!r}{hint} (choose from {', '.join(choices)}, or a run path)")
    from autolycus_mj.envs.controllers import get_policy

    if env_id is None:
        raise PolicyLoadError(f"load_policy({name!r}) needs env_id")
    return get_policy(name, env_id)


def export_policy(source: str | Path, dest: str | Path, env_id: str | None = None) -> dict[str, Any]:
    """Write a run's policy (its directory, model.zip or a checkpoint) as ``dest``.zip (the SB3 model file, copied)
    plus ``dest``.json (env id, spaces, observation statistics, training provenance and config), the format of
    the shipped policies; returns the sidecar dict."""
    from .train import atomic_write_json, space_summary

    src = Path(source)
    pred = load_path(src, env_id)
    run_dir = src if src.is_dir() else (src.parent.parent if src.parent.name == "checkpoints" else src.parent)
    zip_src = Path(pred.source)
    dest = Path(dest).with_suffix(".zip")
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.stem}.tmp.zip")
    tmp.write_bytes(zip_src.read_bytes())
    tmp.replace(dest)
    meta_path = run_dir / "metadata.json"
    run_meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    sidecar = {
        "env_id": pred.env_id,
        "algorithm": "PPO",
        "observation_space": space_summary(pred.observation_space),
        "action_space": space_summary(pred.action_space),
        "obs_normalization": pred.stats(),
        "trained": {k: run_meta.get(k) for k in ("seed", "timesteps", "wall_time_s", "versions", "status")},
        "config": json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").is_file() else None,
    }
    atomic_write_json(dest.with_suffix(".json"), sidecar)
    return sidecar


def _register() -> None:
    try:
        from autolycus_mj.envs import controllers
    except ImportError:
        return
    register = getattr(controllers, "register_policy", None)
    if register is None or "ppo" in getattr(controllers, "POLICIES", {}):
        return
    register("ppo", lambda env_id, **_: load_policy("ppo", env_id))


_register()
