"""The PPO bar (issue #4): does the learned controller beat the tuned PID, and how long does training take?

    python bench/bench_training.py                    # train both tasks with training/hyperparams.toml, compare
    python bench/bench_training.py --task depth       # one task
    python bench/bench_training.py --use-shipped      # no training: compare the shipped policies
    python bench/bench_training.py --export           # also write the trained policies to training/policies/
    python bench/bench_training.py --json out/bench_training.json

The bar, per task, on 100 held-out randomised episodes (seeds ``TEST_SEED_BASE + k``, never used in training):
PPO's mean RMS tracking error is below the tuned PID's (``envs.controllers``), with thrust effort at most
1.2 x the PID's, and far below the thesis controllers'.

Time to the bar: training evaluates the policy every ``eval_freq`` steps on validation seeds
(``EVAL_SEED_BASE + k``, also held out). At the first evaluation where the validation metrics pass the bar
against the PID's on the same validation seeds, the bench checks the 100 test episodes too (that check's time
is excluded from the training clock); the reported time is the training wall time (env construction, rollouts,
updates and the validation evaluations included; imports excluded) at the first evaluation that passes on both.
Training then runs to ``total_timesteps`` (or stops there with ``--stop-at-bar``), and the final model is
compared on the test episodes. Timings are wall clock on whatever machine runs this; say which.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.training.config import EVAL_SEED_BASE, TEST_SEED_BASE, resolve_config

TASKS = {"depth": "Autolycus-Depth-v0", "heading": "Autolycus-Heading-v0"}
EFFORT_RATIO = 1.2
BASELINES = ("pid", "thesis", "thesis-bangbang")


def passes(ppo: dict[str, Any], pid: dict[str, Any]) -> bool:
    """The bar's PID part on flat summaries (means): lower RMS error, effort at most 1.2x."""
    return ppo["rms_error"] < pid["rms_error"] and ppo["effort"] <= EFFORT_RATIO * pid["effort"]


