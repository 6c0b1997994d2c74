"""The loop of issue #11 part 2, end to end: diagnose a "real" vehicle, train on what was found, try it on that vehicle.

    python bench/bench_plant_loop.py                       # the depth half, sizes from training/hyperparams.toml
    python bench/bench_plant_loop.py --task heading        # the heading half (a 0.06 m/s cross current)
    python bench/bench_plant_loop.py --timesteps 400000    # smaller training (say so when reporting)
    python bench/bench_plant_loop.py --out out/plant_loop --json out/plant_loop/result.json

1. **Plant**: thruster lag 0.5 s on every thruster and hull compressibility 0.15 N/m below 4 m
   (``thruster_lag:tau=0.5;buoyancy_depth:dB_dz=0.15,z0=4``). Its recordings come from the independent truth
   (``autolycus_mj.truth.campaign``: solve_ivp on its own implementation of the equations; channels u, z, theta,
   psi at the logger's rates, realistic noise), fitted set and held-out set (surge, descent, depth steps and
   dive steps, which reach about 5 m); ``truth/truth.json`` is the plant file. No coefficient error: the tasks
   take their inertias from the MJCF, so a truth with perturbed inertias could not be simulated as the plant
   (``envs.plant`` refuses it).
2. **Diagnose** the fitted recordings with the held-out ones (``autolycus_mj.identification.diagnose``, all
   nine candidates, defaults). What it named, with parameters and CIs, is printed as it is; the loop goes on
   with whatever it found (named nothing: the diagnosed vehicle is the refitted coefficients alone). A named
   parameter without a CI is held at its value (``--missing-ci point``), and said so.
3. **Train** PPO on the diagnosed vehicle: ``autolycus-mj train --env Autolycus-Depth-v0 --vehicle
   diagnosis.json --init-policy ppo`` (the depth settings of training/hyperparams.toml; each named effect's
   parameters drawn per episode from its CI; sensor noise scale 1), starting from the shipped nominal policy's
   weights and observation statistics (``--init-policy none``: a fresh network, which does not learn here, see
   below).
4. **Retune the PID** on the diagnosed vehicle: a grid over the integrator (gain, limit, window) and the depth
   gain (:data:`PID_GRID`, 24 points), scored by the mean RMS depth error on validation episodes (seeds
   ``EVAL_SEED_BASE + k``) of the diagnosed vehicle with its CI randomisation.
5. **On the plant** (``--plant truth.json``: the simulator with the truth's effects, sensor noise scale 1),
   ``--episodes`` held-out episodes (seeds ``TEST_SEED_BASE + k``): the shipped PPO (trained on the nominal,
   randomised vehicle: "nominal PPO"), the diagnosed PPO, the PID as shipped, the retuned PID.

Goal (issue #11): the diagnosed PPO's mean RMS depth error on the plant at most 0.7 x the nominal PPO's, and below
the retuned PID's. The bench also gives each plant episode a lower bound on its RMS error
(``envs.plant.plant_depth_bounds``: ``envs.bounds`` with the compressibility's most possible help on descents) and
says how much any controller could cut.

The heading half (``--task heading``, :data:`TASKS`): the plant has a uniform current of 0.06 m/s towards east
(``current:vx=0,vy=0.06``), recorded with the navigation channels (positions: a uniform current shows in neither
the speed log nor the attitude) in surge, turn, zigzag and depth-step maneuvers; the same steps follow on
``Autolycus-Heading-v0`` (PID grid: heading gain, integrator gain and limit). ``envs.bounds`` has no heading bound
with a current, so none is given.

Measured 2026-12-16 (``python bench/bench_plant_loop.py --out /tmp/pl/out --json /tmp/pl/result.json``: the whole
loop, diagnosis included; defaults: 1.2M PPO steps (training/hyperparams.toml), 100 plant episodes; 2 cores shared
with one other job; 403 s: diagnosis 157 s, training 179 s, PID tuning 50 s): the diagnosis named buoyancy_depth
(dB_dz 0.159 +- 0.019 N/m, z0 4.075 +- 0.091 m) and thruster_lag (tau 0.531 +- 0.016 s: 6 % long, the truth outside
its CI), held-out NRMSE down 53 %. On the plant, RMS depth error: nominal PPO 0.7912 +- 0.554 m, diagnosed PPO (from
the nominal policy) 0.7897 +- 0.558 m, PID as shipped 0.8172 m, PID retuned 0.8146 m (k_i 2.0, i_max 1.5, i_window
1.0, k_z 0.8); bound 0.6606 m. Paired: diagnosed PPO - retuned PID -0.0250 +- 0.0036 m (better on 82 % of the
episodes), - nominal PPO -0.0015 +- 0.0022 m (44 %). Goal 2 (beat the retuned PID) reached; goal 1 (30 % below the
nominal PPO) NOT reached: 0.2 %, and out of reach on this plant, where no controller can get below the bound, 16.5 %
under the nominal PPO (its excess over the bound is 0.131 m, the diagnosed PPO's 0.129 m). With the depth policy
shipped until 2026-12-15 (800k steps, effort weight 0.5; the diagnosis of an earlier commit reused): nominal PPO
0.8126 m, diagnosed PPO 0.7940 m, 2.3 % (18.7 % allowed).

Why a fresh network failed (the earlier run: 2.805 m on the plant, validation 3.07 m at 65k steps and 2.80 m at
800k): PPO with these settings does not learn depth holding on a vehicle that is not neutrally buoyant. The
zero-thrust policy scores 2.78 m on the diagnosed vehicle (a fresh-network PPO after 800k steps 2.80 m: nothing
learnt); 65k-step runs on the nominal vehicle, randomise off: neutral 1.77 m, 1 N heavy 2.69 m, 1 N light 2.86 m
(zero thrust 1.96 m); 196k steps: neutral 1.54 m, nominal randomised + compressibility 3.56 m, diagnosed vehicle
with depth_weight 0.6 3.00 m, attitude_weight 2 3.11 m, gamma 0.99 3.18 m; on the 1 N heavy vehicle (zero thrust
2.56 m on the validation seeds) 65k steps with more exploration (log_std_init 0) 2.75 m, state-dependent
exploration (gSDE, resampled every 2 s) 2.60 m, no reward normalisation 2.66 m. The mechanism is not pinned down.
Ruled out: the training and evaluation
envs differ (the PID earns the same return per episode in the SB3 training env as in evaluation; validation during
training equals the evaluation after loading, so the observation statistics travel with the policy), early
terminations (none), the reward (with the training weights the PID earns 889 per episode on the diagnosed vehicle,
the fresh-network PPO 337: the reward asks for depth holding). Starting from the nominal policy (shipped until
2026-12-15), which holds depth already, 196k steps give 0.798 m on the plant and 800k 0.794 m.

Heading half, measured 2026-12-15 (``python bench/bench_plant_loop.py --task heading --out /tmp/hc/bench_heading
--timesteps 393216 --json /tmp/hc/bench_heading/result.json``: a smaller fine-tune than the 1.5M steps of
hyperparams.toml; load 6-8; 446 s: diagnosis 328 s, training 73 s): the diagnosis named current (vx -0.0007 +-
0.0003, vy 0.0602 +- 0.0003 m/s; truth 0, 0.06), held-out NRMSE down 92 %. On the plant, 100 episodes, RMS
heading error: nominal PPO 30.42 +- 22.7 deg, diagnosed PPO (from the nominal policy) 30.58 +- 22.9 deg, PID as
shipped 31.40 deg, PID retuned 31.38 deg (k_psi 0.8, k_ipsi 0.4, ipsi_max 0.2). Paired: diagnosed PPO - retuned PID
-0.80 +- 0.28 deg (better on 76 %), - nominal PPO +0.16 +- 0.09 deg (no gain). Goal 2 reached, goal 1 NOT (+0.5 %,
the wrong way): the current costs the nominal controllers little (64 nominal-vehicle episodes: the shipped PPO
29.81 deg in still water, 29.95 deg with vy = 0.06 m/s, 29.89 deg with vx = 0.06 m/s; the PID 31.13 / 31.17 deg),
so there is almost nothing for a controller that knows the current to win back.

All controllers here are -v0 controllers (the shipped PPOs are v0 policies: +-1.75 N per thruster).
Timings are wall clock on whatever machine runs this; say which, and how loaded it was.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ENV_ID = "Autolycus-Depth-v0"
PLANT_EFFECTS = "thruster_lag:tau=0.5;buoyancy_depth:dB_dz=0.15,z0=4.0"
MANEUVERS = ("surge", "descent", "depth_steps", "dive_steps")
# PID retuning grid (PIDDepth keyword arguments; shipped: k_i 0.6, i_max 0.6 N, i_window 0.3 m, k_z 0.4): the
# integrator is what can hold a vehicle that gets heavier with depth (0.15 N/m below 4 m is 2.4 N at 20 m)
PID_GRID: dict[str, tuple[float, ...]] = {
    "k_i": (0.6, 2.0),
    "i_max": (0.6, 1.5, 3.5),
    "i_window": (0.3, 1.0),
    "k_z": (0.4, 0.8),
}
# the two halves of the loop (--task): the depth plant above, and the heading plant of a 0.06 m/s current towards
# east (across the vehicle on northward headings), recorded with the navigation channels (positions: a uniform
# current does not show in the speed log or the attitude alone); the heading PID's grid: its heading loop's gain,
# integrator gain and limit (PIDHeading; shipped k_psi 0.4, k_ipsi 0.1, ipsi_max 0.2 N m)
TASKS: dict[str, dict[str, Any]] = {
    "depth": {"env_id": ENV_ID, "effects": PLANT_EFFECTS, "maneuvers": MANEUVERS, "channels": "real",
              "pid_grid": PID_GRID, "unit": "m", "what": "depth"},
    "heading": {"env_id": "Autolycus-Heading-v0", "effects": "current:vx=0.0,vy=0.06",
                "maneuvers": ("surge", "turn", "zigzag", "depth_steps"), "channels": "nav",
                "pid_grid": {"k_psi": (0.4, 0.8), "k_ipsi": (0.1, 0.4), "ipsi_max": (0.2, 0.6)}, "unit": "deg",
                "what": "heading"},
}
GOAL_CUT = 0.30  # diagnosed PPO at least 30 % below the nominal PPO


def _rms(eps: list[dict[str, Any]]) -> float:
    return float(np.mean([e["rms_error"] for e in eps]))


def retune_pid(env_kwargs: dict[str, Any], episodes: int, log: Any, *, env_id: str = ENV_ID,
               grid: dict[str, tuple[float, ...]] | None = None) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Grid search (default :data:`PID_GRID`) on validation seeds of the diagnosed vehicle; (best kwargs, table)."""
    from autolycus_mj.envs.controllers import get_policy
    from autolycus_mj.envs.metrics import evaluate_policy
    from autolycus_mj.training.config import EVAL_SEED_BASE

    grid = PID_GRID if grid is None else grid
    seeds = [EVAL_SEED_BASE + k for k in range(episodes)]
    rows = []
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        kw = dict(zip(keys, values, strict=True))
        eps = evaluate_policy(env_id, get_policy("pid", env_id, **kw), seeds=seeds, env_kwargs=env_kwargs, record=0)
        rows.append({**kw, "rms_error": _rms(eps), "terminated": float(np.mean([e["terminated"] for e in eps]))})
        log(f"  pid {kw}: RMS {rows[-1]['rms_error']:.4f}")
    best = min(rows, key=lambda r: r["rms_error"])
    return {k: best[k] for k in keys}, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", choices=sorted(TASKS), default="depth", help="which half of the loop (default depth)")
    ap.add_argument("--out", type=Path, default=Path("out/bench_plant_loop"))
    ap.add_argument("--seed", type=int, default=1, help="campaign seed and training seed")
    ap.add_argument("--timesteps", type=int, help="PPO timesteps (default: training/hyperparams.toml, 1.2M for depth)")
    ap.add_argument("--episodes", type=int, default=100, help="held-out episodes on the plant per controller")
    ap.add_argument("--tune-episodes", type=int, default=32, help="validation episodes per PID grid point")
    ap.add_argument("--json", type=Path, help="write the results as JSON")
    ap.add_argument("--diagnosis", type=Path, help="reuse this diagnosis.json instead of diagnosing (step 2 skipped; "
                    "for re-runs of the later steps, and plumbing checks)")
    ap.add_argument("--n-envs", type=int, help="PPO vehicles side by side (default: hyperparams.toml)")
    ap.add_argument("--init-policy", default="ppo",
                    help="the diagnosed PPO starts from this policy (train --init-policy; default ppo: the shipped "
                    "nominal policy, adapted to the diagnosed vehicle); 'none' for a fresh network")
    args = ap.parse_args(argv)
    task = TASKS[args.task]
    env_id, plant_effects, unit, what = task["env_id"], task["effects"], task["unit"], task["what"]

    from autolycus_mj.cli import main as cli
    from autolycus_mj.envs.plant import PlantFileError, load_plant, plant_depth_bounds, plant_env_kwargs
    from autolycus_mj.identification import diagnose
    from autolycus_mj.training.config import TEST_SEED_BASE
    from autolycus_mj.training.evaluation import compare
    from autolycus_mj.training.policies import load_policy
    from autolycus_mj.truth import campaign

    t_all = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t_all:7.1f} s] {msg}", flush=True)

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}

    # 1. the plant and its recordings (independent truth) ------------------------------------------------------
    t = time.perf_counter()
    camp = campaign(out / "campaign", effects=plant_effects, channels=task["channels"], seed=args.seed,
                    maneuvers=task["maneuvers"], rates="logger", heading="unwrapped")
    times["campaign_s"] = time.perf_counter() - t
    plant = load_plant(camp.truth_path)
    log(f"plant: {plant.describe()}")
    log(f"recordings: {[p.name for p in camp.recordings]} + held out {[p.name for p in camp.holdout]}")

    # 2. diagnose ----------------------------------------------------------------------------------------------
    t = time.perf_counter()
    if args.diagnosis is None:
        diag_dir = out / "diagnosis"
        d = diagnose(camp.recordings, holdout=camp.holdout, out_dir=diag_dir, report=False, verbose=True)
        diag_path = diag_dir / "diagnosis.json"
        dd = d.as_dict()
    else:
        diag_path = args.diagnosis
        dd = json.loads(diag_path.read_text(encoding="utf-8"))
        log(f"REUSING {diag_path} (not a diagnosis of this campaign unless it was made from it)")
    times["diagnosis_s"] = time.perf_counter() - t
    named = [e["name"] for e in dd["effects"]]
    log(f"diagnosis ({times['diagnosis_s']:.0f} s): {dd['headline']}")
    for e in dd["effects"]:
        log(f"  named {e['name']}: parameters {e['parameters']}, 95 % CI half-widths {e['ci']}")
    truth_named = sorted(plant.effects.values)
    missed = [n for n in truth_named if n not in named]
    wrong = [n for n in named if n not in truth_named]
    log(f"  the plant has {truth_named}; named {named}; missed {missed}; not in the plant {wrong}")
    missing_ci = "raise"
    try:
        diagnosed = load_plant(diag_path)
    except PlantFileError as exc:
        if "is null" not in str(exc):
            raise
        log(f"  {exc}\n  -> going on with --missing-ci point")
        missing_ci = "point"
        diagnosed = load_plant(diag_path, missing_ci=missing_ci)
    log(f"diagnosed vehicle: {diagnosed.describe()}")

    # 3. train PPO on the diagnosed vehicle --------------------------------------------------------------------
    t = time.perf_counter()
    run = out / "ppo_diagnosed"
    train_args = ["train", "--env", env_id, "--plant", str(diag_path), "--missing-ci", missing_ci, "--seed",
                  str(args.seed), "--out", str(run), "--overwrite", "--no-progress"]
    if args.timesteps:
        train_args += ["--timesteps", str(args.timesteps)]
    if args.n_envs:
        train_args += ["--n-envs", str(args.n_envs)]
    init_policy = None if args.init_policy.lower() == "none" else args.init_policy
    if init_policy is not None:
        train_args += ["--init-policy", init_policy]
    log("train: autolycus-mj " + " ".join(train_args))
    rc = cli(train_args)
    if rc != 0:
        log(f"training failed (exit {rc})")
        return rc
    times["training_s"] = time.perf_counter() - t
    meta = json.loads((run / "metadata.json").read_text())
    log(f"trained {meta['timesteps']} steps in {meta['wall_time_s']:.0f} s")

    # 4. retune the PID on the diagnosed vehicle ---------------------------------------------------------------
    t = time.perf_counter()
    diag_kw, _ = plant_env_kwargs(diag_path, randomize_effects=True, missing_ci=missing_ci)
    best_pid, grid = retune_pid(diag_kw, args.tune_episodes, log, env_id=env_id, grid=task["pid_grid"])
    times["pid_tuning_s"] = time.perf_counter() - t
    log(f"retuned PID ({len(grid)} grid points x {args.tune_episodes} episodes, {times['pid_tuning_s']:.0f} s): "
        f"{best_pid}")

    # 5. everything on the plant -------------------------------------------------------------------------------
    t = time.perf_counter()
    from autolycus_mj.envs.controllers import get_policy

    plant_kw, _ = plant_env_kwargs(camp.truth_path)
    pols = [("nominal PPO", load_policy("ppo", env_id)), ("diagnosed PPO", load_policy(str(run), env_id)),
            ("PID (shipped)", get_policy("pid", env_id)), ("PID (retuned)", get_policy("pid", env_id, **best_pid))]
    res = compare(env_id, pols, args.episodes, seed_base=TEST_SEED_BASE, env_kwargs=plant_kw)
    if what == "depth":
        bound = plant_depth_bounds(env_id, plant_kw, [TEST_SEED_BASE + k for k in range(args.episodes)])
    else:  # envs.bounds has no heading bound with a current (its sway-yaw allowance assumes still water)
        bound = np.full(args.episodes, math.nan)
    times["plant_evaluation_s"] = time.perf_counter() - t
    rows = {}
    for name, r in res["policies"].items():
        s = r["summary"]
        rows[name] = {k: s[k]["mean"] for k in ("rms_error", "rms_error_bound", "excess_over_bound", "effort",
                                                "rms_pitch")}
        rows[name]["rms_error_std"] = s["rms_error"]["std"]
        rows[name]["terminated_fraction"] = s["terminated_fraction"]
        eps = r["per_episode"]
        if what == "depth" and all(e["length"] == eps[0]["length"] for e in eps):  # full length: the bound holds
            rows[name]["rms_error_bound"] = float(bound.mean())
            rows[name]["excess_over_bound"] = float(np.mean([e["rms_error"] for e in eps]) - bound.mean())
    print()
    print(f"On the plant ({plant_effects}), {args.episodes} held-out episodes (seeds {TEST_SEED_BASE} + k), "
          f"{env_id}, sensor noise scale {plant_kw.get('obs_noise')}:")
    head = f"RMS {what} error ({unit})"
    print(f"{'controller':<16} {head:>22} {f'bound ({unit})':>10} {f'excess ({unit})':>11} {'effort (N s)':>13} "
          f"{'terminated':>11}")
    for name, r in rows.items():
        print(f"{name:<16} {r['rms_error']:>13.4f} ± {r['rms_error_std']:<6.3f} {r['rms_error_bound']:>10.4f} "
              f"{r['excess_over_bound']:>11.4f} {r['effort']:>13.1f} {100 * r['terminated_fraction']:>10.0f} %")
    nom, dia, pid_rt = (rows[k]["rms_error"] for k in ("nominal PPO", "diagnosed PPO", "PID (retuned)"))
    cut = 1.0 - dia / nom if nom > 0 else math.nan
    goal_cut, goal_pid = cut >= GOAL_CUT, dia < pid_rt
    print()
    per = {name: np.array([e["rms_error"] for e in r["per_episode"]]) for name, r in res["policies"].items()}
    paired = {}
    for other in ("nominal PPO", "PID (retuned)"):  # same episodes: paired differences
        d = per["diagnosed PPO"] - per[other]
        paired[other] = {"mean": float(d.mean()), "se": float(d.std(ddof=1) / math.sqrt(len(d))),
                         "better_fraction": float(np.mean(d < 0))}
        print(f"diagnosed PPO - {other}: {d.mean():+.4f} +- {paired[other]['se']:.4f} {unit} (mean +- standard error "
              f"of the paired differences), better on {np.mean(d < 0):.0%} of the episodes")
    best_cut = 1.0 - float(bound.mean()) / nom if nom > 0 else math.nan
    print(f"diagnosis named {named or 'nothing'} (the plant has {truth_named}); diagnosed PPO trained from "
          f"{init_policy or 'a fresh network'}")
    if math.isfinite(best_cut):
        print(f"physical bound on the plant: mean RMS {bound.mean():.4f} {unit} over the {args.episodes} episodes (no "
              f"controller gets below it): the most any controller can cut the nominal PPO's RMS is {best_cut:.1%}")
    else:
        print("no physical bound on this plant (envs.bounds covers no current)")
    print(f"goal 1: diagnosed PPO cuts the nominal PPO's RMS by >= {GOAL_CUT:.0%}: {cut:+.1%} -> "
          f"{'REACHED' if goal_cut else 'NOT reached'}"
          + ("" if goal_cut or not best_cut < GOAL_CUT
             else f" (out of reach on this plant: the bound allows {best_cut:.1%})"))
    print(f"goal 2: diagnosed PPO beats the retuned PID: {dia:.4f} vs {pid_rt:.4f} {unit} -> "
          f"{'REACHED' if goal_pid else 'NOT reached'}")
    times["total_s"] = time.perf_counter() - t_all
    print("times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()))
    if args.json:
        from autolycus_mj.atomic import atomic_write_json

        atomic_write_json(args.json, {
            "task": args.task, "env_id": env_id, "unit": unit,
            "plant": {"effects": plant_effects, **plant.source()}, "diagnosis": {
                "path": str(diag_path), "named": named, "headline": dd["headline"], "effects": dd["effects"],
                "missing_ci": missing_ci, "reused": args.diagnosis is not None},
            "training": {"run": str(run), "timesteps": meta["timesteps"], "wall_time_s": meta["wall_time_s"],
                         "init_policy": init_policy},
            "plant_bound": {"mean": float(bound.mean()) if what == "depth" else None,
                            "per_episode": bound.tolist() if what == "depth" else None,
                            "best_cut": best_cut if math.isfinite(best_cut) else None},
            "pid_retuned": best_pid, "pid_grid": grid, "plant_results": rows, "paired": paired,
            "episodes": args.episodes,
            "goal": {"cut": cut, "cut_reached": goal_cut, "beats_retuned_pid": goal_pid}, "times": times})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
