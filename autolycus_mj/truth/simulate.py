"""Integrate the truth equations with scipy's DOP853, piecewise between command switches.

The commanded thrust is piecewise constant. The thrust that acts is the command delayed by the dead time, mapped
by gain and reverse loss, then (with a lag) filtered; so the right-hand side is smooth between the *delayed*
switch times, and every solve_ivp call spans one such interval (no discontinuity inside an adaptive step).
Before t = 0 the command is taken to have been the first one for ever (thrusters in steady state).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .dynamics import Dynamics
from .vehicle import TruthVehicle

Command = tuple[float, float, float, float]
# closed loop: controller(t, true state (16,), rng) -> command (4,), called every ``period`` s
Controller = Callable[[float, np.ndarray], Sequence[float]]


@dataclass
class Schedule:
    """Piecewise-constant thrust command (N; port, stbd, fore, aft) with switch times (s, first 0)."""

    times: list[float]
    commands: list[Command]
    duration: float

    def __post_init__(self) -> None:
        if not self.times or self.times[0] != 0.0:
            raise ValueError(f"schedule must start at t = 0, got times {self.times[:3]}")
        if len(self.times) != len(self.commands):
            raise ValueError(f"{len(self.times)} switch times but {len(self.commands)} commands")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError(f"switch times must increase strictly: {self.times}")
        self.commands = [tuple(float(v) for v in c) for c in self.commands]  # type: ignore[misc]

    def command(self, t: float | np.ndarray) -> np.ndarray:
        """The command in force at ``t`` (a switch takes effect at its own time)."""
        tt = np.asarray(t, dtype=float)
        idx = np.searchsorted(np.asarray(self.times), tt + 1e-12, side="right") - 1
        return np.asarray(self.commands)[np.clip(idx, 0, len(self.times) - 1)]

    def at(self, t: float) -> Command:
        i = bisect.bisect_right(self.times, t + 1e-12) - 1
        return self.commands[max(i, 0)]


@dataclass
class TrueRun:
    """True states at ``t``: ``state`` (K, 12) in ``x y z phi theta psi u v w p q r`` order (psi continuous),
    ``thrust`` (K, 4) the force each thruster actually gives, and the (possibly closed-loop) command schedule."""

    t: np.ndarray
    state: np.ndarray
    thrust: np.ndarray
    schedule: Schedule
    nfev: int


class SurfaceBreach(RuntimeError):
    """The vehicle left the water (z < 0): the truth equations have no free surface."""


def simulate(
    vehicle: TruthVehicle,
    schedule: Schedule,
    t_eval: np.ndarray,
    *,
    eta0: Sequence[float],
    nu0: Sequence[float] = (0.0,) * 6,
    effects: Mapping[str, Mapping[str, float]] | None = None,
    ballast: float = 0.0,
    controller: Controller | None = None,
    period: float = 0.1,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    name: str = "run",
) -> TrueRun:
    """True states at the sorted times ``t_eval`` (within [0, schedule.duration]).

    With ``controller``, the schedule's commands are replaced every ``period`` s (zero-order hold) by
    ``controller(t, state)``; the schedule actually flown is returned.
    """
    dyn = Dynamics(vehicle, effects, ballast)
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.size and (np.any(np.diff(t_eval) < 0) or t_eval[0] < 0 or t_eval[-1] > schedule.duration + 1e-9):
        raise ValueError(f"{name}: t_eval must be sorted inside [0, {schedule.duration}]")
    sched = Schedule(list(schedule.times), list(schedule.commands), schedule.duration) if controller is None \
        else Schedule([0.0], [schedule.commands[0]], schedule.duration)
    s0 = np.zeros(16)
    s0[:6] = eta0
    s0[6:12] = nu0
    s0[12:] = dyn.static_map(sched.commands[0])
    delay = dyn.delay
    out = np.full((len(t_eval), 16), np.nan)
    nfev = 0
    state = s0

    def integrate(a: float, b: float, state: np.ndarray) -> np.ndarray:
        nonlocal nfev
        cuts = sorted({a, b, *(ts + delay for ts in sched.times[1:] if a < ts + delay < b)})
        for lo, hi in zip(cuts, cuts[1:], strict=False):
            if hi - lo < 1e-12:
                continue
            target = dyn.static_map(sched.at(0.5 * (lo + hi) - delay))
            sol = solve_ivp(dyn.rhs, (lo, hi), state, method="DOP853", rtol=rtol, atol=atol, args=(target,),
                            dense_output=True)
            if not sol.success:
                raise RuntimeError(f"{name}: solve_ivp failed on [{lo}, {hi}] s: {sol.message}")
            nfev += sol.nfev
            i0 = int(np.searchsorted(t_eval, lo, side="left"))
            i1 = int(np.searchsorted(t_eval, hi, side="right"))
            if i1 > i0:
                out[i0:i1] = sol.sol(t_eval[i0:i1]).T
            state = sol.y[:, -1]
            if not np.all(np.isfinite(state)) or np.max(np.abs(state[6:9])) > 5.0:
                raise RuntimeError(f"{name}: the truth simulation diverged at t = {hi:.2f} s: state {state[:12]}")
        return state

    if controller is None:
        state = integrate(0.0, schedule.duration, state)
    else:
        n = int(math.floor(schedule.duration / period + 1e-9))
        ticks = [k * period for k in range(n + 1)]
        if ticks[-1] < schedule.duration - 1e-9:
            ticks.append(schedule.duration)
        for k, (a, b) in enumerate(zip(ticks, ticks[1:], strict=False)):
            cmd = tuple(float(v) for v in controller(a, state))
            if k == 0:
                sched.commands[0] = cmd  # type: ignore[assignment]
            elif cmd != sched.commands[-1]:
                sched.times.append(a)
                sched.commands.append(cmd)  # type: ignore[arg-type]
            state = integrate(a, b, state)
    if np.isnan(out).any():
        raise RuntimeError(f"{name}: some sample times were not reached")
    zmin = float(out[:, 2].min()) if len(out) else 0.0
    if zmin < 0.0:
        i = int(np.argmin(out[:, 2]))
        raise SurfaceBreach(f"{name}: the vehicle breaches the surface (z = {zmin:.3f} m at t = {t_eval[i]:.1f} s); "
                            "start deeper or shorten the ascent")
    if dyn.tau > 0.0:
        thrust = out[:, 12:16]
    else:
        thrust = np.array([dyn.static_map(sched.at(t - delay)) for t in t_eval]).reshape(-1, 4)
    return TrueRun(t_eval, out[:, :12], thrust, sched, nfev)
