"""Hull compressibility: buoyancy falls by ``dB_dz`` newtons per metre below depth ``z0``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ._base import Effect, Param, Slot, column, pm


def _starts(depth_quantiles: Sequence[float] | None, thrust: np.ndarray) -> list[dict[str, float]]:
    if not depth_quantiles:
        return []
    zs = sorted({round(float(z), 2) for z in depth_quantiles})
    # recordings that (nearly) never change depth: one locator above them, and both signs (a start with the
    # wrong sign walks its z0 past the recorded depths, where the effect vanishes and the gradient is zero)
    signs = (0.1, -0.1) if len(zs) == 1 else (0.1,)
    return [{"buoyancy_depth.dB_dz": k, "buoyancy_depth.z0": z} for z in zs for k in signs]


def _not_testable(channels: Sequence[str], thrust: np.ndarray) -> str | None:
    return "depth is not measured" if "z" not in channels and "theta" not in channels else None


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    k, z0 = p["dB_dz"], p["z0"]
    if k >= 0:
        return (f"the hull loses about {pm(k, c.get('dB_dz'), '.3f')} N of buoyancy per metre below "
                f"{z0:.1f} m: hull compression (the hull is more compressible than the water it displaces)")
    return (f"the vehicle gains about {pm(-k, c.get('dB_dz'), '.3f')} N of buoyancy per metre below {z0:.1f} m "
            f"(the hull is stiffer than the water is compressible, or a density layer)")


EFFECT = Effect(
    name="buoyancy_depth",
    summary="hull compressibility: buoyancy falls by dB_dz per metre below depth z0",
    params=(
        Param("dB_dz", "N/m", 0.0, "buoyancy lost per metre of depth below z0 (+ = the hull compresses)",
              random=(0.0, 0.5), fit=(-2.0, 2.0), scale=0.1, typical=0.2, fd=1e-3),
        Param("z0", "m", 0.0, "depth below which the buoyancy changes", random=(0.0, 2.0),
              fit=(0.0, 50.0), scale=1.0, typical=1.0, fd=1e-2, locator=True),
    ),
    fields={"dB_dz": column("buoyancy_depth", "dB_dz"), "z0": column("buoyancy_depth", "z0")},
    active=lambda e: bool((e.dB_dz != 0.0).any()),
    buoyancy=lambda e, depth: -(e.dB_dz * np.maximum(depth - e.z0, 0.0)),
    # np.maximum(dz, 0) propagates NaN: so does this
    c_buoyancy="{ double dz = depth - P[P_Z0]; if (!(dz > 0.0)) dz = dz != dz ? dz : 0.0; b = b - P[P_DBDZ] * dz; }",
    slots=(Slot("P_DBDZ", 1, lambda e, dt: e.dB_dz, "buoyancy_depth.dB_dz"),
           Slot("P_Z0", 1, lambda e, dt: e.z0, "buoyancy_depth.z0")),
    starts=_starts,
    not_testable=_not_testable,
    explain=_explain,
    separating={"buoyancy_offset": "a descent through several metres (buoyancy that changes with depth shows as "
                "a descent rate that changes with depth)"},
)
