"""Astern thrust is ``eta`` times the (gained) command: propellers are less efficient running backwards."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._base import Effect, Param, Slot, column, pm


def _reverse(e: Any, state: Any, t: np.ndarray, dt: float) -> np.ndarray:
    return np.where(t < 0.0, t * e.eta[:, None], t)


def _validate(p: Mapping[str, float]) -> None:
    if not 0 <= p["eta"] <= 1.5:
        raise ValueError(f"reverse_thrust_loss.eta = {p['eta']} must be in [0, 1.5]")


def _starts(dq: Sequence[float] | None, thrust: np.ndarray) -> list[dict[str, float]]:
    return [{"reverse_thrust_loss.eta": 0.9}] if np.any(thrust < 0) else []


def _not_testable(channels: Sequence[str], thrust: np.ndarray) -> str | None:
    return "no thruster ever ran astern (negative thrust) in these recordings" if not np.any(thrust < 0) else None


EFFECT = Effect(
    name="reverse_thrust_loss",
    summary="reverse thrust = eta x commanded",
    params=(Param("eta", "-", 1.0, "astern thrust as a fraction of the command", lower=0.0, upper=1.5,
                  random=(0.5, 1.0), fit=(0.0, 1.5), scale=0.2, typical=0.3, fd=1e-3),),
    fields={"eta": column("reverse_thrust_loss", "eta")},
    validate=_validate,
    active=lambda e: bool((e.eta != 1.0).any()),
    thrust=("map", _reverse),
    c_thrust_map="if (t < 0.0) t = t * P[P_ETA];",
    slots=(Slot("P_ETA", 1, lambda e, dt: e.eta, "reverse_thrust_loss.eta"),),
    starts=_starts,
    not_testable=_not_testable,
    explain=lambda p, c, s: (f"astern thrust is only {pm(p['eta'], c.get('eta'), '.0f', 100)} % of the command: "
                             f"the propellers are less efficient running backwards"),
)
