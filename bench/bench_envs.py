"""Environment throughput: single env, the batched vector env, and gymnasium's SyncVectorEnv, side by side.

    python bench/bench_envs.py            # N = 1, 16, 256, 1024 (building the 1024-vehicle model takes a while)
    python bench/bench_envs.py --quick    # N up to 256, fewer steps

Prints, for ``Autolycus-Depth-v0`` with random actions (autoreset on; 10 physics steps per env step):

1. env steps/s of one env (``gymnasium.make``, with its wrappers);
2. env steps/s (summed over vehicles) of the batched env (``gymnasium.make_vec``, vector_entry_point) at
   N = 1, 16, 256, 1024, and of ``SyncVectorEnv`` over N single envs at N = 16 and 256;
3. physics vehicle-steps/s = env steps/s x frame_skip, and the goals: >= 1 M vehicle-steps/s at N = 1024,
   batched >= 10x SyncVectorEnv at N = 256 (ratios printed).

Timings: time.perf_counter, one warm-up block, best of ``--repeats``. Timing goals live here, never in tests.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import autolycus_mj.envs  # noqa: F401  (registers the tasks)
from autolycus_mj import kernel

ENV_ID = "Autolycus-Depth-v0"


def _best(fn: Callable[[], float], repeats: int) -> float:
    fn()  # warm-up
    return min(fn() for _ in range(repeats))


def bench_single(steps: int, repeats: int) -> float:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4)).astype(np.float32)

    def run() -> float:
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return time.perf_counter() - t0

    return steps / _best(run, repeats)


def bench_vector(n: int, steps: int, repeats: int, mode: str) -> tuple[float, float]:
    t0 = time.perf_counter()
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode=mode)
    build = time.perf_counter() - t0
    venv.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 4)).astype(np.float32)

    def run() -> float:
        t0 = time.perf_counter()
        for a in actions:
            venv.step(a)
        return time.perf_counter() - t0

    rate = n * steps / _best(run, repeats)
    venv.close()
    return rate, build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N up to 256, fewer steps")
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats (best is reported)")
    args = ap.parse_args()
    repeats = args.repeats or (2 if args.quick else 3)
    frame_skip = gym.make(ENV_ID).unwrapped.frame_skip
    print(f"{ENV_ID}: random actions, frame_skip = {frame_skip}; {platform.processor() or platform.machine()}, "
          f"python {platform.python_version()}, fluid kernel: "
          f"{'C' if kernel.available() else 'unavailable (' + str(kernel.unavailable_reason) + ')'}")

    single = bench_single(300 if args.quick else 1000, repeats)
    rows: list[tuple[str, int, float, float]] = [("single env (gymnasium.make)", 1, single, 0.0)]
    sizes = (1, 16, 256) if args.quick else (1, 16, 256, 1024)
    batched: dict[int, float] = {}
    for n in sizes:
        steps = max(10, (3000 if args.quick else 10000) // n)
        rate, build = bench_vector(n, steps, repeats, "vector_entry_point")
        batched[n] = rate
        rows.append(("batched (vector_entry_point)", n, rate, build))
    sync: dict[int, float] = {}
    for n in (16, 256):
        steps = max(5, (600 if args.quick else 2000) // n)
        rate, build = bench_vector(n, steps, repeats, "sync")
        sync[n] = rate
        rows.append(("SyncVectorEnv of single envs", n, rate, build))

    print(f"\n{'env':32s} {'N':>5s} {'env steps/s':>13s} {'vehicle-steps/s':>16s} {'build (s)':>10s}")
    for name, n, rate, build in rows:
        print(f"{name:32s} {n:5d} {rate:13,.0f} {rate * frame_skip:16,.0f} {build:10.2f}")

    print("\ngoals")
    for n in (16, 256):
        print(f"  batched / SyncVectorEnv at N = {n:4d}: {batched[n] / sync[n]:6.1f}x"
              + ("   (goal >= 10x)" if n == 256 else ""))
    big = max(batched)
    vs = batched[big] * frame_skip
    print(f"  physics vehicle-steps/s at N = {big}: {vs:,.0f}  (goal >= 1,000,000 at N = 1024)"
          + ("" if big == 1024 else "  [--quick: N = 1024 not run]"))


if __name__ == "__main__":
    main()
