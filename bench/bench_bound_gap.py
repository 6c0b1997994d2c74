"""How close can a controller get to the physical bound (issue #11 part 3)? The shipped PPO and the tuned PID
against classical controllers that turn or dive at saturation, as excess over ``envs/bounds.py``'s bound.

    python bench/bench_bound_gap.py                  # both tasks, 100 held-out episodes each
    python bench/bench_bound_gap.py --task heading --episodes 50

The goal of issue #11 is PPO's excess over the bound at most half the PID's. This bench says whether that is in
reach at all: if a controller that already moves at the vehicle's limit (saturated yaw or heave towards the
target, braking as late as the drag allows) keeps a large excess, the bound is loose there and the goal asks for
more than any controller can give. Controllers (all ``envs.controllers`` classes, only gains changed):

- ``pid``: the tuned PID as shipped (heading: yaw-rate reference limited to 0.09 rad/s = 5.2 deg/s);
- ``pid-fast``: the same cascade with the rate limit lifted to 0.2 rad/s (above the top yaw rate, about
  6.5 deg/s: the turn saturates the thrusters) and k_psi 0.6; depth: w_max 0.2 m/s, k_z 0.6;
- ``braking``: heading only, a time-optimal-shaped reference r_ref = sign(e) min(sqrt(2 a |e|), k_psi |e|)
  with a = 0.02 rad/s^2 (full turn, then the braking curve of a constant deceleration).
Timings are not measured; the figures are deterministic for given seeds (``TEST_SEED_BASE + k``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from autolycus_mj.atomic import check_output_file
from autolycus_mj.envs.controllers import PIDDepth, PIDHeading
from autolycus_mj.training.config import TEST_SEED_BASE

TASKS = {"depth": "Autolycus-Depth-v0", "heading": "Autolycus-Heading-v0"}


class BrakingHeading(PIDHeading):
    """:class:`PIDHeading` with the rate reference r_ref = sign(e) min(sqrt(2 a |e|), k_psi |e|), clipped to
    r_max: at saturation until the braking curve of deceleration ``a`` (rad/s^2) is reached."""

    def __init__(self, *, a: float = 0.02, r_max: float = 0.2, k_psi: float = 0.6, **kw: Any) -> None:
        super().__init__(r_max=r_max, k_psi=k_psi, **kw)
        self.a = float(a)

    def yaw(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        e = self.heading_error(obs)
        r = self.col(obs, "r")
        mag = np.minimum(np.sqrt(2.0 * self.a * np.abs(e)), self.k_psi * np.abs(e))
        r_ref = np.clip(np.sign(e) * mag, -self.r_max, self.r_max)
        return self.nrr_ff * r_ref * np.abs(r_ref) + self.k_r * (r_ref - r) + state[:, 2]


def controllers(task: str) -> list[tuple[str, Any]]:
    if task == "depth":
        return [("pid-fast", PIDDepth(w_max=0.2, k_z=0.6))]
    return [("pid-fast", PIDHeading(r_max=0.2, k_psi=0.6)), ("braking", BrakingHeading())]


def run(task: str, episodes: int) -> dict[str, Any]:
    from autolycus_mj.training.evaluation import compare, comparison_table

    env_id = TASKS[task]
    res = compare(env_id, ["ppo", "pid", *controllers(task)], episodes=episodes, seed_base=TEST_SEED_BASE,
                  env_kwargs={"randomize": True})
    print(comparison_table(res))
    s = {n: r["summary"] for n, r in res["policies"].items()}
    pid_ex = s["pid"]["excess_over_bound"]["mean"]
    out: dict[str, Any] = {"env_id": env_id, "episodes": episodes, "excess": {}, "ratio_to_pid": {}}
    for n, v in s.items():
        ex = v["excess_over_bound"]["mean"]
        out["excess"][n] = ex
        out["ratio_to_pid"][n] = ex / pid_ex
    print(f"[{env_id}] excess over the bound / the PID's: "
          + ", ".join(f"{n} {r:.2f}" for n, r in out["ratio_to_pid"].items())
          + f"; goal (issue #11): ppo <= 0.5 -> {'reached' if out['ratio_to_pid']['ppo'] <= 0.5 else 'NOT reached'}")
    best = min((n for n in s if n not in ("ppo", "pid")), key=lambda n: out["excess"][n])
    print(f"[{env_id}] best classical controller at saturation: {best}, excess {out['excess'][best]:.4g} "
          f"(ratio {out['ratio_to_pid'][best]:.2f})")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=[*TASKS, "both"], default="both")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    a = ap.parse_args()
    if a.json:
        check_output_file(a.json, suffixes=(".json",))  # before the rollouts, not after
    tasks = list(TASKS) if a.task == "both" else [a.task]
    report = {t: run(t, a.episodes) for t in tasks}
    if a.json:
        from autolycus_mj.training.evaluation import write_json

        write_json(report, a.json)  # atomically, NaN as null


if __name__ == "__main__":
    main()
