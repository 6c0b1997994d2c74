"""Command schedules of the truth campaigns, randomised per seed (amplitudes, switch times, start state).

Every maneuver starts near 2 m depth (``z0 ~ U(1.7, 2.3)`` m; descents 1-1.5 m, the turn 2.3-2.8 m), with a
random heading and small random initial speeds and attitude (the logger starts while the vehicle still drifts).
Switch times are on a 0.1 s grid, commands on a 1 mN grid. Thrust is clipped to the vehicle's 1.75 N.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .simulate import Schedule

TMAX = 1.75


@dataclass
class Plan:
    """A maneuver: schedule, start state, ballast, and optionally a depth hold (closed loop)."""

    name: str
    note: str
    schedule: Schedule
    eta0: list[float]
    nu0: list[float]
    ballast: float = 0.0
    depth_hold: float | None = None  # hold this depth with the vertical thrusters (PD on measured depth)
    info: dict[str, float] = field(default_factory=dict)


def _start(rng: np.random.Generator, depth: tuple[float, float] = (1.7, 2.3)) -> tuple[list[float], list[float]]:
    eta0 = [0.0, 0.0, float(rng.uniform(*depth)), float(rng.normal(0, math.radians(0.5))),
            float(rng.normal(0, math.radians(0.5))), float(rng.uniform(-math.pi, math.pi))]
    nu0 = [float(rng.uniform(0.0, 0.03)), float(rng.normal(0, 0.005)), float(rng.normal(0, 0.005)),
           float(rng.normal(0, math.radians(0.2))), float(rng.normal(0, math.radians(0.2))),
           float(rng.normal(0, math.radians(0.3)))]
    return eta0, nu0


def _steps(rng: np.random.Generator, steps: list[tuple[float, tuple[float, float, float, float]]], duration: float,
           amp: tuple[float, float] = (0.8, 1.0), shift: float = 1.0) -> Schedule:
    times: list[float] = []
    cmds: list[tuple[float, float, float, float]] = []
    a = float(rng.uniform(*amp))
    for i, (t, c) in enumerate(steps):
        tt = 0.0 if i == 0 else round(max(t + float(rng.uniform(-shift, shift)), times[-1] + 1.0), 1)
        times.append(tt)
        # commands at the logger's 1 mN resolution, so that the logged command is exactly the one flown
        cmds.append(tuple(round(float(np.clip(v * a * rng.uniform(0.95, 1.05), -TMAX, TMAX)), 3) if v else 0.0
                          for v in c))  # type: ignore[arg-type]
    return Schedule(times, cmds, duration)


def surge(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng)
    s = _steps(rng, [(0, (0, 0, 0, 0)), (3, (1.6, 1.6, 0, 0)), (25, (0, 0, 0, 0)), (35, (0.8, 0.8, 0, 0)),
                     (50, (-1.4, -1.4, 0, 0)), (60, (0, 0, 0, 0))], 70.0)
    return Plan("surge", "speed steps: ahead, stop, half ahead, astern, stop", s, eta0, nu0)


def descent(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng, (1.0, 1.5))
    b = float(rng.uniform(0.2, 0.55))
    s = Schedule([0.0], [(0.0, 0.0, 0.0, 0.0)], 65.0)
    return Plan("descent", f"unpowered descent with added weight ({b / 9.81 * 1000:.1f} g)", s, eta0, nu0, ballast=b)


def turn(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng, (2.3, 2.8))  # 80 s without vertical thrust: room for a light vehicle to rise
    s = _steps(rng, [(0, (0, 0, 0, 0)), (2, (0, 1.6, 0, 0)), (22, (1.6, 0, 0, 0)), (42, (-1.5, 1.6, 0, 0)),
                     (57, (1.6, -1.5, 0, 0)), (72, (0, 0, 0, 0))], 80.0)
    return Plan("turn", "wide turns (one thruster) both ways, narrow turns (one thruster astern) both ways", s,
                eta0, nu0)


def zigzag(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng)
    period = float(rng.uniform(6.0, 10.0))
    steps: list[tuple[float, tuple[float, float, float, float]]] = [(0, (0, 0, 0, 0))]
    for k in range(7):
        d = 0.5 if k % 2 == 0 else -0.5
        steps.append((2 + period * k, (1.1 + d, 1.1 - d, 0, 0)))
    steps.append((2 + 7 * period, (0, 0, 0, 0)))
    s = _steps(rng, steps, round(2 + 7 * period + 8, 1), shift=0.3)
    return Plan("zigzag", "alternating differential thrust at cruising speed", s, eta0, nu0)


def depth_steps(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng)
    s = _steps(rng, [(0, (0, 0, 0, 0)), (3, (0, 0, 1.0, 1.0)), (15, (0, 0, 0, 0)), (25, (0, 0, -1.0, -1.0)),
                     (33, (0, 0, 0, 0)), (42, (0, 0, 0.8, 0)), (52, (0, 0, 0, 0)), (58, (0, 0, 0, 0.8)),
                     (68, (0, 0, 0, 0))], 80.0)
    return Plan("depth_steps", "vertical thrust down, up, then fore only and aft only (pitch moments)", s, eta0, nu0)


def dive_steps(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng, (1.0, 1.5))
    s = _steps(rng, [(0, (0, 0, 0, 0)), (2, (0, 0, 1.2, 1.2)), (22, (0, 0, 0, 0)), (32, (0, 0, 1.2, 1.2)),
                     (52, (0, 0, 0, 0)), (62, (0, 0, -1.2, -1.2)), (76, (0, 0, 0, 0))], 90.0)
    return Plan("dive_steps", "powered descent through several metres in steps, then back up", s, eta0, nu0)


def powered_descent(rng: np.random.Generator) -> Plan:
    """Thesis chapter 5: both vertical thrusters full down (fitted 0.75 N fore, 0.60 N aft)."""
    eta0, nu0 = _start(rng, (1.0, 1.5))
    s = _steps(rng, [(0, (0, 0, 0, 0)), (2, (0, 0, 0.75, 0.60)), (50, (0, 0, 0, 0))], 60.0, amp=(0.95, 1.05))
    return Plan("powered_descent", "full vertical thrust down, then stop", s, eta0, nu0)


def hover(rng: np.random.Generator) -> Plan:
    eta0, nu0 = _start(rng)
    s = Schedule([0.0], [(0.0, 0.0, 0.0, 0.0)], 45.0)
    z = round(eta0[2] + float(rng.uniform(-0.3, 0.3)), 2)
    return Plan("hover", f"closed-loop depth hold at {z:.2f} m with the vertical thrusters", s, eta0, nu0,
                depth_hold=z)


MANEUVERS: dict[str, Callable[[np.random.Generator], Plan]] = {
    "surge": surge, "descent": descent, "turn": turn, "zigzag": zigzag, "depth_steps": depth_steps,
    "dive_steps": dive_steps, "powered_descent": powered_descent, "hover": hover,
}
DEFAULT_MANEUVERS: tuple[str, ...] = ("surge", "descent", "turn", "depth_steps")


def depth_controller(z_ref: float, rng: np.random.Generator, sigma_z: float = 0.02) -> Callable[..., list[float]]:
    """PD depth hold on the measured depth (noise ``sigma_z``) and heave rate: both vertical thrusters."""

    def ctrl(t: float, s: np.ndarray) -> list[float]:
        z_meas = float(s[2]) + float(rng.normal(0.0, sigma_z))
        zdot = float(s[8])
        tv = float(np.clip(1.5 * (z_ref - z_meas) - 6.0 * zdot, -1.2, 1.2))
        return [0.0, 0.0, round(tv, 4), round(tv, 4)]

    return ctrl
