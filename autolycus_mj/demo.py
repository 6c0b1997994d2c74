"""``autolycus-mj demo``: the main job on the embedded default vehicle.

1. the six chapter-5 maneuvers with thesis-style plots and the validation table;
2. a learned (shipped PPO) depth controller's rollout beside the tuned PID, recorded for Rerun;
3. a diagnosis of concealed physics on a small synthetic campaign, and of the thesis's 53.4 g descent
   (a reconstruction from the thesis's reported figures), with their reports.

Every stage writes into ``--out`` and prints where. A stage whose optional dependency is missing says so
and the demo fails (exit code 1) rather than pretending.
"""

from __future__ import annotations

import argparse
import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path


def _stage(title: str, fn: Callable[[], None], failures: list[str]) -> None:
    print(f"\n=== {title} ===", flush=True)
    t0 = time.perf_counter()
    try:
        fn()
    except Exception as exc:  # the demo reports and goes on, then exits non-zero
        traceback.print_exc()
        failures.append(f"{title}: {exc}")
    print(f"--- {title}: {time.perf_counter() - t0:.1f} s", flush=True)


def run_demo(out: Path, *, quick: bool = False) -> int:
    out.mkdir(parents=True, exist_ok=True)
    failures: list[str] = []

    def maneuvers() -> None:
        from .maneuvers import print_validation, run_all

        rows = run_all(out / "maneuvers")
        print_validation(rows)
        print(f"recordings and plots: {out / 'maneuvers'}")

    def controller() -> None:
        from .training.policies import demo_rollout

        summary = demo_rollout(out / "controller", episodes=5 if quick else 20)
        print(json.dumps(summary, indent=2))

    def diagnosis() -> None:
        from .identification import demo_diagnosis

        summary = demo_diagnosis(out / "diagnosis", quick=quick)
        print(json.dumps(summary, indent=2))

    _stage("1. thesis maneuvers and validation", maneuvers, failures)
    _stage("2. learned depth controller vs PID (Rerun recording)", controller, failures)
    _stage("3. diagnosis of concealed physics", diagnosis, failures)
    if failures:
        print("\nDEMO INCOMPLETE:\n  " + "\n  ".join(failures))
        return 1
    print(f"\ndemo done; everything is in {out}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="run the main demo (maneuvers, validation, PPO in Rerun, diagnosis)")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    p.add_argument("--quick", action="store_true", help="fewer episodes and a smaller campaign")
    p.set_defaults(func=lambda a: run_demo(a.out, quick=a.quick))
