"""A constant buoyancy error ``dB`` (newtons, + = lighter than the ballast figure says)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ._base import Effect, Param, Slot, column, pm


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    db = p["dB"]
    grams = abs(db) / 9.81 * 1000
    word = "more buoyant (lighter)" if db > 0 else "less buoyant (heavier)"
    return (f"the vehicle is {pm(abs(db), c.get('dB'), '.3f')} N ({grams:.0f} g) {word} than the ballast figure "
            f"says: a trim/ballast error or trapped air")


EFFECT = Effect(
    name="buoyancy_offset",
    summary="constant buoyancy error (+ = lighter)",
    params=(Param("dB", "N", 0.0, "buoyancy beyond the ballast figure (+ = lighter)", random=(-0.3, 0.3),
                  fit=(-5.0, 5.0), scale=0.1, typical=0.2, fd=1e-3),),
    fields={"dB": column("buoyancy_offset", "dB")},
    active=lambda e: bool((e.dB != 0.0).any()),
    buoyancy=lambda e, depth: e.dB,
    c_buoyancy="b = b + P[P_DB];",
    slots=(Slot("P_DB", 1, lambda e, dt: e.dB, "buoyancy_offset.dB"),),
    starts=lambda dq, thrust: [{"buoyancy_offset.dB": 0.0}],
    explain=_explain,
)
