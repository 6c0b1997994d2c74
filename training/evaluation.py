"""Controller comparison on held-out episodes: summaries, a text table, JSON and a plot (written atomically).

Built on ``autolycus_mj.envs.metrics.evaluate_policy`` (one episode per seed, all side by side in the batched
vector env; metrics from the true state). Every policy runs on the same seeds, so the comparison is paired.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.atomic import atomic_output

from .config import TEST_SEED_BASE

__all__ = [
    "TABLE_COLUMNS",
    "BatchedEvaluator",
    "compare",
    "evaluate_summary",
    "format_table",
    "plot_comparison",
    "summary_of",
    "write_json",
]

# (metric key, header, format) for the table; the error unit is filled in per task
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("rms_error", "RMS error ({u})", "{:.3f}"),
    ("rms_error_bound", "bound ({u})", "{:.3f}"),  # lower bound from the vehicle's limits (envs/bounds.py)
    ("excess_over_bound", "excess ({u})", "{:.3f}"),  # RMS error - bound
    ("rms_error_last", "RMS last 20 s ({u})", "{:.3f}"),
    ("settling_time", "settling (s)", "{:.1f}"),
    ("overshoot", "overshoot ({u})", "{:.3f}"),
    ("rms_pitch", "RMS pitch (deg)", "{:.2f}"),
    ("effort", "effort (N s)", "{:.1f}"),
    ("return", "return", "{:.0f}"),
)


class BatchedEvaluator:
    """One episode per seed, all side by side, in a vector env built once and reused (building the MuJoCo model
    of N vehicles costs seconds, so the periodic evaluation during training keeps one).

    Per-episode metrics are ``envs.metrics.episode_metrics`` of the same quantities as
    ``envs.metrics.evaluate_policy`` (which builds a new env per call); the tests check both agree.
    """

    def __init__(self, env_id: str, seeds: Sequence[int], env_kwargs: Mapping[str, Any] | None = None) -> None:
        from .train import make_gym_vec_env

        self.env_id, self.seeds = env_id, [int(s) for s in seeds]
        if not self.seeds:
            raise ValueError("need at least one episode")
        self.venv = make_gym_vec_env(env_id, len(self.seeds), dict(env_kwargs or {}))
        inner = self.venv.unwrapped
        self.err_key = inner.task.ERROR_KEY
        self.dt = float(inner.dt)

    def run(self, policy: Any, deterministic: bool = True) -> list[dict[str, Any]]:
        from autolycus_mj.envs.metrics import BANDS, UNITS, episode_metrics

        n, key = len(self.seeds), self.err_key
        scale = 180.0 / math.pi if key == "heading_error" else 1.0
        obs, info = self.venv.reset(seed=self.seeds)
        err, pitch, spd = [info[key] * scale], [info["pitch"]], [info["target_speed"] - info["speed"]]
        thrust, rew = [], []
        alive = np.ones(n, dtype=bool)
        length = np.zeros(n, dtype=int)
        term_any = np.zeros(n, dtype=bool)
        start = np.ones(n, dtype=bool)
        state = None
        while alive.any():
            action, state = policy.predict(obs, state=state, episode_start=start, deterministic=deterministic)
            start = np.zeros(n, dtype=bool)
            obs, r, term, trunc, info = self.venv.step(np.asarray(action, dtype=np.float32).reshape(n, -1))
            err.append(info[key] * scale)
            pitch.append(info["pitch"])
            spd.append(info["target_speed"] - info["speed"])
            thrust.append(info["thrust"])
            rew.append(np.asarray(r, float))
            length += alive
            term_any |= alive & term
            alive &= ~(term | trunc)
        e, p, sp, th, rw = map(np.stack, (err, pitch, spd, thrust, rew))
        out = []
        for i in range(n):
            k = int(length[i])
            m = episode_metrics(np.arange(k + 1) * self.dt, e[: k + 1, i], p[: k + 1, i], th[:k, i], sp[: k + 1, i],
                                rw[:k, i], dt=self.dt, band=BANDS[key], terminated=bool(term_any[i]))
            m["seed"] = self.seeds[i]
            m["error_unit"] = UNITS[key]
            out.append(m)
        return out

    def summary(self, policy: Any) -> dict[str, Any]:
        return summary_of(self.run(policy))

    def close(self) -> None:
        self.venv.close()


def summary_of(eps: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Flat summary of per-episode metrics: means, ``mean_return``/``std_return``, fractions."""
    from autolycus_mj.envs.metrics import summarize

    s = summarize(eps)
    returns = np.array([e["return"] for e in eps])
    out: dict[str, Any] = {"mean_return": float(returns.mean()), "std_return": float(returns.std())}
    for k in ("rms_error", "rms_error_last", "settling_time", "overshoot", "rms_pitch", "effort", "rms_error_bound",
              "excess_over_bound"):
        out[k] = s[k]["mean"]
    out["settled_fraction"] = s["settled_fraction"]
    out["terminated_fraction"] = s["terminated_fraction"]
    out["episodes"] = len(eps)
    return out


