"""Synthetic campaigns: recordings of informative maneuvers from the model with effects concealed.

The truth (effects and their parameters, and any force outside the effect library) is returned separately
and written to ``DIR/truth/truth.json``, which the diagnosis never reads: the recordings' sidecars hold only
what a real logger would know (ballast, sample rate, maneuver name); the true initial states are truth too.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ... import frames
from ...effects import EFFECT_PARAMETERS, Effects
from ...recording import CHANNELS, Recording, atomic_write_text
from ...simulator import Simulator
from ...vehicle import Coefficients, Vehicle, load_vehicle
from .common import DEFAULT_NOISE, STATE

# The maneuvers below are written for the default vehicle's four thrusters (Autolycus: port, stbd, fore, aft), in its
# newtons, clipped to its smallest rated thrust (1.75 N every thruster, sec. 4.7). Another vehicle runs them through
# :func:`thrust_map` (its own thrusters and limits); TMAX is the tables' frame, not another vehicle's limit.
TMAX = float(load_vehicle().max_thrust.min())
TABLE_THRUSTERS = ("port", "stbd", "fore", "aft")  # the maneuver tables' columns
_MAPPED_DOFS = (0, 2, 5)  # X, Z, N: the body force and moment another vehicle flies (no Y, K, M: see thrust_map)
_DOF_NAMES = ("surge force X", "sway force Y", "heave force Z", "roll moment K", "pitch moment M", "yaw moment N")


class ManeuverError(ValueError):
    """A maneuver that cannot be flown by a vehicle (named in the message with the maneuver)."""


def _authority(P: np.ndarray, tmax: np.ndarray) -> np.ndarray:
    """Per body DOF, the largest pure wrench the minimum-norm allocation ``P`` (n x 6) gives within ``tmax``."""
    with np.errstate(divide="ignore"):
        return np.array([np.min(tmax / np.abs(P[:, d])) if np.any(np.abs(P[:, d]) > 1e-12) else 0.0
                         for d in range(P.shape[1])])


def _table_intent() -> tuple[np.ndarray, np.ndarray]:
    """(W (6 x 4): the body wrench each table thruster's newton stands for, authority (6,) of the tables' vehicle).

    The default vehicle's thrust matrix with each thruster kept to what it is for: the horizontal thrusters
    (direction mostly along x) give X and N, the vertical ones Z. Their pitch moments (the vertical thrusters'
    unequal levers, the horizontal ones' small z offset) are Autolycus's layout, not part of the intent."""
    v = load_vehicle()
    if v.thruster_names != TABLE_THRUSTERS:
        raise RuntimeError(f"the default vehicle's thrusters {v.thruster_names} are not the maneuver tables' "
                           f"{TABLE_THRUSTERS}")
    B = v.thrust_matrix()
    W = np.zeros_like(B)
    for j, t in enumerate(v.thrusters):
        d = np.abs(np.asarray(t.direction, float))
        keep = [0, 5] if d[0] >= d[2] else [2]
        W[keep, j] = B[keep, j]
    return W, _authority(np.linalg.pinv(W), v.max_thrust)


def thrust_map(vehicle: Vehicle) -> np.ndarray | None:
    """The (n_thrusters x 4) matrix taking a maneuver table's command (port, stbd, fore, aft in the default vehicle's
    newtons) to ``vehicle``'s thrusters; None for a vehicle with the tables' thrusters (commands used as they are).

    Another vehicle flies a maneuver's surge force X, heave force Z and yaw moment N (each table thruster's
    intended wrench, :func:`_table_intent`), each scaled by the ratio of the vehicle's authority in that DOF to the
    tables' vehicle's (90 % of Autolycus's surge force is 90 % of the vehicle's), allocated by the pseudo-inverse of
    its thrust matrix with zero Y, K and M (the vehicle kept level). Pitch moments are not mapped: no rule here
    scales a moment against another vehicle's restoring stiffness (scaled by authority they capsize a BlueROV2),
    so :func:`check_maneuver` refuses maneuvers that command one (unequal fore and aft thrust)."""
    if vehicle.thruster_names == TABLE_THRUSTERS:
        return None
    W, a_tab = _table_intent()
    P = np.linalg.pinv(vehicle.thrust_matrix())  # (n, 6)
    a_veh = _authority(P, vehicle.max_thrust)
    scale = np.zeros(6)
    for d in _MAPPED_DOFS:
        scale[d] = a_veh[d] / a_tab[d]
    return P @ (scale[:, None] * W)


def check_maneuver(m: Maneuver, vehicle: Vehicle) -> None:
    """Refuse (:class:`ManeuverError`, naming the maneuver, the vehicle and what is missing) a maneuver ``vehicle``
    cannot fly: a body DOF it uses that the vehicle's thrusters cannot produce alone, or a command (the table's, or
    the depth hold's at its limits) beyond a thruster's max_thrust."""
    L = thrust_map(vehicle)
    cmds = np.array(m.thrust, float)
    if m.depth_hold is not None:
        extra = []
        for c in cmds:
            for tv in (-_HOLD_LIMIT, _HOLD_LIMIT):
                e = c.copy()
                e[2] = e[3] = tv
                extra.append(e)
        cmds = np.vstack([cmds, extra])
    who = f"maneuver {m.name!r} on vehicle {vehicle.name!r} ({vehicle.path})"
    if L is not None:
        pitch = [i for i, c in enumerate(m.thrust) if c[2] != c[3]]
        if pitch:
            c = m.thrust[pitch[0]]
            raise ManeuverError(
                f"{who}: the maneuver commands a pitch moment (fore {c[2]:g} N, aft {c[3]:g} N at t = "
                f"{m.times[pitch[0]]:g} s on Autolycus's vertical thrusters), which is not mapped to another "
                f"vehicle's thrusters {list(vehicle.thruster_names)} (no rule scales it to that vehicle's restoring "
                "moment); choose other maneuvers")
        W, _ = _table_intent()
        B = vehicle.thrust_matrix()
        used = np.flatnonzero(np.any(np.abs(W @ cmds.T) > 1e-12, axis=1))
        P = np.linalg.pinv(B)
        for d in used:
            e = np.zeros(6)
            e[d] = 1.0
            got = B @ P @ e
            if not np.allclose(got, e, atol=1e-6):
                raise ManeuverError(
                    f"{who}: the maneuver needs a {_DOF_NAMES[d]} alone, which the thrusters "
                    f"{list(vehicle.thruster_names)} cannot produce (the nearest wrench per unit is "
                    f"{np.round(got, 3).tolist()}); choose other maneuvers")
        cmds = cmds @ L.T
    if cmds.shape[1] != len(vehicle.thrusters):
        raise ManeuverError(f"{who}: {cmds.shape[1]} thrust values per command for {len(vehicle.thrusters)} "
                            f"thrusters {list(vehicle.thruster_names)}")
    over = np.abs(cmds) > vehicle.max_thrust[None, :] * (1 + 1e-9)
    if over.any():
        i, j = np.argwhere(over)[0]
        raise ManeuverError(
            f"{who}: a command of {cmds[i, j]:.4g} N on thruster {vehicle.thrusters[j].name} exceeds its max_thrust "
            f"{vehicle.max_thrust[j]:g} N; choose other maneuvers")


@dataclass(frozen=True)
class Maneuver:
    """A piecewise-constant thrust programme with its start state and ballast."""

    name: str
    description: str
    duration: float  # s
    times: tuple[float, ...]  # switch times, s (first 0)
    thrust: tuple[tuple[float, float, float, float], ...]  # N, port stbd fore aft
    eta0: tuple[float, float, float, float, float, float]
    ballast: float = 0.0  # W - B, N
    excites: tuple[str, ...] = ()
    depth_hold: float | None = None  # closed loop: the vertical thrusters hold this depth (PD on measured z)

    def command(self, t: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(np.asarray(self.times), np.asarray(t) + 1e-9, side="right") - 1
        return np.asarray(self.thrust)[np.clip(idx, 0, len(self.times) - 1)]


def _jit(rng: np.random.Generator | None, lo: float, hi: float, default: float = 1.0) -> float:
    return default if rng is None else float(rng.uniform(lo, hi))


def _build(name: str, desc: str, steps: Sequence[tuple[float, Sequence[float]]], duration: float,
           eta0: Sequence[float], ballast: float, excites: Sequence[str], rng: np.random.Generator | None,
           amp: float, shift: float) -> Maneuver:
    times: list[float] = []
    thrust: list[tuple[float, ...]] = []
    for i, (t, th) in enumerate(steps):
        tt = 0.0 if i == 0 else round(max(t + shift, times[-1] + 1.0), 1)
        times.append(tt)
        thrust.append(tuple(float(np.clip(v * amp, -TMAX, TMAX)) for v in th))
    return Maneuver(name, desc, duration, tuple(times), tuple(thrust), tuple(float(v) for v in eta0),  # type: ignore[arg-type]
                    ballast, tuple(excites))


def surge(rng: np.random.Generator | None = None) -> Maneuver:
    a, s, psi = _jit(rng, 0.88, 1.0), _jit(rng, -1.0, 1.0, 0.0), _jit(rng, -math.pi, math.pi, 0.0)
    return _build(
        "surge", "speed steps: full ahead, stop, half ahead, full astern (thrust steps both signs, two speeds)",
        [(0, (0, 0, 0, 0)), (3, (1.6, 1.6, 0, 0)), (25, (0, 0, 0, 0)), (35, (0.8, 0.8, 0, 0)),
         (50, (-1.3, -1.3, 0, 0)), (60, (0, 0, 0, 0))], 70.0, (0, 0, 1.5, 0, 0, psi), 0.0,
        ("thruster_lag", "thruster_deadtime", "reverse_thrust_loss", "thrust_gain", "linear_damping", "current"),
        rng, a, s)


def descent(rng: np.random.Generator | None = None) -> Maneuver:
    b = _jit(rng, 0.45, 0.55, 0.5)
    return Maneuver("descent", "unpowered descent with added weight from near the surface through several metres",
                    65.0, (0.0,), ((0.0, 0.0, 0.0, 0.0),), (0.0, 0.0, 0.3, 0.0, 0.0, _jit(rng, -3, 3, 0.0)), b,
                    ("buoyancy_depth", "buoyancy_offset", "linear_damping", "cg_offset"))


def turn(rng: np.random.Generator | None = None) -> Maneuver:
    a, s, psi = _jit(rng, 0.88, 1.0), _jit(rng, -1.0, 1.0, 0.0), _jit(rng, -math.pi, math.pi, 0.0)
    return _build(
        "turn", "turns both ways: stbd thruster only, port only, narrow turns both ways (one thruster astern)",
        [(0, (0, 0, 0, 0)), (2, (0, 1.6, 0, 0)), (22, (1.6, 0, 0, 0)), (42, (-1.5, 1.6, 0, 0)),
         (57, (1.6, -1.5, 0, 0)), (72, (0, 0, 0, 0))], 80.0, (0, 0, 1.5, 0, 0, psi), 0.0,
        ("thrust_gain", "reverse_thrust_loss", "current", "thruster_lag", "linear_damping"), rng, a, s)


def zigzag(rng: np.random.Generator | None = None) -> Maneuver:
    a, s, psi = _jit(rng, 0.88, 1.0), _jit(rng, -0.5, 0.5, 0.0), _jit(rng, -math.pi, math.pi, 0.0)
    steps: list[tuple[float, Sequence[float]]] = [(0, (0, 0, 0, 0))]
    for k in range(7):
        d = 0.5 if k % 2 == 0 else -0.5
        steps.append((2 + 8 * k, (1.1 + d, 1.1 - d, 0, 0)))
    steps.append((58, (0, 0, 0, 0)))
    return _build("zigzag", "zigzag: alternating differential thrust every 8 s at cruising speed", steps, 65.0,
                  (0, 0, 1.5, 0, 0, psi), 0.0, ("thrust_gain", "current", "thruster_lag"), rng, a, s)


def depth_steps(rng: np.random.Generator | None = None) -> Maneuver:
    a, s = _jit(rng, 0.88, 1.0), _jit(rng, -1.0, 1.0, 0.0)
    return _build(
        "depth_steps", "vertical thrust steps down and up, then fore-only and aft-only (pitch moments)",
        [(0, (0, 0, 0, 0)), (3, (0, 0, 1.0, 1.0)), (15, (0, 0, 0, 0)), (25, (0, 0, -1.0, -1.0)),
         (35, (0, 0, 0, 0)), (42, (0, 0, 0.8, 0)), (52, (0, 0, 0, 0)), (58, (0, 0, 0, 0.8)), (68, (0, 0, 0, 0))],
        80.0, (0, 0, 1.0, 0, 0, _jit(rng, -3, 3, 0.0)), 0.0,
        ("buoyancy_depth", "thrust_gain", "reverse_thrust_loss", "thruster_lag", "cg_offset", "linear_damping"),
        rng, a, s)


def dive_steps(rng: np.random.Generator | None = None) -> Maneuver:
    """Powered dives through several metres (separates depth-dependent from constant buoyancy)."""
    a, s = _jit(rng, 0.88, 1.0), _jit(rng, -1.0, 1.0, 0.0)
    return _build(
        "dive_steps", "a powered descent through several metres in steps, with pauses, then back up",
        [(0, (0, 0, 0, 0)), (2, (0, 0, 1.2, 1.2)), (22, (0, 0, 0, 0)), (32, (0, 0, 1.2, 1.2)), (52, (0, 0, 0, 0)),
         (62, (0, 0, -1.2, -1.2)), (80, (0, 0, 0, 0))], 90.0, (0, 0, 0.5, 0, 0, 0), 0.0,
        ("buoyancy_depth", "buoyancy_offset", "thrust_gain"), rng, a, s)


def hover(rng: np.random.Generator | None = None) -> Maneuver:
    """Closed-loop station keeping at 2 m (vertical thrusters on a depth controller): never changes depth."""
    return Maneuver("hover", "closed-loop depth hold at 2 m with the vertical thrusters, no horizontal thrust",
                    45.0, (0.0,), ((0.0, 0.0, 0.0, 0.0),), (0.0, 0.0, 2.0, 0.0, 0.0, _jit(rng, -3, 3, 0.0)), 0.0,
                    ("buoyancy_offset",), depth_hold=2.0)


def with_depth_hold(m: Maneuver, depth: float | None = None) -> Maneuver:
    """The same maneuver with its vertical thrusters on a depth controller holding the start depth (or, with
    ``depth``, starting at and holding that depth; hover then holds it too)."""
    import dataclasses

    if depth is not None and m.name == "hover":
        eta0 = (*m.eta0[:2], float(depth), *m.eta0[3:])
        return dataclasses.replace(m, eta0=eta0, depth_hold=float(depth))  # type: ignore[arg-type]
    if m.depth_hold is not None or m.ballast != 0 or any(t[2] or t[3] for t in m.thrust):
        return m
    z = m.eta0[2] if depth is None else float(depth)
    eta0 = (*m.eta0[:2], z, *m.eta0[3:])
    return dataclasses.replace(m, name=m.name + "_hold", depth_hold=z, eta0=eta0,  # type: ignore[arg-type]
                               description=m.description + f"; depth held at {z:.1f} m by a controller on the "
                               "vertical thrusters")


_HOLD_LIMIT = 1.2  # N on each of the tables' vertical thrusters: the depth hold's saturation

MANEUVERS: dict[str, Callable[[np.random.Generator | None], Maneuver]] = {
    "surge": surge, "descent": descent, "turn": turn, "zigzag": zigzag, "depth_steps": depth_steps,
    "dive_steps": dive_steps, "hover": hover,
}
DEFAULT_MANEUVERS = ("surge", "descent", "turn", "depth_steps")
DEFAULT_CHANNELS = ("u", "z", "theta", "psi")


# ---------------------------------------------------------------------- forces outside the effect library
def bent_fin_pitch(k: float = 1.0) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """A pitch moment M = k u|u| (N m, k in kg): a bent fin or strut. Not in the effect library."""

    def f(eta: np.ndarray, nu: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        tau = np.zeros((len(nu), 6))
        tau[:, 4] = k * nu[:, 0] * np.abs(nu[:, 0])
        return tau

    return f


def speed_heave_lift(k: float = 4.0) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """A heave force Z = k u|u| (N, k in kg/m): hull camber lift at speed. Not in the effect library."""

    def f(eta: np.ndarray, nu: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        tau = np.zeros((len(nu), 6))
        tau[:, 2] = k * nu[:, 0] * np.abs(nu[:, 0])
        return tau

    return f


UNKNOWN_FORCES: dict[str, Callable[..., Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]]] = {
    "bent_fin_pitch": bent_fin_pitch,
    "speed_heave_lift": speed_heave_lift,
}


class ExternalForceSimulator(Simulator):
    """The simulator with an extra body wrench ``extra(eta, nu, thrust) -> (n, 6)`` (SNAME, about the origin)
    added to the generalized forces each step, with the exact added-mass treatment. For concealing physics
    outside the effect library in tests; it steps with the numpy force code.

    The forces are the simulator's own (:meth:`Simulator.forces`, the one force pipeline) plus the extra
    wrench's share: every output is linear in tau_other, so the extra adds ``x`` to tau_other,
    ``(M_RB + M_A)^-1 x`` to nu_dot and ``x - M_A (M_RB + M_A)^-1 x`` (in joint axes) to the applied force."""

    def __init__(self, *args: Any, extra: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
                 **kwargs: Any) -> None:
        kwargs["backend"] = "numpy"
        self.extra = extra
        super().__init__(*args, **kwargs)

    def forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau_other, nu_dot, qfrc = super().forces()
        eta, nu, r_s = frames.mujoco_to_sname(self.data.qpos.reshape(self.n, 7), self.data.qvel.reshape(self.n, 6))
        x = self.extra(eta, nu, self.thrust)
        p = self.params
        applied = x - np.einsum("nij,nj->ni", p.k_added, x)
        return (tau_other + x, nu_dot + np.einsum("nij,nj->ni", p.m_total_inv, x),
                qfrc + frames.body_wrench_to_qfrc(r_s, applied))


# ---------------------------------------------------------------------- parsing
def parse_effects(spec: str | Mapping[str, Mapping[str, float]] | Effects | None) -> Effects:
    """Effects from an Effects, a mapping, a JSON text/file, or ``'name:param=value,...;name:...'``."""
    if spec is None or spec == "":
        return Effects()
    if isinstance(spec, Effects):
        return spec
    if isinstance(spec, Mapping):
        return Effects.from_dict(spec)
    text = spec.strip()
    if text.endswith(".json") and Path(text).is_file():
        text = Path(text).read_text(encoding="utf-8")
    if text.startswith("{"):
        d = json.loads(text)
        d = d.get("effects", d)
        return Effects.from_dict(d)
    out: dict[str, dict[str, float]] = {}
    for part in filter(None, (p.strip() for p in re.split(r"[;\s]+(?=[a-z_]+:)", text))):
        m = re.fullmatch(r"([a-z_]+)\s*:\s*(.*)", part)
        if not m or m.group(1) not in EFFECT_PARAMETERS:
            raise ValueError(f"cannot parse effect {part!r}: expected NAME:param=value,... with NAME one of "
                             f"{sorted(EFFECT_PARAMETERS)}")
        params: dict[str, float] = {}
        for kv in filter(None, (s.strip() for s in m.group(2).split(","))):
            if "=" not in kv:
                raise ValueError(f"effect {m.group(1)}: {kv!r} is not param=value")
            k, v = (s.strip() for s in kv.split("=", 1))
            try:
                params[k] = float(v)
            except ValueError:
                raise ValueError(f"effect {m.group(1)}: {k} = {v!r} is not a number") from None
        out[m.group(1)] = params
    return Effects.from_dict(out)


def parse_unknown(spec: str | None) -> tuple[str, dict[str, float]] | None:
    if not spec:
        return None
    name, _, rest = spec.partition(":")
    if name not in UNKNOWN_FORCES:
        raise ValueError(f"unknown force {name!r}; known: {sorted(UNKNOWN_FORCES)}")
    kw = {k.strip(): float(v) for k, v in (p.split("=") for p in rest.split(",") if p.strip())}
    return name, kw


# ---------------------------------------------------------------------- synthesis
@dataclass
class Campaign:
    """Recordings to diagnose, held-out recordings, and the concealed truth (kept apart)."""

    recordings: list[Recording]
    holdout: list[Recording]
    truth: dict[str, Any] = field(default_factory=dict)

    def write(self, out_dir: str | Path, *, truth_dir: str | Path | None = None) -> dict[str, list[Path]]:
        out = Path(out_dir)
        fit = [r.to_csv(out / f"{r.name}.csv") for r in self.recordings]
        hold = [r.to_csv(out / "holdout" / f"{r.name}.csv") for r in self.holdout]
        tdir = Path(truth_dir) if truth_dir is not None else out / "truth"
        tpath = tdir / "truth.json"
        atomic_write_text(tpath, json.dumps(self.truth, indent=2) + "\n")
        return {"recordings": fit, "holdout": hold, "truth": [tpath]}


def simulate_maneuvers(
    maneuvers: Sequence[Maneuver],
    *,
    coefficients: Coefficients,
    effects: Effects,
    vehicle: Vehicle,
    rate: float,
    dt: float,
    unknown: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Noise-free (t, state (K, 12) in STATE order, command (K, n_thrusters) in ``vehicle``'s thrusters) for each
    maneuver, in one batch; a maneuver the vehicle cannot fly is refused (:func:`check_maneuver`)."""
    for m in maneuvers:
        check_maneuver(m, vehicle)
    L = thrust_map(vehicle)
    n = len(maneuvers)
    kw: dict[str, Any] = {"coefficients": coefficients, "n": n, "dt": dt, "effects": effects,
                          "ballast": np.array([m.ballast for m in maneuvers])}
    kw["visuals"] = False
    sim = ExternalForceSimulator(vehicle, extra=unknown, **kw) if unknown is not None else Simulator(vehicle, **kw)
    per = int(round(1.0 / (rate * dt)))
    if per < 1 or abs(per * dt * rate - 1.0) > 1e-6:
        raise ValueError(f"sample rate {rate} Hz must divide the physics rate {1 / dt:g} Hz")
    k_max = max(int(round(m.duration * rate)) for m in maneuvers)
    sim.reset(np.array([m.eta0 for m in maneuvers]), np.zeros((n, 6)))
    t = np.arange(k_max + 1) / rate
    cmds = np.stack([m.command(t) for m in maneuvers], axis=1).copy()  # (K, n, 4)
    states = np.empty((k_max + 1, n, 12))
    hold = np.array([m.depth_hold if m.depth_hold is not None else np.nan for m in maneuvers])
    closed = np.isfinite(hold)
    rng = np.random.default_rng(12345)
    for k in range(k_max + 1):
        eta, nu = sim.state()
        states[k, :, :6], states[k, :, 6:] = eta, nu
        if closed.any():  # PD depth controller on the (noisy) depth sensor and the heave rate
            z_meas = eta[:, 2] + rng.normal(0.0, 0.02, n)
            tv = np.clip(1.5 * (hold - z_meas) - 6.0 * nu[:, 2], -_HOLD_LIMIT, _HOLD_LIMIT)
            cmds[k, closed, 2] = tv[closed]
            cmds[k, closed, 3] = tv[closed]
        if k < k_max:
            sim.set_command(cmds[k] if L is None else cmds[k] @ L.T)
            sim.step(per)
    if L is not None:
        cmds = cmds @ L.T  # (K, n, n_thrusters): the vehicle's own commands, as recorded
    out = []
    for i, m in enumerate(maneuvers):
        kk = int(round(m.duration * rate)) + 1
        out.append((t[:kk], states[:kk, i], cmds[:kk, i]))
    return out


