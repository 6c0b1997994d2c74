"""First-order thrust response: the acting thrust follows the (delayed, mapped) command with time constant tau."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._base import Effect, Param, Slot, column, pm


def lag_factor(tau: np.ndarray, dt: float | None) -> np.ndarray:
    """The per-step factor ``1 - exp(-dt / tau)`` (1 where tau = 0, or without dt): the one copy of it, used by
    the numpy thrust chain and packed for the compiled kernel."""
    if dt is None:
        return np.ones_like(tau)
    return np.where(tau > 0, 1.0 - np.exp(-dt / np.maximum(tau, 1e-12)), 1.0)


def _lag(e: Any, state: Any, target: np.ndarray, dt: float) -> np.ndarray:
    if np.any(e.tau > 0):
        return state.thrust + lag_factor(e.tau, dt)[:, None] * (target - state.thrust)
    return target


def _validate(p: Mapping[str, float]) -> None:
    if p["tau"] < 0:
        raise ValueError(f"thruster_lag.tau = {p['tau']} must be >= 0 s")


def _no_thrust(channels: Sequence[str], thrust: np.ndarray) -> str | None:
    return "the thrusters never ran in these recordings" if not np.any(thrust != 0) else None


EFFECT = Effect(
    name="thruster_lag",
    summary="first-order thrust response with time constant tau",
    params=(Param("tau", "s", 0.0, "time constant of the thrust response", lower=0.0, random=(0.05, 0.5),
                  fit=(0.0, 5.0), scale=0.5, typical=0.8, fd=5e-3),),
    fields={"tau": column("thruster_lag", "tau")},
    validate=_validate,
    active=lambda e: bool((e.tau > 0).any()),
    thrust=("dynamics", _lag),
    slots=(Slot("P_ALPHA", 1, lambda e, dt: lag_factor(e.tau, dt), "thruster_lag: 1 - exp(-dt / tau), 1 at tau = 0"),),
    starts=lambda dq, thrust: [{"thruster_lag.tau": 0.3}, {"thruster_lag.tau": 1.0}],
    not_testable=_no_thrust,
    explain=lambda p, c, s: (f"thrusters respond with a first-order lag of {pm(p['tau'], c.get('tau'), '.2f')} s "
                             f"(motor and propeller spin-up), not instantly"),
    separating={"thruster_deadtime": "sharp thrust steps sampled at 10 Hz or faster with speed measured (a lag "
                "rounds the response, a dead time shifts it)"},
)
