"""Per-episode control metrics and batched policy evaluation on held-out seeds.

Metrics of one episode (from the true state in ``info``, not the noisy observations), with e the task's
tracking error (depth: target - z in m; heading: wrap(target - psi) in deg):

==================  ====================================================================================
``rms_error``       RMS of e over the episode, including the reset sample (m or deg)
``rms_error_last``  RMS of e over the last 20 s (the hold phase; the whole episode if shorter)
``final_abs_error`` |e| at the last step
``settling_time``   first time after which |e| stays within the band (0.1 m / 2 deg) to the end of the
                    episode, in s; NaN if the last sample is outside the band or the episode terminated
``overshoot``       how far e crosses past zero against its initial sign: max(0, max(-sign(e0) e)), m or deg
                    (max |e| if e0 = 0)
``rms_pitch``       RMS pitch in deg
``rms_speed_error`` RMS of (commanded - u) in m/s
``effort``          thrust effort: sum over steps and thrusters of |commanded thrust| x control period, N s
``return``          sum of rewards; ``length``: steps; ``terminated``: ended by a termination condition
``rms_error_bound`` a lower bound on ``rms_error`` from the vehicle's limits (:mod:`autolycus_mj.envs.bounds`:
                    the most the vehicle can move towards the target by each sample, with this episode's
                    parameters; under that module's assumptions no controller gets below it); NaN where the
                    episode has effects the bound does not cover
``excess_over_bound`` ``rms_error - rms_error_bound``: what a better controller could still gain at most
                    (:func:`summarize` averages both over the episodes with a bound: ``bounded_fraction``;
                    depth: all, heading: those whose sway/yaw speed balance closes, see bounds.py)
==================  ====================================================================================

:func:`evaluate_policy` runs one episode per seed, all side by side in the batched vector env. Held-out
seeds: evaluation uses ``DEFAULT_EVAL_SEED + k`` (10**6 + k) for episode k; training code should draw its
seeds below 10**6.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .bounds import bounds_from_starts, episode_starts

__all__ = [
    "BANDS",
    "DEFAULT_EVAL_SEED",
    "METRIC_KEYS",
    "episode_metrics",
    "evaluate_policy",
    "summarize",
]

DEFAULT_EVAL_SEED = 1_000_000
DEPTH_BAND = 0.1  # m
HEADING_BAND = 2.0  # deg
BANDS: dict[str, float] = {"depth_error": DEPTH_BAND, "heading_error": HEADING_BAND, "cross_track_error": 0.5}
UNITS: dict[str, str] = {"depth_error": "m", "heading_error": "deg", "cross_track_error": "m"}
HOLD_WINDOW = 20.0  # s, for rms_error_last
METRIC_KEYS: tuple[str, ...] = (
    "rms_error",
    "rms_error_last",
    "final_abs_error",
    "settling_time",
    "overshoot",
    "rms_pitch",
    "rms_speed_error",
    "effort",
    "return",
    "length",
    "terminated",
    "rms_error_bound",
    "excess_over_bound",
)


def episode_metrics(
    t: np.ndarray,
    error: np.ndarray,
    pitch: np.ndarray,
    thrust: np.ndarray,
    speed_error: np.ndarray,
    rewards: np.ndarray,
    *,
    dt: float,
    band: float,
    terminated: bool,
    error_bound: np.ndarray | None = None,
) -> dict[str, float]:
    """Metrics of one episode. ``t``, ``error`` (in the reported unit), ``pitch`` (rad), ``speed_error``:
    samples from the reset (t = 0) to the last step, (T + 1,); ``thrust`` (T, 4) N and ``rewards`` (T,) per
    step; ``error_bound``: a per-sample lower bound on |error| (T + 1,), same unit (None: NaN bound)."""
    t, e = np.asarray(t, float), np.asarray(error, float)
    ae = np.abs(e)
    outside = np.flatnonzero(ae > band)
    if terminated or (outside.size and outside[-1] == len(e) - 1):
        settling = math.nan
    elif outside.size == 0:
        settling = 0.0
    else:
        settling = float(t[outside[-1] + 1])
    e0 = e[0]
    overshoot = float(max(0.0, np.max(-np.sign(e0) * e))) if e0 != 0 else float(ae.max())
    last = t >= t[-1] - HOLD_WINDOW
    rms = float(np.sqrt(np.mean(e**2)))
    bound = math.nan
    if error_bound is not None:
        lb = np.asarray(error_bound, float)
        if lb.shape != e.shape:
            raise ValueError(f"error_bound has shape {lb.shape}, the error {e.shape}")
        bound = float(np.sqrt(np.mean(lb**2)))
    return {
        "rms_error": rms,
        "rms_error_bound": bound,
        "excess_over_bound": rms - bound,
        "rms_error_last": float(np.sqrt(np.mean(e[last] ** 2))),
        "final_abs_error": float(ae[-1]),
        "settling_time": settling,
        "overshoot": overshoot,
        "rms_pitch": float(np.degrees(np.sqrt(np.mean(np.asarray(pitch, float) ** 2)))),
        "rms_speed_error": float(np.sqrt(np.mean(np.asarray(speed_error, float) ** 2))),
        "effort": float(np.sum(np.abs(thrust)) * dt),
        "return": float(np.sum(rewards)),
        "length": int(len(rewards)),
        "terminated": bool(terminated),
    }


def summarize(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean and std across episodes of every metric (NaN-aware for settling time), plus fractions."""
    out: dict[str, Any] = {"episodes": len(episodes)}
    if not episodes:
        return out
    for k in METRIC_KEYS:
        v = np.array([float(ep[k]) for ep in episodes])
        finite = v[np.isfinite(v)]
        out[k] = {
            "mean": float(finite.mean()) if finite.size else math.nan,
            "std": float(finite.std()) if finite.size else math.nan,
        }
    out["settled_fraction"] = float(np.mean([np.isfinite(ep["settling_time"]) for ep in episodes]))
    out["terminated_fraction"] = float(np.mean([bool(ep["terminated"]) for ep in episodes]))
    # episodes with a finite error bound: rms_error_bound and excess_over_bound are means over these only
    out["bounded_fraction"] = float(np.mean([math.isfinite(float(ep.get("rms_error_bound", math.nan)))
                                             for ep in episodes]))
    out["error_unit"] = episodes[0].get("error_unit", "")
    return out


