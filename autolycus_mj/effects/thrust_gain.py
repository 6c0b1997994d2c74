"""Per-thruster thrust gain: thrust = gain x command (calibration, fouling)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._base import Effect, Param, Slot, pm, stack
from .thruster_lag import _no_thrust

KEYS = ("gain_port", "gain_stbd", "gain_fore", "gain_aft")
THRUSTERS = ("port", "stbd", "fore", "aft")


def _gain(e: Any, state: Any, command: np.ndarray, dt: float) -> np.ndarray:
    return command * e.gain


def _starts(dq: Sequence[float] | None, thrust: np.ndarray) -> list[dict[str, float]]:
    used = [k for k, j in zip(KEYS, range(len(THRUSTERS)), strict=True) if np.any(np.abs(thrust[:, j]) > 0)]
    return [{f"thrust_gain.{k}": 1.0 for k in used}] if used else []


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    parts = [f"the {k.split('_')[1]} thruster delivers {pm(p[k], c.get(k), '.0f', 100)} % of its commanded thrust"
             for k in KEYS if k in significant]
    return "; ".join(parts) + " (thruster calibration or fouling)" if parts else "thrust gains differ from 1"


def _param(k: str) -> Param:
    return Param(k, "-", 1.0, f"{k.split('_')[1]} thrust as a fraction of its command", random=(0.8, 1.2),
                 fit=(0.2, 2.0), scale=0.2, typical=0.2, fd=1e-3)


EFFECT = Effect(
    name="thrust_gain",
    summary="thrust = gain x command, per thruster",
    params=tuple(_param(k) for k in KEYS),
    fields={"gain": stack(KEYS)},
    active=lambda e: bool((e.gain != 1.0).any()),
    thrust=("map", _gain),
    c_thrust_map="t = t * P[P_GAIN + j];",
    slots=(Slot("P_GAIN", 4, lambda e, dt: e.gain, "thrust_gain: port stbd fore aft"),),
    starts=_starts,
    not_testable=_no_thrust,
    explain=_explain,
    separating={"reverse_thrust_loss": "the same thruster run ahead and astern",
                "linear_damping": "steady runs at several speeds and coast-downs"},
)
