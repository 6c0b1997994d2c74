"""Issue #11 part 3: does PPO on ``Autolycus-Waypoint-v1`` beat line-of-sight guidance + PID on held-out routes?

    python bench/bench_waypoint.py                  # train with training/hyperparams.toml, then compare
    python bench/bench_waypoint.py --use-shipped    # no training: the shipped training/policies/waypoint_ppo.*
    python bench/bench_waypoint.py --policy RUN     # no training: a saved run folder or NAME.json
    python bench/bench_waypoint.py --export         # also write the trained policy to training/policies/
    python bench/bench_waypoint.py --json out/bench_waypoint.json

The trained policy is the run's best periodic evaluation (validation routes ``EVAL_SEED_BASE + k``, by mean
return; the final policy is evaluated beside it), exported with ``--export``. The policy the packaged table trains
is a *residual* on LOS+PID (training/residual.py): its action is added to the
``los`` controller's. Both controllers run on the same 100 held-out routes (seeds ``TEST_SEED_BASE + k``, never
used in training or in its periodic evaluation; ``randomize=True``: coefficients, ballast, thrust gains and sensor
noise drawn per route), so the comparison is paired. Reported per controller: the task's ERROR_KEY metric first
(cross-track RMS over the episode, m), then the fraction of routes finished (last waypoint reached within the
180 s limit), the time to finish (finished routes), thrust effort (N s) and failures (surfaced, too deep,
attitude runaway, diverged); then the paired differences PPO - LOS. The goal: lower cross-track RMS than LOS
(paired mean difference < 0 by more than 2 standard errors), no fewer routes finished, training wall time at
most 300 s (env construction, rollouts, updates and the periodic evaluations; imports excluded). The load
average (``os.getloadavg``) at the start and the end of training is reported: the timings are wall clock on a
machine that may be shared.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.training.config import TEST_SEED_BASE, resolve_config

ENV_ID = "Autolycus-Waypoint-v1"
TIME_BUDGET_S = 300.0
STEM = "waypoint_ppo"


class _CompletionRecorder:
    """A vector env proxy that records, per vehicle, whether its first episode ended with the route complete."""

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self.complete = np.zeros(venv.num_envs, dtype=bool)
        self.ended = np.zeros(venv.num_envs, dtype=bool)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.venv, name)

    def reset(self, **kw: Any) -> Any:
        self.complete[:] = False
        self.ended[:] = False
        return self.venv.reset(**kw)

    def step(self, action: Any) -> Any:
        obs, rew, term, trunc, info = self.venv.step(action)
        done = np.asarray(term, bool) | np.asarray(trunc, bool)
        self.complete |= ~self.ended & np.asarray(info["route_complete"], bool) & done
        self.ended |= done
        return obs, rew, term, trunc, info


def evaluate_routes(policy: Any, seeds: list[int], env_kwargs: dict[str, Any]) -> list[dict[str, Any]]:
    """Per-route metrics (``envs.metrics``' rollout and metrics) plus ``complete`` and ``time_s``."""
    from autolycus_mj.envs.metrics import run_episodes
    from autolycus_mj.envs.vector import make_vec_env

    venv = make_vec_env(ENV_ID, len(seeds), env_kwargs)
    try:
        rec = _CompletionRecorder(venv)
        batch = run_episodes(rec, policy, seeds, bounds=False)
        eps = batch.metrics()
    finally:
        venv.close()
    for i, e in enumerate(eps):
        e["complete"] = bool(rec.complete[i])
        e["time_s"] = e["length"] * batch.dt
        e["failed"] = bool(e["terminated"] and not e["complete"])
    return eps


def summary(eps: list[dict[str, Any]]) -> dict[str, Any]:
    rms = np.array([e["rms_error"] for e in eps])
    done = np.array([e["complete"] for e in eps])
    t = np.array([e["time_s"] for e in eps])
    return {
        "cross_track_rms_m": float(rms.mean()), "cross_track_rms_std_m": float(rms.std()),
        "completed_fraction": float(done.mean()),
        "time_to_finish_s": float(t[done].mean()) if done.any() else float("nan"),
        "effort_Ns": float(np.mean([e["effort"] for e in eps])),
        "rms_pitch_deg": float(np.mean([e["rms_pitch"] for e in eps])),
        "rms_speed_error_ms": float(np.mean([e["rms_speed_error"] for e in eps])),
        "failed_fraction": float(np.mean([e["failed"] for e in eps])),
        "episodes": len(eps),
    }


def paired(ppo: list[dict[str, Any]], los: list[dict[str, Any]]) -> dict[str, Any]:
    d = np.array([a["rms_error"] - b["rms_error"] for a, b in zip(ppo, los, strict=True)])
    both = np.array([a["complete"] and b["complete"] for a, b in zip(ppo, los, strict=True)])
    dt = np.array([a["time_s"] - b["time_s"] for a, b in zip(ppo, los, strict=True)])[both]
    de = np.array([a["effort"] - b["effort"] for a, b in zip(ppo, los, strict=True)])
    sem = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return {
        "rms_diff_m": float(d.mean()), "rms_diff_sem_m": sem, "ppo_better_fraction": float(np.mean(d < 0)),
        "time_diff_s_both_finished": float(dt.mean()) if dt.size else float("nan"), "both_finished": int(both.sum()),
        "effort_diff_Ns": float(de.mean()),
    }


def table(s: dict[str, dict[str, Any]]) -> str:
    rows = [("cross-track RMS (m)", "cross_track_rms_m", "{:.3f}"), ("  std over routes (m)", "cross_track_rms_std_m",
            "{:.3f}"), ("routes finished", "completed_fraction", "{:.0%}"), ("time to finish (s)", "time_to_finish_s",
            "{:.1f}"), ("thrust effort (N s)", "effort_Ns", "{:.1f}"), ("RMS pitch (deg)", "rms_pitch_deg", "{:.2f}"),
            ("RMS speed error (m/s)", "rms_speed_error_ms", "{:.3f}"), ("failed (terminated)", "failed_fraction",
            "{:.0%}")]
    names = list(s)
    out = [f"{'':24s}" + "".join(f"{n:>16s}" for n in names)]
    for label, key, fmt in rows:
        out.append(f"{label:24s}" + "".join(f"{fmt.format(s[n][key]):>16s}" for n in names))
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--use-shipped", action="store_true", help="evaluate the shipped policy (no training)")
    ap.add_argument("--policy", help="evaluate this saved policy (a run folder or NAME.json; no training)")
    ap.add_argument("--episodes", type=int, default=100, help="held-out routes (default 100)")
    ap.add_argument("--timesteps", type=int, help="override total_timesteps")
    ap.add_argument("--seed", type=int, default=1, help="training seed (default 1)")
    ap.add_argument("--config", type=Path, help="hyperparameter TOML (default: training/hyperparams.toml)")
    ap.add_argument("--export", action="store_true", help=f"write the trained policy to training/policies/{STEM}")
    ap.add_argument("--out", type=Path, default=Path("runs/bench/waypoint"), help="run folder")
    ap.add_argument("--json", type=Path, help="write the report as JSON")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    if args.json:
        from autolycus_mj.atomic import check_output_file

        check_output_file(args.json, suffixes=(".json",))  # its folder made, before the training

    from autolycus_mj.training.policies import export_policy, load_policy

    report: dict[str, Any] = {"env_id": ENV_ID, "machine": platform.platform(), "cpu_count": os.cpu_count(),
                              "python": sys.version.split()[0]}
    final = None  # the run's final policy, when the best periodic evaluation is the one selected
    if args.use_shipped or args.policy:
        predictor = load_policy(args.policy or "ppo", ENV_ID)
        report["policy"] = args.policy or "shipped"
    else:
        from autolycus_mj.training.train import train

        cfg = resolve_config(ENV_ID, args.config, {"total_timesteps": args.timesteps, "seed": args.seed})
        report["load_before"] = os.getloadavg()
        result = train(cfg, args.out, progress=not args.no_progress, verbose=1, overwrite=True)
        report["load_after"] = os.getloadavg()
        meta = result.metadata
        report |= {"train_wall_s": meta["wall_time_s"], "timesteps": meta["timesteps"], "seed": meta["seed"],
                   "residual": cfg.residual, "eval_history": meta["eval"]["history"], "policy": str(args.out)}
        # the trained policy: the run's best periodic evaluation (validation seeds EVAL_SEED_BASE + k, by mean
        # return), else its final policy; the saved files, loaded as a user loads them
        best = args.out / "checkpoints" / "best.json"
        chosen = best if best.is_file() else args.out
        best_at = (meta["eval"]["best"] or {}).get("timesteps") if best.is_file() else None
        report |= {"chosen": str(chosen), "chosen_at_timesteps": best_at,
                   "chosen_at_wall_s": (meta["eval"]["best"] or {}).get("wall_time_s") if best_at else None}
        predictor = load_policy(str(chosen), ENV_ID)
        if chosen != args.out:
            final = load_policy(str(args.out), ENV_ID)
        if args.export:
            dest = Path(__file__).resolve().parents[1] / "training" / "policies" / STEM
            export_policy(chosen, dest, ENV_ID, overwrite=True)
            report["exported"] = str(dest)
            print(f"exported {dest}.json + .safetensors", flush=True)
    print(f"policy: {predictor!r}", flush=True)
    seeds = [TEST_SEED_BASE + k for k in range(args.episodes)]
    env_kwargs = {"randomize": True}
    t = time.perf_counter()
    eps = {"ppo": evaluate_routes(predictor, seeds, env_kwargs),
           "los": evaluate_routes(load_policy("los", ENV_ID), seeds, env_kwargs)}
    if final is not None:
        eps["ppo_final"] = evaluate_routes(final, seeds, env_kwargs)
    report["eval_wall_s"] = round(time.perf_counter() - t, 1)
    s = {name: summary(e) for name, e in eps.items()}
    p = paired(eps["ppo"], eps["los"])
    report |= {"seeds": f"{TEST_SEED_BASE} + k, k < {args.episodes}", "env_kwargs": env_kwargs, "summary": s,
               "paired_ppo_minus_los": p}
    if final is not None:
        report["paired_final_minus_los"] = paired(eps["ppo_final"], eps["los"])
    print(f"\n{ENV_ID}, {args.episodes} held-out routes ({report['seeds']}, randomize=True), PPO ({predictor!r}) vs "
          "LOS+PID" + (" (and the run's final policy, not the one selected)" if final is not None else "") + ":")
    cols = {"PPO": s["ppo"], "LOS+PID": s["los"]}
    if final is not None:
        cols["PPO final"] = s["ppo_final"]
    print(table(cols))
    if final is not None:
        q = report["paired_final_minus_los"]
        print(f"paired PPO final - LOS: cross-track RMS {q['rms_diff_m']:+.4f} +- {q['rms_diff_sem_m']:.4f} m")
    print(f"paired PPO - LOS: cross-track RMS {p['rms_diff_m']:+.4f} +- {p['rms_diff_sem_m']:.4f} m (PPO better on "
          f"{p['ppo_better_fraction']:.0%} of routes); time to finish {p['time_diff_s_both_finished']:+.1f} s "
          f"({p['both_finished']} routes both finished); effort {p['effort_diff_Ns']:+.1f} N s")
    beats = (p["rms_diff_m"] + 2 * p["rms_diff_sem_m"] < 0
             and s["ppo"]["completed_fraction"] >= s["los"]["completed_fraction"])
    report["beats_los"] = bool(beats)
    if "train_wall_s" in report:
        report["within_time_budget"] = report["train_wall_s"] <= TIME_BUDGET_S
        if report.get("chosen_at_timesteps"):
            print(f"selected: the best periodic evaluation, at {report['chosen_at_timesteps']} steps "
                  f"({report['chosen_at_wall_s']:.1f} s into training)")
        print(f"training: {report['timesteps']} steps in {report['train_wall_s']:.1f} s wall (budget "
              f"{TIME_BUDGET_S:.0f} s); load average before {tuple(round(x, 2) for x in report['load_before'])}, "
              f"after {tuple(round(x, 2) for x in report['load_after'])}; {os.cpu_count()} CPUs")
    ok = beats and report.get("within_time_budget", True)
    print(f"PPO beats LOS+PID on held-out routes: {'YES' if beats else 'NO'}"
          + ("" if "train_wall_s" not in report else
             f"; training within {TIME_BUDGET_S:.0f} s: {'YES' if report['within_time_budget'] else 'NO'}"))
    if args.json:
        from autolycus_mj.training.evaluation import write_json

        write_json(report, args.json)  # atomically, NaN as null
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