def evaluate_summary(
    policy: Any, env_id: str, seeds: Sequence[int], env_kwargs: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Flat summary (:func:`summary_of`) of ``policy`` on one episode per seed (a fresh env)."""
    from autolycus_mj.envs.metrics import evaluate_policy

    return summary_of(evaluate_policy(env_id, policy, seeds=list(seeds), env_kwargs=dict(env_kwargs or {}),
                                      record=0))


def compare(
    env_id: str,
    policies: Sequence[str | tuple[str, Any]],
    episodes: int = 100,
    *,
    seed_base: int = TEST_SEED_BASE,
    env_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Evaluate each policy (a name for :func:`policies.load_policy`, or ``(label, predictor)``) on seeds
    ``seed_base + k``, k < episodes. Returns a JSON-able dict: per policy the summary (mean/std of every
    metric), the per-episode metrics, and episode 0's trajectory (for the overlay plot)."""
    from autolycus_mj.envs.metrics import evaluate_policy, summarize

    from .policies import load_policy

    env_kwargs = {"randomize": True} if env_kwargs is None else dict(env_kwargs)
    seeds = [seed_base + k for k in range(episodes)]
    out: dict[str, Any] = {"env_id": env_id, "episodes": episodes, "seeds": f"{seed_base} + k, k < {episodes}",
                           "env_kwargs": env_kwargs, "policies": {}}
    resolved: list[tuple[str, Any]] = []  # load every policy first: a bad name fails before any evaluation
    for p in policies:
        label, predictor = (p, load_policy(p, env_id)) if isinstance(p, str) else p
        if label in [r[0] for r in resolved]:
            raise ValueError(f"policy {label!r} listed twice")
        resolved.append((label, predictor))
    for label, predictor in resolved:
        eps = evaluate_policy(env_id, predictor, seeds=seeds, env_kwargs=env_kwargs, record=1)
        example = eps[0].pop("trajectory", None)
        out["policies"][label] = {
            "summary": summarize(eps),
            "per_episode": eps,
            "example": None if example is None else {k: np.asarray(v).tolist() for k, v in example.items()},
            "source": getattr(predictor, "source", type(predictor).__name__),
        }
    return out


def format_table(results: Mapping[str, Any]) -> str:
    """A fixed-width table: one row per policy, mean ± std of each metric over the episodes."""
    pols = results["policies"]
    unit = next(iter(pols.values()))["summary"].get("error_unit", "") if pols else ""
    headers = ["policy", *[h.format(u=unit) for _, h, _ in TABLE_COLUMNS], "settled", "terminated", "bounded"]
    rows = []
    for name, r in pols.items():
        s = r["summary"]
        cells = [name]
        for key, _, fmt in TABLE_COLUMNS:
            m, sd = s[key]["mean"], s[key]["std"]
            cells.append("n/a" if not math.isfinite(m) else f"{fmt.format(m)} ± {fmt.format(sd)}")
        cells += [f"{100 * s['settled_fraction']:.0f} %", f"{100 * s['terminated_fraction']:.0f} %",
                  f"{100 * s.get('bounded_fraction', 0.0):.0f} %"]  # episodes behind the bound/excess means
        rows.append(cells)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]

    def line(cells: list[str]) -> str:
        pairs = enumerate(zip(cells, widths, strict=True))
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in pairs)

    title = (f"{results['env_id']}: {results['episodes']} held-out episodes (seeds {results['seeds']}), "
             f"env_kwargs {results['env_kwargs']}; mean ± std; settling time over settled episodes")
    return "\n".join([title, line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def write_json(results: Mapping[str, Any], path: str | Path) -> None:
    """Write ``results`` as JSON atomically (NaN as null)."""
    from .train import atomic_write_json

    atomic_write_json(path, _nan_to_none(results))


def _nan_to_none(o: Any) -> Any:
    if isinstance(o, Mapping):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_nan_to_none(v) for v in o]
    if isinstance(o, np.ndarray):
        return _nan_to_none(o.tolist())
    if isinstance(o, float | np.floating):
        return None if not math.isfinite(float(o)) else float(o)
    if isinstance(o, np.integer | np.bool_):
        return o.item()
    return o


def plot_comparison(results: Mapping[str, Any], path: str | Path) -> None:
    """PNG (atomically): left, the per-episode RMS tracking error of each policy (box plot with the episodes
    as points); right, the tracking error of episode 0 (same seed) for every policy, overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pols = results["policies"]
    names = list(pols)
    unit = next(iter(pols.values()))["summary"].get("error_unit", "") if pols else ""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    data = [np.array([e["rms_error"] for e in pols[n]["per_episode"]]) for n in names]
    ax0.boxplot(data, showfliers=False)
    ax0.set_xticks(range(1, len(names) + 1), names)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        ax0.plot(i + rng.uniform(-0.15, 0.15, d.size), d, ".", alpha=0.4, ms=4)
    ax0.set_yscale("log")
    ax0.set_ylabel(f"RMS tracking error per episode ({unit})")
    ax0.set_title(f"{results['env_id']}: {results['episodes']} held-out episodes")
    for n in names:
        ex = pols[n].get("example")
        if ex:
            ended = bool(pols[n]["per_episode"][0].get("terminated"))
            (ln,) = ax1.plot(ex["t"], ex["error"], label=f"{n} (terminated)" if ended else n)
            if ended:
                ax1.plot(ex["t"][-1], ex["error"][-1], "x", color=ln.get_color(), ms=8)
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel(f"tracking error ({unit})")
    first: Mapping[str, Any] = next((pols[n]["per_episode"][0] for n in names if pols[n]["per_episode"]), {})
    ax1.set_title(f"example episode (seed {first.get('seed', '?')})")
    ax1.legend()
    path = Path(path)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
