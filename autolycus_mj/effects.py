"""Physical effects beyond the thesis model: buoyancy change, thruster dynamics, current, extra damping, CG.

The thesis's model is the default (every effect off). Each effect is a named, documented, SI-parameterised
piece of physics that the simulator, the Gymnasium tasks and the system-identification tool share:

=====================  ===========================================  =====================================
name                   parameters (SI)                              physics
=====================  ===========================================  =====================================
buoyancy_depth         dB_dz (N/m), z0 (m)                          hull compressibility: buoyancy falls by
                                                                    dB_dz per metre below depth z0
buoyancy_offset        dB (N)                                       constant buoyancy error (+ = lighter)
thruster_lag           tau (s)                                      first-order thrust response
thruster_deadtime      delay (s)                                    pure delay of the thrust command
reverse_thrust_loss    eta (-)                                      reverse thrust = eta x commanded
thrust_gain            gain_port, gain_stbd, gain_fore, gain_aft    thrust = gain x command
current                vx, vy (m/s, earth frame)                    uniform irrotational water current
linear_damping         Xu, Yv, Zw (kg/s), Kp, Mq, Nr (kg m^2/s)     laminar/linear skin-friction damping
cg_offset              dx, dy, dz (m)                               centre of gravity displaced from the
                                                                    model's (restoring moment only)
terms                  DOF_FEATURE keys, e.g. Z_u*w                 free-form generalized forces
                                                                    c x feature(state, thrust), see
                                                                    :mod:`autolycus_mj.force_terms`
=====================  ===========================================  =====================================

The thrust chain is: command -> dead time -> static map (gain, reverse loss) -> first-order lag -> force.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import force_terms

__all__ = ["EFFECT_PARAMETERS", "Effects", "EffectArrays", "ThrusterState", "thruster_step"]

# name -> ordered parameter names (the vocabulary shared with diagnosis.json)
EFFECT_PARAMETERS: dict[str, tuple[str, ...]] = {
    "buoyancy_depth": ("dB_dz", "z0"),
    "buoyancy_offset": ("dB",),
    "thruster_lag": ("tau",),
    "thruster_deadtime": ("delay",),
    "reverse_thrust_loss": ("eta",),
    "thrust_gain": ("gain_port", "gain_stbd", "gain_fore", "gain_aft"),
    "current": ("vx", "vy"),
    "linear_damping": ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr"),
    "cg_offset": ("dx", "dy", "dz"),
}

TERMS = "terms"  # the entry of Effects holding free-form force terms (autolycus_mj.force_terms)

_NEUTRAL: dict[str, dict[str, float]] = {
    "buoyancy_depth": {"dB_dz": 0.0, "z0": 0.0},
    "buoyancy_offset": {"dB": 0.0},
    "thruster_lag": {"tau": 0.0},
    "thruster_deadtime": {"delay": 0.0},
    "reverse_thrust_loss": {"eta": 1.0},
    "thrust_gain": {"gain_port": 1.0, "gain_stbd": 1.0, "gain_fore": 1.0, "gain_aft": 1.0},
    "current": {"vx": 0.0, "vy": 0.0},
    "linear_damping": {k: 0.0 for k in ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr")},
    "cg_offset": {"dx": 0.0, "dy": 0.0, "dz": 0.0},
}


@dataclass(frozen=True)
class Effects:
    """A set of effects, as ``{effect name: {parameter: value}}``. Missing effects are off.

    >>> Effects.from_dict({"buoyancy_depth": {"dB_dz": 0.2, "z0": 1.5}}).params("buoyancy_depth")["dB_dz"]
    0.2
    """

    values: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, params in self.values.items():
            if name == TERMS:  # free-form force terms (not a library effect: not in EFFECT_PARAMETERS)
                force_terms.validate(params)
                continue
            if name not in EFFECT_PARAMETERS:
                raise KeyError(f"unknown effect {name!r}; known effects: {sorted(EFFECT_PARAMETERS)}")
            unknown = set(params) - set(EFFECT_PARAMETERS[name])
            if unknown:
                raise KeyError(
                    f"effect {name!r} has unknown parameter(s) {sorted(unknown)}; "
                    f"expected {list(EFFECT_PARAMETERS[name])}"
                )
            for k, v in params.items():
                if not np.isfinite(float(v)):
                    raise ValueError(f"effect {name}.{k} = {v!r} is not finite")
            p = {**_NEUTRAL[name], **params}
            if name == "thruster_lag" and p["tau"] < 0:
                raise ValueError(f"thruster_lag.tau = {p['tau']} must be >= 0 s")
            if name == "thruster_deadtime" and p["delay"] < 0:
                raise ValueError(f"thruster_deadtime.delay = {p['delay']} must be >= 0 s")
            if name == "reverse_thrust_loss" and not 0 <= p["eta"] <= 1.5:
                raise ValueError(f"reverse_thrust_loss.eta = {p['eta']} must be in [0, 1.5]")
            if name == "linear_damping" and any(p[k] > 0 for k in p):
                raise ValueError(f"linear_damping coefficients must be <= 0 (SNAME), got {dict(p)}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Mapping[str, float]] | None) -> Effects:
        if d is None:
            return cls({})
        return cls({k: {kk: float(vv) for kk, vv in v.items()} for k, v in d.items()})

    def params(self, name: str) -> dict[str, float]:
        """Parameters of one effect, neutral values where it is off (``"terms"``: the terms given)."""
        if name == TERMS:
            return dict(self.values.get(TERMS, {}))
        if name not in EFFECT_PARAMETERS:
            raise KeyError(f"unknown effect {name!r}; known effects: {sorted(EFFECT_PARAMETERS)}")
        return {**_NEUTRAL[name], **dict(self.values.get(name, {}))}

    def with_effect(self, name: str, **params: float) -> Effects:
        new = {k: dict(v) for k, v in self.values.items()}
        new[name] = {**new.get(name, {}), **params}
        return Effects(new)

    def without(self, name: str) -> Effects:
        return Effects({k: v for k, v in self.values.items() if k != name})

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {k: dict(v) for k, v in self.values.items()}

    @property
    def active(self) -> tuple[str, ...]:
        return tuple(self.values)


@dataclass(frozen=True)
class EffectArrays:
    """Effects of N vehicles as arrays (leading axis N) for the vectorised force code."""

    dB_dz: np.ndarray  # (N,)
    z0: np.ndarray  # (N,)
    dB: np.ndarray  # (N,)
    tau: np.ndarray  # (N,)
    delay: np.ndarray  # (N,)
    eta: np.ndarray  # (N,)
    gain: np.ndarray  # (N, 4)
    current: np.ndarray  # (N, 3) earth frame SNAME (vz = 0)
    linear: np.ndarray  # (N, 6)
    cg_offset: np.ndarray  # (N, 3)
    terms: np.ndarray  # (N, n_features, 6) force-term coefficients (autolycus_mj.force_terms)

    @classmethod
    def build(cls, effects: Effects | Sequence[Effects], n: int) -> EffectArrays:
        effs = [effects] * n if isinstance(effects, Effects) else list(effects)
        if len(effs) != n:
            raise ValueError(f"got {len(effs)} effect sets for {n} vehicles")

        def col(name: str, key: str) -> np.ndarray:
            return np.array([e.params(name)[key] for e in effs], dtype=float)

        return cls(
            dB_dz=col("buoyancy_depth", "dB_dz"),
            z0=col("buoyancy_depth", "z0"),
            dB=col("buoyancy_offset", "dB"),
            tau=col("thruster_lag", "tau"),
            delay=col("thruster_deadtime", "delay"),
            eta=col("reverse_thrust_loss", "eta"),
            gain=np.stack([col("thrust_gain", k) for k in EFFECT_PARAMETERS["thrust_gain"]], axis=-1),
            current=np.stack([col("current", "vx"), col("current", "vy"), np.zeros(n)], axis=-1),
            linear=np.stack([col("linear_damping", k) for k in EFFECT_PARAMETERS["linear_damping"]], axis=-1),
            cg_offset=np.stack([col("cg_offset", k) for k in EFFECT_PARAMETERS["cg_offset"]], axis=-1),
            terms=force_terms.dense([e.params(TERMS) for e in effs]),
        )

    @property
    def has_current(self) -> bool:
        return bool(np.any(self.current != 0.0))

    @property
    def has_terms(self) -> bool:
        return bool(np.any(self.terms != 0.0))

    @property
    def has_thruster_dynamics(self) -> bool:
        return bool(np.any(self.tau > 0) or np.any(self.delay > 0))


@dataclass
class ThrusterState:
    """State of the thrusters of N vehicles: actual thrust (N, 4) and the dead-time command buffer."""

    thrust: np.ndarray
    buffer: np.ndarray  # (N, K, 4) past commands, oldest first
    delay_steps: np.ndarray  # (N,) int

    @classmethod
    def initial(cls, eff: EffectArrays, n: int, dt: float, n_thrusters: int = 4) -> ThrusterState:
        steps = np.rint(eff.delay / dt).astype(int)
        k = int(steps.max(initial=0))
        return cls(np.zeros((n, n_thrusters)), np.zeros((n, k, n_thrusters)), steps)

    def copy(self) -> ThrusterState:
        return dataclasses.replace(self, thrust=self.thrust.copy(), buffer=self.buffer.copy())


def static_thrust_map(eff: EffectArrays, command: np.ndarray) -> np.ndarray:
    """Gain and reverse-thrust loss applied to a (delayed) command (N, 4) in newtons."""
    t = command * eff.gain
    return np.where(t < 0.0, t * eff.eta[:, None], t)


def thruster_step(eff: EffectArrays, state: ThrusterState, command: np.ndarray, dt: float) -> np.ndarray:
    """Advance the thrusters one physics step (in place); returns the thrust (N, 4) acting this step."""
    cmd = command
    k = state.buffer.shape[1]
    if k > 0:
        buf = state.buffer
        # command delayed by delay_steps: index k - delay_steps into [buffer..., current]
        hist = np.concatenate([buf, command[:, None, :]], axis=1)
        idx = k - state.delay_steps
        cmd = hist[np.arange(hist.shape[0]), idx]
        state.buffer = hist[:, 1:, :]
    target = static_thrust_map(eff, cmd)
    if np.any(eff.tau > 0):
        alpha = np.where(eff.tau > 0, 1.0 - np.exp(-dt / np.maximum(eff.tau, 1e-12)), 1.0)
        state.thrust = state.thrust + alpha[:, None] * (target - state.thrust)
    else:
        state.thrust = target
    return state.thrust


def effects_from_json(d: Mapping[str, Any]) -> Effects:
    """Effects from a JSON-like mapping (as in diagnosis.json or a synth truth file)."""
    return Effects.from_dict({k: dict(v) for k, v in d.items()})