def run_task(env_id: str, args: argparse.Namespace) -> dict[str, Any]:
    from autolycus_mj.training.evaluation import BatchedEvaluator, compare, comparison_table
    from autolycus_mj.training.policies import PPOPredictor, export_policy, load_policy

    test_seeds = [TEST_SEED_BASE + k for k in range(args.episodes)]
    env_kwargs = {"randomize": True}
    report: dict[str, Any] = {"env_id": env_id}
    if args.use_shipped:
        predictor = load_policy("ppo", env_id)
        report["policy"] = "shipped"
    else:
        from autolycus_mj.training.train import train

        overrides = {"total_timesteps": args.timesteps, "seed": args.seed}
        cfg = resolve_config(env_id, args.config, overrides)
        if cfg.eval_freq <= 0:
            cfg = cfg.with_overrides(eval_freq=65_536)
        val_seeds = [EVAL_SEED_BASE + k for k in range(cfg.eval_episodes)]
        val_env = {**cfg.env_kwargs, **cfg.eval_env_kwargs}
        val = BatchedEvaluator(env_id, val_seeds, val_env)
        pid_val = val.summary(load_policy("pid", env_id))
        test = BatchedEvaluator(env_id, test_seeds, env_kwargs)
        pid_test = test.summary(load_policy("pid", env_id))
        print(f"[{env_id}] PID on validation seeds: rms {pid_val['rms_error']:.4f}, effort {pid_val['effort']:.1f}; "
              f"on test seeds: rms {pid_test['rms_error']:.4f}, effort {pid_test['effort']:.1f}", flush=True)
        state: dict[str, Any] = {"bar": None, "excluded_s": 0.0}

        def evaluator(model: Any) -> dict[str, Any]:
            t_start = time.perf_counter()
            pred = PPOPredictor.from_model(model, model.get_vec_normalize_env(), env_id=env_id)
            res = val.summary(pred)
            res["val_passes"] = passes(res, pid_val)
            if res["val_passes"] and state["bar"] is None:
                val_s, excluded_before = time.perf_counter() - t_start, state["excluded_s"]
                t = time.perf_counter()
                res_test = test.summary(pred)
                state["excluded_s"] += time.perf_counter() - t
                res["test_rms_error"], res["test_effort"] = res_test["rms_error"], res_test["effort"]
                res["test_passes"] = passes(res_test, pid_test)
                if res["test_passes"]:
                    state["bar"] = {"timesteps": int(model.num_timesteps), **res_test}
                    state["pending"] = (val_s, excluded_before)
            return res

        def stop(res: dict[str, Any]) -> bool:
            # res["wall_time_s"] is the training clock when this evaluation started; add its validation part,
            # remove the earlier test checks (not training)
            if "pending" in state and "bar_wall_s" not in state:
                val_s, excluded_before = state["pending"]
                state["bar_wall_s"] = round(res["wall_time_s"] + val_s - excluded_before, 1)
            return bool(args.stop_at_bar and state["bar"] is not None)

        out = Path(args.out) / env_id.split("-")[1].lower()
        t0 = time.perf_counter()
        result = train(cfg, out, progress=not args.no_progress, verbose=1, evaluator=evaluator, stop_condition=stop,
                       overwrite=True)  # the bench's own output folder: a rerun replaces it
        report["train_wall_s"] = round(time.perf_counter() - t0, 1)
        report["timesteps"] = result.metadata["timesteps"]
        report["seed"] = result.metadata["seed"]
        report["time_to_bar_s"] = state.get("bar_wall_s")
        report["bar_at_timesteps"] = state["bar"]["timesteps"] if state["bar"] else None
        report["excluded_test_check_s"] = round(state["excluded_s"], 1)
        report["eval_history"] = result.metadata["eval"]["history"]
        report["pid_validation"] = pid_val
        val.close()
        test.close()
        predictor = PPOPredictor.from_model(result.model, result.vecnormalize, env_id=env_id, source=str(out))
        report["policy"] = str(out)
        if args.export:
            stem = f"{env_id.split('-')[1].lower()}_ppo"
            dest = Path(__file__).resolve().parents[1] / "training" / "policies" / stem
            export_policy(out, dest, env_id, overwrite=True)
            files = (dest.with_suffix(".safetensors"), dest.with_suffix(".json"))
            report["exported"] = {p.name: p.stat().st_size for p in files}
            print(f"exported {report['exported']}")
    policies: list[Any] = [("ppo", predictor), *BASELINES]
    results = compare(env_id, policies, args.episodes, seed_base=TEST_SEED_BASE, env_kwargs=env_kwargs)
    print(comparison_table(results), flush=True)
    s = {name: r["summary"] for name, r in results["policies"].items()}
    flat = {name: {"rms_error": v["rms_error"]["mean"], "effort": v["effort"]["mean"]} for name, v in s.items()}
    ppo, pid = flat["ppo"], flat["pid"]
    thesis_best = min(flat[b]["rms_error"] for b in BASELINES[1:])
    keys = ("rms_error", "effort", "settling_time", "overshoot", "rms_pitch", "return")
    report["test"] = {
        name: {k: s[name][k] for k in keys} | {"terminated_fraction": s[name]["terminated_fraction"]} for name in s
    }
    ppo_eps, pid_eps = results["policies"]["ppo"]["per_episode"], results["policies"]["pid"]["per_episode"]
    d = np.array([a["rms_error"] - b["rms_error"] for a, b in zip(ppo_eps, pid_eps, strict=True)])
    report["paired_rms_diff_ppo_minus_pid"] = {"mean": float(d.mean()), "sem": float(d.std(ddof=1) / np.sqrt(d.size)),
                                              "ppo_better_fraction": float(np.mean(d < 0))}
    report["bar"] = {
        "rms_below_pid": ppo["rms_error"] < pid["rms_error"],
        "effort_ratio": ppo["effort"] / pid["effort"],
        "effort_within_1.2": ppo["effort"] <= EFFORT_RATIO * pid["effort"],
        "thesis_rms_over_ppo": thesis_best / ppo["rms_error"],
        "passes": passes(ppo, pid) and thesis_best > 2.0 * ppo["rms_error"],
    }
    b = report["bar"]
    print(f"[{env_id}] bar: PPO rms {ppo['rms_error']:.4f} vs PID {pid['rms_error']:.4f} "
          f"(paired diff {report['paired_rms_diff_ppo_minus_pid']['mean']:+.4f} +- "
          f"{report['paired_rms_diff_ppo_minus_pid']['sem']:.4f}), effort ratio {b['effort_ratio']:.3f}, "
          f"best thesis rms / PPO rms {b['thesis_rms_over_ppo']:.1f}x -> {'PASS' if b['passes'] else 'FAIL'}"
          + (f"; time to bar {report['time_to_bar_s']:.1f} s" if report.get("time_to_bar_s") is not None else ""),
          flush=True)
    return report


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=[*TASKS, "both"], default="both")
    ap.add_argument("--use-shipped", action="store_true", help="compare the shipped policies (no training)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--timesteps", type=int, help="override total_timesteps")
    ap.add_argument("--seed", type=int, help="training seed (default: the config's, else drawn)")
    ap.add_argument("--config", type=Path, help="hyperparameter TOML (default: training/hyperparams.toml)")
    ap.add_argument("--stop-at-bar", action="store_true", help="stop training once the bar is reached")
    ap.add_argument("--export", action="store_true", help="write the trained policies to training/policies/")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"), help="run directories (default runs/bench)")
    ap.add_argument("--json", type=Path, help="write the report as JSON")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    tasks = list(TASKS.values()) if args.task == "both" else [TASKS[args.task]]
    t0 = time.perf_counter()
    reports = [run_task(env_id, args) for env_id in tasks]
    info = {"machine": platform.platform(), "cpu_count": os.cpu_count(), "python": sys.version.split()[0],
            "total_wall_s": round(time.perf_counter() - t0, 1)}
    print(json.dumps({"summary": [{k: r.get(k) for k in ("env_id", "time_to_bar_s", "train_wall_s", "timesteps",
                                                          "bar")} for r in reports], **info}, indent=1, default=str))
    if args.json:
        from autolycus_mj.training.evaluation import write_json

        write_json({"reports": reports, **info}, args.json)
    return 0 if all(r["bar"]["passes"] for r in reports) else 1


if __name__ == "__main__":
    sys.exit(main())
