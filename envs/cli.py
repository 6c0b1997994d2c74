"""``autolycus-mj evaluate``: run policies on a task over held-out seeds and print a metrics table.

Policy names resolve through :data:`autolycus_mj.envs.controllers.POLICIES` (``pid``, ``thesis``,
``thesis-bangbang``, ``random``, ``zero``, and whatever other modules register, e.g. ``ppo`` from
``autolycus_mj.training.policies``). Heavy imports (matplotlib, rerun) happen only when asked for.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["format_table", "register", "run_evaluate"]

# modules that register extra policies when imported (missing ones are skipped)
POLICY_PLUGINS: tuple[str, ...] = ("autolycus_mj.training.policies",)


def _load_plugins() -> None:
    for name in POLICY_PLUGINS:
        try:
            importlib.import_module(name)
        except ImportError:
            continue


def _parse_kv(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--env-kwarg {item!r}: expected KEY=VALUE (VALUE as JSON, e.g. obs_noise=1.0)")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except json.JSONDecodeError:
            out[k.strip()] = v
    return out


def _fmt(mean: float, std: float, digits: int = 3) -> str:
    if not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}g} ± {std:.2g}"


def format_table(summaries: dict[str, dict[str, Any]], unit: str) -> str:
    """A plain-text table: one row per policy, mean ± std across episodes."""
    cols = [
        ("policy", None),
        (f"RMS err ({unit})", "rms_error"),
        (f"bound ({unit})", "rms_error_bound"),  # lower bound from the vehicle's limits (bounds.py)
        (f"excess ({unit})", "excess_over_bound"),
        (f"RMS last 20 s ({unit})", "rms_error_last"),
        ("settling (s)", "settling_time"),
        ("settled", None),
        (f"overshoot ({unit})", "overshoot"),
        ("RMS pitch (deg)", "rms_pitch"),
        ("effort (N s)", "effort"),
        ("return", "return"),
        ("terminated", None),
        ("bounded", None),  # episodes behind the bound / excess means
    ]
    rows = []
    for name, s in summaries.items():
        row = []
        for title, key in cols:
            if title == "policy":
                row.append(name)
            elif title == "settled":
                row.append(f"{100 * s['settled_fraction']:.0f} %")
            elif title == "terminated":
                row.append(f"{100 * s['terminated_fraction']:.0f} %")
            elif title == "bounded":
                row.append(f"{100 * s.get('bounded_fraction', 0.0):.0f} %")
            else:
                assert key is not None
                row.append(_fmt(s[key]["mean"], s[key]["std"]))
        rows.append(row)
    header = [c[0] for c in cols]
    widths = [max(len(header[j]), *(len(r[j]) for r in rows)) for j in range(len(header))]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def _plots(out_dir: Path, env_id: str, results: dict[str, list[dict[str, Any]]], unit: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7, 4))
    values = {name: np.array([e["rms_error"] for e in eps], dtype=float) for name, eps in results.items()}
    finite = np.concatenate([v[np.isfinite(v)] for v in values.values()])
    edges = np.histogram_bin_edges(finite, bins=20) if finite.size else 20  # the same bins for every policy
    for name, v in values.items():
        ax.hist(v[np.isfinite(v)], bins=edges, alpha=0.5, label=name)
    ax.set_xlabel(f"RMS tracking error per episode ({unit})")
    ax.set_ylabel("episodes")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # whole episodes
    ax.set_title(f"{env_id}: error distribution ({len(next(iter(results.values())))} episodes)")
    ax.legend()
    fig.tight_layout()
    p = out_dir / "error_distribution.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for name, eps in results.items():
        tr = eps[0].get("trajectory")
        if tr is None:
            continue
        axes[0].plot(tr["t"], tr["error"], label=name)
        axes[1].plot(tr["t"], np.degrees(tr["eta"][:, 4]), label=name)
        axes[2].plot(tr["t"], np.abs(tr["thrust"]).sum(axis=1), label=name)
    axes[0].set_ylabel(f"error ({unit})")
    axes[1].set_ylabel("pitch (deg)")
    axes[2].set_ylabel("sum |T| (N)")
    axes[2].set_xlabel("t (s)")
    axes[0].set_title(f"{env_id}: example episode (seed {next(iter(results.values()))[0]['seed']})")
    for a in axes:
        a.grid(True)
    axes[0].legend()
    fig.tight_layout()
    p = out_dir / "example_episode.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)
    return paths


def episode_recording(episode: dict[str, Any], env_id: str, policy: str) -> Any:
    """The recorded trajectory of an evaluated episode as a :class:`~autolycus_mj.recording.Recording`."""
    from autolycus_mj.recording import Recording

    tr = episode["trajectory"]
    extra = {
        "depth_cmd": tr["target_depth"],
        "heading_cmd": tr["target_heading"],
        "speed_cmd": tr["target_speed"],
        "error": tr["error"],
        "reward": tr["reward"],
        **{k: v for k, v in tr.items() if k.startswith("reward_")},
    }
    meta = {"env_id": env_id, "policy": policy, "seed": episode["seed"],
            "metrics": {k: v for k, v in episode.items() if k != "trajectory"}}
    return Recording.from_states(tr["t"], tr["eta"], tr["nu"], tr["thrust"], meta=meta, extra=extra,
                                 name=f"{env_id}-{policy}-{episode['seed']}")


def run_evaluate(args: argparse.Namespace) -> int:
    from autolycus_mj.atomic import check_output_dir, check_output_file

    from .controllers import POLICIES, check_env_id, get_policy
    from .metrics import evaluate_policy, summarize

    policy_inputs = [n for n in args.policies if Path(n).exists()]
    if args.json:  # output paths are checked before any episode runs
        check_output_file(args.json, inputs=policy_inputs)
    if args.plots:
        check_output_dir(args.plots, inputs=policy_inputs, outputs=())
    if args.rerun:
        check_output_file(args.rerun, inputs=policy_inputs, suffixes=(".rrd",))
    env_id = check_env_id(args.env)
    names = list(args.policies)
    if any(n not in POLICIES for n in names):
        _load_plugins()
    paths = {n for n in names if n not in POLICIES and Path(n).exists()}  # run folders / exported policies
    for n in names:
        if n not in POLICIES and n not in paths:
            get_policy(n, env_id)  # raises with the list of known names
    env_kwargs = _parse_kv(args.env_kwarg or [])
    env_kwargs["randomize"] = bool(args.randomize)
    if args.obs_noise is not None:
        env_kwargs["obs_noise"] = args.obs_noise
    if args.coefficients is not None:
        env_kwargs["coefficients"] = args.coefficients
    if args.episodes < 1:
        raise ValueError("--episodes must be >= 1")
    results: dict[str, list[dict[str, Any]]] = {}
    summaries: dict[str, dict[str, Any]] = {}
    for n in names:
        kw = {"seed": args.seed} if n == "random" else {}
        if n in paths:
            from autolycus_mj.training.policies import load_policy  # the same run paths as `compare`

            policy = load_policy(n, env_id)
        else:
            policy = get_policy(n, env_id, **kw)
        eps = evaluate_policy(env_id, policy, episodes=args.episodes, seed=args.seed, env_kwargs=env_kwargs, record=1)
        results[n] = eps
        summaries[n] = summarize(eps)
    unit = next(iter(summaries.values()))["error_unit"]
    print(f"{env_id}: {args.episodes} episodes per policy, seeds {args.seed}..{args.seed + args.episodes - 1}, "
          f"randomize={bool(args.randomize)}")
    print(format_table(summaries, unit))
    if args.json:
        doc = {
            "env_id": env_id,
            "env_kwargs": env_kwargs,
            "seed": args.seed,
            "episodes": args.episodes,
            "policies": {
                n: {"summary": summaries[n], "episodes": [{k: v for k, v in e.items() if k != "trajectory"}
                                                          for e in results[n]]}
                for n in names
            },
        }
        from autolycus_mj.recording import atomic_write_text

        atomic_write_text(args.json, json.dumps(doc, indent=2, default=_json_default, allow_nan=True))
        print(f"wrote {args.json}")
    if args.plots:
        for p in _plots(Path(args.plots), env_id, results, unit):
            print(f"wrote {p}")
    if args.rerun:
        from autolycus_mj.visualization import log_recording

        rec = episode_recording(results[names[0]][0], env_id, names[0])
        path = log_recording(rec, args.rerun)
        print(f"wrote {path}")
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def register(subparsers: argparse._SubParsersAction) -> None:
    from .metrics import DEFAULT_EVAL_SEED

    p = subparsers.add_parser(
        "evaluate",
        help="evaluate policies (pid, thesis, thesis-bangbang, random, zero, ...) on a task; print metrics",
        description="Run each policy for --episodes episodes (seeds SEED, SEED+1, ...; held out from training, "
        "which uses seeds below 1,000,000) in the batched env and print mean ± std of the tracking metrics "
        "(RMS error, settling time within 0.1 m / 2 deg, overshoot, RMS pitch, thrust effort, return). "
        "Vehicles are randomised by default, as in `compare` (--no-randomize: the nominal vehicle).",
    )
    p.add_argument("--policies", "--policy", dest="policies", nargs="+", default=["pid"], metavar="NAME",
                   help="policy names (pid, thesis, thesis-bangbang, random, zero, ppo) or run paths (a training "
                   "run folder or an exported NAME.json), as in `compare`; several give one row each (default pid; "
                   "--policy is the same option)")
    p.add_argument("--env", default="Autolycus-Depth-v0", help="task id (default Autolycus-Depth-v0)")
    p.add_argument("--episodes", type=int, default=100, help="episodes per policy (default 100)")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED,
                   help=f"seed of the first episode (default {DEFAULT_EVAL_SEED})")
    p.add_argument("--randomize", action=argparse.BooleanOptionalAction, default=True,
                   help="randomised vehicles (coefficients, ballast, thruster gains, sensor noise), the default as "
                   "in `compare`; --no-randomize for the nominal vehicle")
    p.add_argument("--obs-noise", type=float, help="sensor-noise scale (x the documented std)")
    p.add_argument("--coefficients", help="coefficient set: final (default) or strip")
    p.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE",
                   help="extra env keyword argument (VALUE parsed as JSON), repeatable")
    p.add_argument("--json", type=Path, metavar="FILE", help="write summaries and per-episode metrics as JSON")
    p.add_argument("--plots", type=Path, metavar="DIR", help="write error-distribution and example-episode plots")
    p.add_argument("--rerun", type=Path, metavar="FILE.rrd", help="log the first example episode to Rerun")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    p.set_defaults(func=run_evaluate)


if __name__ == "__main__":  # pragma: no cover
    parser = argparse.ArgumentParser(prog="evaluate")
    register(parser.add_subparsers(dest="command"))
    a = parser.parse_args(["evaluate", *sys.argv[1:]])
    sys.exit(a.func(a))
