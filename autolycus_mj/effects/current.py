"""A uniform, steady, irrotational water current (earth frame, SNAME: vx north, vy east)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ._base import Effect, Param, Slot, pm, stack


def _water(e: object, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    return e.current, None  # type: ignore[attr-defined]  # uniform: no depth gradient


def _starts(dq: Sequence[float] | None, thrust: np.ndarray) -> list[dict[str, float]]:
    # the heading-dependent signature has a local minimum at the opposite direction: start from four
    return [{"current.vx": 0.05 * math.cos(a), "current.vy": 0.05 * math.sin(a)}
            for a in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)]


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    vx, vy = p["vx"], p["vy"]
    sp = math.hypot(vx, vy)
    toward = math.degrees(math.atan2(vy, vx)) % 360
    return (f"the water moves at {sp:.3f} m/s towards {toward:.0f} deg (north {pm(vx, c.get('vx'), '+.3f')}, "
            f"east {pm(vy, c.get('vy'), '+.3f')} m/s): a current or tank circulation")


def _param(k: str, axis: str) -> Param:
    return Param(k, "m/s", 0.0, f"water velocity towards {axis} (earth frame)", random=(-0.2, 0.2),
                 fit=(-0.5, 0.5), scale=0.05, typical=0.07, fd=1e-4)


EFFECT = Effect(
    name="current",
    summary="uniform irrotational water current (earth frame)",
    params=(_param("vx", "north"), _param("vy", "east")),
    fields={"current": stack(("vx", "vy"), pad=1)},  # (n, 3): vz = 0
    active=lambda e: bool((e.current != 0.0).any()),
    water=_water,
    slots=(Slot("P_CUR", 3, lambda e, dt: e.current, "current: earth-frame water velocity (SNAME)"),),
    c_water="for (int i = 0; i < 3; i++) cur[i] += P[P_CUR + i];",
    starts=_starts,
    explain=_explain,
    separating={"thrust_gain": "runs on opposite headings (a current adds to the speed on one and subtracts on "
                "the other)"},
)
