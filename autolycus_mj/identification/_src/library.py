"""The library of candidate effects the diagnosis tests: which parameters to fit, where to start, how to
say in words what a fitted effect means, and which maneuver separates two effects that fit equally well.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ...effects import EFFECT_PARAMETERS

CANDIDATES: tuple[str, ...] = tuple(EFFECT_PARAMETERS)

# parameters that only locate an effect (no neutral value of their own)
LOCATORS = frozenset({"buoyancy_depth.z0"})

THRUSTERS = ("port", "stbd", "fore", "aft")


@dataclass(frozen=True)
class Start:
    """One starting point of a candidate's fit (the candidate's parameters; others start at the current fit)."""

    values: Mapping[str, float]


def starts(name: str, depth_quantiles: Sequence[float] | None, thrust: np.ndarray) -> list[Start]:
    """Starting points for a candidate (several for parameters with local minima or flat neutral points)."""
    p = EFFECT_PARAMETERS[name]
    if name == "buoyancy_depth":
        if not depth_quantiles:
            return []
        zs = sorted({round(float(z), 2) for z in depth_quantiles})
        # recordings that (nearly) never change depth: one locator above them, and both signs (a start with the
        # wrong sign walks its z0 past the recorded depths, where the effect vanishes and the gradient is zero)
        signs = (0.1, -0.1) if len(zs) == 1 else (0.1,)
        return [Start({"buoyancy_depth.dB_dz": k, "buoyancy_depth.z0": z}) for z in zs for k in signs]
    if name == "thruster_lag":
        return [Start({"thruster_lag.tau": 0.3}), Start({"thruster_lag.tau": 1.0})]
    if name == "thruster_deadtime":
        return [Start({"thruster_deadtime.delay": 0.15}), Start({"thruster_deadtime.delay": 0.5})]
    if name == "reverse_thrust_loss":
        if not np.any(thrust < 0):
            return []
        return [Start({"reverse_thrust_loss.eta": 0.9})]
    if name == "thrust_gain":
        used = [k for k, t in zip(p, THRUSTERS, strict=True) if np.any(np.abs(thrust[:, THRUSTERS.index(t)]) > 0)]
        return [Start({f"thrust_gain.{k}": 1.0 for k in used})] if used else []
    if name == "cg_offset":
        return [Start({f"cg_offset.{k}": 0.0 for k in p})]
    if name == "current":
        # the heading-dependent signature has a local minimum at the opposite direction: start from four
        return [Start({"current.vx": 0.05 * math.cos(a), "current.vy": 0.05 * math.sin(a)})
                for a in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)]
    neutral = {"buoyancy_offset": 0.0, "current": 0.0, "linear_damping": 0.0}[name]
    return [Start({f"{name}.{k}": neutral for k in p})]


def not_testable_reason(name: str, channels: Sequence[str], thrust: np.ndarray) -> str | None:
    if name in ("buoyancy_depth",) and "z" not in channels and "theta" not in channels:
        return "depth is not measured"
    if name == "reverse_thrust_loss" and not np.any(thrust < 0):
        return "no thruster ever ran astern (negative thrust) in these recordings"
    if name in ("thruster_lag", "thruster_deadtime", "thrust_gain") and not np.any(thrust != 0):
        return "the thrusters never ran in these recordings"
    return None


# ---------------------------------------------------------------------- words
def _pm(v: float, ci: float | None, fmt: str, scale: float = 1.0) -> str:
    s = format(v * scale, fmt)
    if ci is not None and math.isfinite(ci):
        s += " ± " + format(ci * scale, fmt)
    return s


def explain(name: str, p: Mapping[str, float], ci: Mapping[str, float | None], significant: Sequence[str]) -> str:
    """A sentence a naval architect would use for a fitted effect."""
    c = {k: ci.get(k) for k in p}
    if name == "buoyancy_depth":
        k, z0 = p["dB_dz"], p["z0"]
        if k >= 0:
            return (f"the hull loses about {_pm(k, c['dB_dz'], '.3f')} N of buoyancy per metre below "
                    f"{z0:.1f} m: hull compression (the hull is more compressible than the water it displaces)")
        return (f"the vehicle gains about {_pm(-k, c['dB_dz'], '.3f')} N of buoyancy per metre below {z0:.1f} m "
                f"(the hull is stiffer than the water is compressible, or a density layer)")
    if name == "buoyancy_offset":
        db = p["dB"]
        grams = abs(db) / 9.81 * 1000
        word = "more buoyant (lighter)" if db > 0 else "less buoyant (heavier)"
        return (f"the vehicle is {_pm(abs(db), c['dB'], '.3f')} N ({grams:.0f} g) {word} than the ballast figure "
                f"says: a trim/ballast error or trapped air")
    if name == "thruster_lag":
        return (f"thrusters respond with a first-order lag of {_pm(p['tau'], c['tau'], '.2f')} s "
                f"(motor and propeller spin-up), not instantly")
    if name == "thruster_deadtime":
        return (f"thrust starts {_pm(p['delay'], c['delay'], '.2f')} s after the command: a dead time in the "
                f"command chain (controller, telemetry or motor-driver latency)")
    if name == "reverse_thrust_loss":
        return (f"astern thrust is only {_pm(p['eta'], c['eta'], '.0f', 100)} % of the command: the propellers "
                f"are less efficient running backwards")
    if name == "thrust_gain":
        parts = []
        for k in EFFECT_PARAMETERS["thrust_gain"]:
            if k in significant:
                parts.append(f"the {k.split('_')[1]} thruster delivers {_pm(p[k], c[k], '.0f', 100)} % of its "
                             f"commanded thrust")
        return "; ".join(parts) + " (thruster calibration or fouling)" if parts else "thrust gains differ from 1"
    if name == "current":
        vx, vy = p["vx"], p["vy"]
        sp = math.hypot(vx, vy)
        toward = math.degrees(math.atan2(vy, vx)) % 360
        return (f"the water moves at {sp:.3f} m/s towards {toward:.0f} deg (north {_pm(vx, c['vx'], '+.3f')}, "
                f"east {_pm(vy, c['vy'], '+.3f')} m/s): a current or tank circulation")
    if name == "linear_damping":
        unit = {"Xu": "kg/s in surge", "Yv": "kg/s in sway", "Zw": "kg/s in heave", "Kp": "kg m^2/s in roll",
                "Mq": "kg m^2/s in pitch", "Nr": "kg m^2/s in yaw"}
        parts = [f"{k} = {_pm(p[k], c[k], '.2f')} {unit[k]}" for k in EFFECT_PARAMETERS["linear_damping"]
                 if k in significant]
        return ("there is linear (laminar/skin-friction) damping the quadratic-drag model lacks: " + ", ".join(parts))
    if name == "cg_offset":
        words = {"dx": ("forward", "aft"), "dy": ("to starboard", "to port"), "dz": ("lower", "higher")}
        parts = []
        for k in EFFECT_PARAMETERS["cg_offset"]:
            if k in significant:
                v = p[k]
                parts.append(f"{_pm(abs(v), c[k], '.1f', 1000)} mm {words[k][0] if v > 0 else words[k][1]}")
        extra = ""
        if "dz" in significant:
            extra = " (this changes BG, the pitch and roll restoring lever)"
        return "the centre of gravity sits " + ", ".join(parts) + " than the model's" + extra + \
            ": ballast placement or a flooded/dry compartment"
    return name


# maneuvers (synth library names) that separate pairs of effects, in words; the diagnosis also ranks every
# maneuver of the library by simulation (see diagnose._separating_maneuver)
SEPARATING_WORDS: dict[frozenset[str], str] = {
    frozenset({"buoyancy_depth", "buoyancy_offset"}): "a descent through several metres (buoyancy that changes "
    "with depth shows as a descent rate that changes with depth)",
    frozenset({"thruster_lag", "thruster_deadtime"}): "sharp thrust steps sampled at 10 Hz or faster with speed "
    "measured (a lag rounds the response, a dead time shifts it)",
    frozenset({"thrust_gain", "reverse_thrust_loss"}): "the same thruster run ahead and astern",
    frozenset({"thrust_gain", "linear_damping"}): "steady runs at several speeds and coast-downs",
    frozenset({"current", "thrust_gain"}): "runs on opposite headings (a current adds to the speed on one and "
    "subtracts on the other)",
}


def separating_words(a: str, b: str) -> str | None:
    return SEPARATING_WORDS.get(frozenset({a, b}))