def _noise_spec(
    noise: float | Mapping[str, float] | Sequence[float] | None, channels: Sequence[str]
) -> dict[str, float]:
    if noise is None:
        return {c: DEFAULT_NOISE[c] for c in channels}
    if isinstance(noise, Mapping):
        return {c: float(noise.get(c, DEFAULT_NOISE[c])) for c in channels}
    if isinstance(noise, int | float):
        return {c: float(noise) * DEFAULT_NOISE[c] for c in channels}
    vals = list(noise)
    if len(vals) == 1:
        return {c: float(vals[0]) * DEFAULT_NOISE[c] for c in channels}
    if len(vals) != len(channels):
        raise ValueError(f"--noise takes one scale factor or one std per channel ({len(channels)}), got {len(vals)}")
    return {c: float(v) for c, v in zip(channels, vals, strict=True)}


def synthesize_campaign(
    effects: str | Mapping[str, Mapping[str, float]] | Effects | None = None,
    *,
    maneuvers: Sequence[str] = DEFAULT_MANEUVERS,
    channels: Sequence[str] = DEFAULT_CHANNELS,
    rate: float = 10.0,
    noise: float | Mapping[str, float] | Sequence[float] | None = None,
    seed: int = 0,
    holdout: bool = True,
    dt: float = 0.005,
    coefficients: str | Coefficients = "final",
    vehicle: Vehicle | None = None,
    unknown: str | tuple[str, Mapping[str, float]] | None = None,
    initial_state: bool = False,
    depth_hold: bool | float = False,
) -> Campaign:
    """Recordings of maneuvers from the model with ``effects`` concealed (and optionally a force outside the
    effect library, ``unknown='bent_fin_pitch:k=1.0'``), sampled at ``rate`` Hz on ``channels`` with Gaussian
    sensor noise (default realistic: depth 0.02 m, angles 0.3 deg, speed 0.01 m/s; a number scales it; a
    mapping/list gives stds). The "world" is simulated at ``dt`` (default 0.005 s, finer than the model's
    0.01 s, so the fitted model never matches the data by construction). ``holdout``: a second realisation of
    every maneuver (other amplitudes, timing, heading, noise) for held-out scoring. ``depth_hold``: True puts
    every unballasted maneuver without vertical thrust on a depth controller at its start depth; a number
    starts them all at that depth and holds it (a campaign that never changes depth). The true initial states
    go to the truth (``truth["initial_states"]``), not to the sidecars: a real logger does not know them
    (``initial_state=True`` writes them into the sidecars too, as a measurement, for tests of that path).
    ``vehicle`` (default the default vehicle): the recordings hold its ``T_<name>`` columns; the maneuvers are
    written for Autolycus's thrusters and another vehicle flies each as the same fraction of its own X, Z, N
    authority (:func:`thrust_map`); one it cannot fly is refused naming the maneuver and the vehicle.
    """
    vehicle = vehicle if vehicle is not None else load_vehicle()
    coeffs = vehicle.coefficients(coefficients) if isinstance(coefficients, str) else coefficients
    eff = parse_effects(effects)
    bad = [c for c in channels if c not in CHANNELS]
    if bad:
        raise ValueError(f"unknown channel(s) {bad}; channels are {list(CHANNELS)}")
    unknown_spec = parse_unknown(unknown) if isinstance(unknown, str) else unknown
    extra = UNKNOWN_FORCES[unknown_spec[0]](**dict(unknown_spec[1])) if unknown_spec else None
    for m in maneuvers:
        if m not in MANEUVERS:
            raise ValueError(f"unknown maneuver {m!r}; known: {sorted(MANEUVERS)}")
    sig = _noise_spec(noise, channels)
    rng = np.random.default_rng(seed)
    if depth_hold is True:
        hold: Callable[[Maneuver], Maneuver] = with_depth_hold
    elif depth_hold is not False:
        z_hold = float(depth_hold)
        hold = lambda m: with_depth_hold(m, z_hold)  # noqa: E731
    else:
        hold = lambda m: m  # noqa: E731
    sets = [("", [hold(MANEUVERS[m](None)) for m in maneuvers])]
    if holdout:
        sets.append(("holdout", [hold(MANEUVERS[m](rng)) for m in maneuvers]))
    for _label, mans in sets:  # before any simulation: a maneuver this vehicle cannot fly is refused by name
        for man in mans:
            check_maneuver(man, vehicle)
    columns = tuple(f"T_{n}" for n in vehicle.thruster_names)
    mapped = thrust_map(vehicle) is not None
    out: dict[str, list[Recording]] = {}
    true_starts: dict[str, dict[str, list[float]]] = {}
    for label, mans in sets:
        sims = simulate_maneuvers(mans, coefficients=coeffs, effects=eff, vehicle=vehicle, rate=rate, dt=dt,
                                  unknown=extra)
        recs = []
        for man, (t, s, c) in zip(mans, sims, strict=True):
            ch = {}
            for name in channels:
                v = s[:, STATE.index(name)] + rng.normal(0.0, sig[name], len(t))
                if name == "psi":
                    v = (v + np.pi) % (2 * np.pi) - np.pi
                ch[name] = v
            desc = man.description + (f"; flown by {vehicle.name}'s thrusters as the same fraction of its force and "
                                    "moment authority (X, Z, N) as on Autolycus" if mapped else "")
            meta: dict[str, Any] = {"ballast_N": man.ballast, "maneuver": man.name, "description": desc,
                                    "rate_hz": rate, "synthetic": True}
            if initial_state:
                meta["initial_state"] = {"eta": list(man.eta0), "nu": [0.0] * 6}
            name = man.name + (f"_{label}" if label else "")
            true_starts[name] = {"eta": [float(v) for v in s[0, :6]], "nu": [float(v) for v in s[0, 6:]]}
            recs.append(Recording(t, c, ch, meta, {}, name, columns))
        out[label] = recs
    truth = {
        "effects": eff.as_dict(),
        "unknown": {"name": unknown_spec[0], "parameters": dict(unknown_spec[1])} if unknown_spec else None,
        "coefficients": coefficients if isinstance(coefficients, str) else coeffs.as_dict(),
        "maneuvers": list(maneuvers), "channels": list(channels), "rate_hz": rate, "noise": sig, "seed": seed,
        "world_dt": dt, "depth_hold": depth_hold, "initial_states": true_starts,
        "vehicle": {"name": vehicle.name, "path": str(vehicle.path), "thrusters": list(vehicle.thruster_names)},
    }
    return Campaign(out[""], out.get("holdout", []), truth)