def _make_vec(env_id: str, n: int, env_kwargs: Mapping[str, Any]) -> Any:
    import gymnasium

    from .controllers import check_env_id

    check_env_id(env_id)
    mode = "vector_entry_point" if gymnasium.spec(env_id).vector_entry_point is not None else "sync"
    return gymnasium.make_vec(env_id, num_envs=n, vectorization_mode=mode, **dict(env_kwargs))


def evaluate_policy(
    env_id: str,
    policy: Any,
    episodes: int = 100,
    seed: int = DEFAULT_EVAL_SEED,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    seeds: Sequence[int] | None = None,
    batch_size: int = 128,
    record: int = 1,
    deterministic: bool = True,
) -> list[dict[str, Any]]:
    """Run one episode per seed (``seed + k`` for k < ``episodes``, or ``seeds``) and return its metrics.

    ``policy`` has SB3's ``predict(obs, state, episode_start, deterministic)``. Episodes run ``batch_size``
    at a time in the batched vector env (each vehicle its own episode; steps after its end are ignored). The
    first ``record`` episodes also carry their trajectory under ``"trajectory"`` (t, eta, nu, thrust, error,
    targets and reward terms per step) for plots and recordings.
    """
    seeds = [int(seed) + k for k in range(int(episodes))] if seeds is None else [int(s) for s in seeds]
    if not seeds:
        raise ValueError("need at least one episode")
    env_kwargs = dict(env_kwargs or {})
    results: list[dict[str, Any]] = []
    for start in range(0, len(seeds), batch_size):
        chunk = seeds[start : start + batch_size]
        results.extend(_run_batch(env_id, policy, chunk, env_kwargs, max(0, record - start), deterministic))
    return results


