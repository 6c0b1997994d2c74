"""Linear (laminar/skin-friction) damping added to the vehicle file's Xu Yv Zw Kp Mq Nr (SNAME: <= 0)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ._base import Effect, Param, pm, stack

KEYS = ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")
_UNIT = {"Xu": "kg/s", "Yv": "kg/s", "Zw": "kg/s", "Kp": "kg m^2/s", "Mq": "kg m^2/s", "Nr": "kg m^2/s"}
_AXIS = {"Xu": "surge", "Yv": "sway", "Zw": "heave", "Kp": "roll", "Mq": "pitch", "Nr": "yaw"}
# fit bounds, scale, typical
_FIT = {"Xu": (-100.0, 5.0), "Yv": (-200.0, 10.0), "Zw": (-200.0, 10.0), "Kp": (-5.0, 0.1), "Mq": (-50.0, 1.0),
        "Nr": (-50.0, 1.0)}
_FD = {"Xu": 1e-2, "Yv": 1e-2, "Zw": 1e-2, "Kp": 1e-4, "Mq": 1e-3, "Nr": 1e-3}


def _validate(p: Mapping[str, float]) -> None:
    if any(p[k] > 0 for k in p):
        raise ValueError(f"linear_damping coefficients must be <= 0 (SNAME), got {dict(p)}")


def _explain(p: Mapping[str, float], c: Mapping[str, float | None], significant: Sequence[str]) -> str:
    parts = [f"{k} = {pm(p[k], c.get(k), '.2f')} {_UNIT[k]} in {_AXIS[k]}" for k in KEYS if k in significant]
    return "there is linear (laminar/skin-friction) damping the quadratic-drag model lacks: " + ", ".join(parts)


def _param(k: str) -> Param:
    lo, s = _FIT[k]
    return Param(k, _UNIT[k], 0.0, f"linear damping in {_AXIS[k]} (SNAME, <= 0)", upper=0.0, random=(-2.0, 0.0),
                 fit=(lo, 0.0), scale=s, typical=s, fd=_FD[k])


EFFECT = Effect(
    name="linear_damping",
    summary="laminar/linear skin-friction damping Xu Yv Zw Kp Mq Nr",
    params=tuple(_param(k) for k in KEYS),
    fields={"linear": stack(KEYS)},
    validate=_validate,
    active=lambda e: bool((e.linear != 0.0).any()),
    linear_damping=lambda e: e.linear,  # the kernel gets it inside P_LIN (vehicle file + effect)
    starts=lambda dq, thrust: [{f"linear_damping.{k}": 0.0 for k in KEYS}],
    explain=_explain,
)