def _run_batch(
    env_id: str, policy: Any, seeds: list[int], env_kwargs: dict[str, Any], record: int, deterministic: bool
) -> list[dict[str, Any]]:
    n = len(seeds)
    venv = _make_vec(env_id, n, env_kwargs)
    try:
        inner = venv.unwrapped
        task = getattr(inner, "task", None)
        err_key = task.ERROR_KEY if task is not None else "depth_error"
        terms = tuple(task.REWARD_TERMS) if task is not None else ()
        dt = float(getattr(inner, "dt", 0.1))
        scale = 180.0 / math.pi if err_key == "heading_error" else 1.0
        obs, info = venv.reset(seed=seeds)
        axis = {"depth_error": "depth", "heading_error": "heading"}.get(err_key)
        starts = episode_starts(task, np.arange(n), axis) if task is not None and axis is not None else None
        hist: dict[str, list[np.ndarray]] = {
            "error": [info[err_key] * scale], "pitch": [info["pitch"]],
            "speed_error": [info["target_speed"] - info["speed"]], "eta": [info["eta"]], "nu": [info["nu"]],
            "target_depth": [info["target_depth"]], "target_heading": [info["target_heading"]],
            "target_speed": [info["target_speed"]],
        }
        thrust_h: list[np.ndarray] = []
        rew_h: list[np.ndarray] = []
        term_h: dict[str, list[np.ndarray]] = {k: [] for k in terms}
        alive = np.ones(n, dtype=bool)
        length = np.zeros(n, dtype=int)
        terminated_any = np.zeros(n, dtype=bool)
        state = None
        episode_start = np.ones(n, dtype=bool)
        while alive.any():
            action, state = policy.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
            episode_start = np.zeros(n, dtype=bool)
            obs, reward, term, trunc, info = venv.step(np.asarray(action, dtype=np.float32).reshape(n, 4))
            hist["error"].append(info[err_key] * scale)
            hist["pitch"].append(info["pitch"])
            hist["speed_error"].append(info["target_speed"] - info["speed"])
            for k in ("eta", "nu", "target_depth", "target_heading", "target_speed"):
                hist[k].append(info[k])
            thrust_h.append(info["thrust"])
            rew_h.append(np.asarray(reward, float))
            for k in terms:
                term_h[k].append(info[k])
            length += alive
            terminated_any |= alive & term
            alive &= ~(term | trunc)
        h = {k: np.stack(v) for k, v in hist.items()}  # (T + 1, n, ...)
        thrust = np.stack(thrust_h)
        rewards = np.stack(rew_h)
        out = []
        lower = None
        if starts is not None:
            lower = bounds_from_starts(starts, np.arange(int(length.max()) + 1) * dt) * scale
        for i in range(n):
            k = int(length[i])
            t = np.arange(k + 1) * dt
            m = episode_metrics(
                t, h["error"][: k + 1, i], h["pitch"][: k + 1, i], thrust[:k, i], h["speed_error"][: k + 1, i],
                rewards[:k, i], dt=dt, band=BANDS.get(err_key, DEPTH_BAND), terminated=bool(terminated_any[i]),
                error_bound=None if lower is None else lower[i, : k + 1],
            )
            m["seed"] = seeds[i]
            m["error_unit"] = UNITS.get(err_key, "")
            m["initial_error"] = float(h["error"][0, i])
            if i < record:
                m["trajectory"] = {
                    "t": t,
                    "eta": h["eta"][: k + 1, i],
                    "nu": h["nu"][: k + 1, i],
                    # thrust acting from each sample to the next; the last sample repeats the last command
                    "thrust": np.vstack([thrust[:k, i], thrust[k - 1 : k, i]]) if k else np.zeros((1, 4)),
                    "error": h["error"][: k + 1, i],
                    "error_bound": np.full(k + 1, np.nan) if lower is None else lower[i, : k + 1],
                    "target_depth": h["target_depth"][: k + 1, i],
                    "target_heading": h["target_heading"][: k + 1, i],
                    "target_speed": h["target_speed"][: k + 1, i],
                    "reward": np.r_[0.0, rewards[:k, i]],
                    **{key: np.r_[0.0, np.stack(term_h[key])[:k, i]] for key in terms},
                }
            out.append(m)
        return out
    finally:
        venv.close()
