"""Six-DOF equations of motion of Autolycus (Tang 1999, eqs. 3.33-3.38), written out term by term.

State ``s`` (16): ``x y z phi theta psi`` (earth, SNAME, ZYX Euler), ``u v w p q r`` (body, about the geometric
centre), then the actual thrust of ``port stbd fore aft`` (N; used only with a thruster lag).

    (M_RB + M_A) nu_dot = tau_RB + tau_A + tau_D + tau_G + tau_T + tau_X + M_A [a_c; 0]

- ``M_RB = [[m I, -m S(r_G)], [m S(r_G), I_o]]`` (CG offset terms, inertias about the origin, no products);
  ``M_A = -[[Xud,0,0,0,0,0],[0,Yvd,0,0,0,Yrd],[0,0,Zwd,0,Zqd,0],[0,0,0,Kpd,0,0],[0,0,Zqd,0,Mqd,0],[0,Yrd,0,0,0,Nrd]]``
  (symmetric: Nvd = Yrd, Mwd = Zqd, eq. 3.21). The sum is constant, inverted once.
- ``tau_RB = -[m (w x v + w x (w x r_G)); w x (I_o w) + m r_G x (w x v)]`` (Newton-Euler about the origin).
- ``tau_A = -[w x a1; w x a2 + v_r x a1]``, ``(a1, a2) = M_A nu_r`` (Kirchhoff, Munk moments included), with
  ``nu_r = nu - (R^T v_current, 0)``; ``a_c = -w x (R^T v_current)`` is the body-frame rate of change of the
  uniform earth-frame current (so the inertia term is ``M_A nu_r_dot``).
- ``tau_D``: Xuu u|u|, Yvv v|v|, Zww w|w|, Kpp p|p|, Mqq q|q| + Mww w|w|, Nrr r|r| + Nvv v|v| (eq. 3.24, on
  relative velocities) plus the optional linear terms Xu u, ... Nr r.
- ``tau_G``: weight W = m g at r_G (+ cg_offset), buoyancy B = W - ballast (+ dB - dB_dz max(z - z0, 0)) at r_B.
- ``tau_T``: each thruster's force along its axis at its position (moment r x F).
- ``tau_X``: forces outside the project's effect library (:data:`OUTSIDE_EFFECTS`).

Everything is plain-float Python (no numpy in the right-hand side): solve_ivp calls it tens of thousands of
times and numpy's per-call overhead on 3-vectors would dominate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .vehicle import TruthVehicle

# the project's effect library (same names, parameters and meaning as autolycus_mj.effects; a test checks)
LIBRARY_EFFECTS: dict[str, dict[str, float]] = {
    "buoyancy_depth": {"dB_dz": 0.0, "z0": 0.0},  # B falls by dB_dz (N/m) per metre below z0 (m)
    "buoyancy_offset": {"dB": 0.0},  # constant buoyancy error, + = lighter (N)
    "thruster_lag": {"tau": 0.0},  # first-order thrust response (s)
    "thruster_deadtime": {"delay": 0.0},  # pure delay of the command (s)
    "reverse_thrust_loss": {"eta": 1.0},  # negative thrust = eta x (gained) command
    "thrust_gain": {"gain_port": 1.0, "gain_stbd": 1.0, "gain_fore": 1.0, "gain_aft": 1.0},
    "current": {"vx": 0.0, "vy": 0.0},  # uniform earth-frame current (m/s)
    "linear_damping": {"Xu": 0.0, "Yv": 0.0, "Zw": 0.0, "Kp": 0.0, "Mq": 0.0, "Nr": 0.0},  # kg/s, kg m^2/s
    "cg_offset": {"dx": 0.0, "dy": 0.0, "dz": 0.0},  # weight displaced (restoring moment only), m
}
# physics the project's library does not have
OUTSIDE_EFFECTS: dict[str, dict[str, float]] = {
    # hull lift at incidence: Z = Zuw u_r w_r (kg/m), M = Muw u_r w_r (kg)
    "hull_lift": {"Zuw": 0.0, "Muw": 0.0},
    # bent fin/strut: pitch moment M = Muu u_r|u_r| (kg)
    "bent_fin": {"Muu": 0.0},
    # bent fin/rudder bias: constant yaw moment N = N0 (N m)
    "yaw_bias": {"N0": 0.0},
}
ALL_EFFECTS: dict[str, dict[str, float]] = {**LIBRARY_EFFECTS, **OUTSIDE_EFFECTS}


def check_effects(effects: Mapping[str, Mapping[str, float]] | None) -> dict[str, dict[str, float]]:
    """Validated copy ``{name: {param: value}}``; unknown names/parameters and impossible values raise."""
    out: dict[str, dict[str, float]] = {}
    for name, params in (effects or {}).items():
        if name not in ALL_EFFECTS:
            raise KeyError(f"unknown effect {name!r}; library effects: {sorted(LIBRARY_EFFECTS)}, "
                           f"outside the library: {sorted(OUTSIDE_EFFECTS)}")
        bad = set(params) - set(ALL_EFFECTS[name])
        if bad:
            raise KeyError(f"effect {name!r}: unknown parameter(s) {sorted(bad)}; expected {list(ALL_EFFECTS[name])}")
        p = {k: float(v) for k, v in params.items()}
        for k, v in p.items():
            if not math.isfinite(v):
                raise ValueError(f"effect {name}.{k} = {v!r} is not finite")
        full = {**ALL_EFFECTS[name], **p}
        if name == "thruster_lag" and full["tau"] < 0:
            raise ValueError(f"thruster_lag.tau = {full['tau']} must be >= 0 s")
        if name == "thruster_deadtime" and full["delay"] < 0:
            raise ValueError(f"thruster_deadtime.delay = {full['delay']} must be >= 0 s")
        if name == "reverse_thrust_loss" and not 0.0 <= full["eta"] <= 1.5:
            raise ValueError(f"reverse_thrust_loss.eta = {full['eta']} must be in [0, 1.5]")
        if name == "linear_damping" and any(v > 0 for v in full.values()):
            raise ValueError(f"linear_damping coefficients must be <= 0 (SNAME), got {full}")
        out[name] = p
    return out


def _param(effects: Mapping[str, Mapping[str, float]], name: str, key: str) -> float:
    return float(effects.get(name, {}).get(key, ALL_EFFECTS[name][key]))


class Dynamics:
    """Right-hand side of the truth equations for one vehicle and one set of effects."""

    def __init__(self, vehicle: TruthVehicle, effects: Mapping[str, Mapping[str, float]] | None = None,
                 ballast: float = 0.0) -> None:
        eff = check_effects(effects)
        self.vehicle, self.effects, self.ballast = vehicle, eff, float(ballast)
        c = vehicle.coefficients
        self.c = dict(c)
        m = vehicle.m
        xg, yg, zg = vehicle.rg
        ix, iy, iz = vehicle.inertia
        mrb = np.zeros((6, 6))
        mrb[:3, :3] = m * np.eye(3)
        s_rg = np.array([[0.0, -zg, yg], [zg, 0.0, -xg], [-yg, xg, 0.0]])
        mrb[:3, 3:] = -m * s_rg
        mrb[3:, :3] = m * s_rg
        mrb[3:, 3:] = np.diag([ix, iy, iz])
        ma = -np.diag([c["Xud"], c["Yvd"], c["Zwd"], c["Kpd"], c["Mqd"], c["Nrd"]])
        ma[1, 5] = ma[5, 1] = -c["Yrd"]
        ma[2, 4] = ma[4, 2] = -c["Zqd"]
        self.m_rb, self.m_a = mrb, ma
        self.m_total = mrb + ma
        if np.min(np.linalg.eigvalsh(0.5 * (self.m_total + self.m_total.T))) <= 0:
            raise ValueError("the mass matrix M_RB + M_A is not positive definite; check the added-mass coefficients")
        self.minv = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(self.m_total))
        # thrust matrix (6 x 4): force along the axis, moment r x F
        cols = []
        for (px, py, pz), (dx, dy, dz) in zip(vehicle.thruster_pos, vehicle.thruster_dir, strict=True):
            cols.append((dx, dy, dz, py * dz - pz * dy, pz * dx - px * dz, px * dy - py * dx))
        self.tmat = cols  # per thruster
        # effect parameters as attributes
        self.dB_dz = _param(eff, "buoyancy_depth", "dB_dz")
        self.z0 = _param(eff, "buoyancy_depth", "z0")
        self.dB = _param(eff, "buoyancy_offset", "dB")
        self.tau = _param(eff, "thruster_lag", "tau")
        self.delay = _param(eff, "thruster_deadtime", "delay")
        self.eta = _param(eff, "reverse_thrust_loss", "eta")
        self.gain = tuple(_param(eff, "thrust_gain", f"gain_{n}") for n in ("port", "stbd", "fore", "aft"))
        self.vcx = _param(eff, "current", "vx")
        self.vcy = _param(eff, "current", "vy")
        self.lin = tuple(_param(eff, "linear_damping", k) for k in ("Xu", "Yv", "Zw", "Kp", "Mq", "Nr"))
        self.cgd = tuple(_param(eff, "cg_offset", k) for k in ("dx", "dy", "dz"))
        self.zuw = _param(eff, "hull_lift", "Zuw")
        self.muw = _param(eff, "hull_lift", "Muw")
        self.muu = _param(eff, "bent_fin", "Muu")
        self.n0 = _param(eff, "yaw_bias", "N0")

    # ------------------------------------------------------------------ thrust chain
    def static_map(self, command: Sequence[float]) -> tuple[float, float, float, float]:
        """Gain, then reverse-thrust loss on negative thrust (the command is already delayed)."""
        out = []
        for cmd, gn in zip(command, self.gain, strict=True):
            t = float(cmd) * gn
            out.append(t * self.eta if t < 0.0 else t)
        return tuple(out)  # type: ignore[return-value]

    def buoyancy(self, z: float) -> float:
        w = self.vehicle.weight
        return w - self.ballast + self.dB - self.dB_dz * max(z - self.z0, 0.0)

    # ------------------------------------------------------------------ right-hand side
    def rhs(self, t: float, s: np.ndarray, target: Sequence[float]) -> list[float]:
        """ds/dt with ``target`` the static-mapped delayed thrust command (N, 4)."""
        sl = s.tolist()
        x, y, z, phi, th, psi, u, v, w, p, q, r = sl[:12]
        c = self.c
        veh = self.vehicle
        m = veh.m
        xg, yg, zg = veh.rg
        ix, iy, iz = veh.inertia
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(th), math.sin(th)
        cps, sps = math.cos(psi), math.sin(psi)
        # body -> earth rotation (ZYX)
        r00, r01, r02 = cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph
        r10, r11, r12 = sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph
        r20, r21, r22 = -sth, cth * sph, cth * cph
        # current in body axes and its body-frame rate of change a_c = -w x vc
        vcx, vcy = self.vcx, self.vcy
        if vcx or vcy:
            c0 = r00 * vcx + r10 * vcy
            c1 = r01 * vcx + r11 * vcy
            c2 = r02 * vcx + r12 * vcy
        else:
            c0 = c1 = c2 = 0.0
        ur, vr, wr = u - c0, v - c1, w - c2
        # thrust acting now
        if self.tau > 0.0:
            thr = sl[12:16]
            dthr = [(target[i] - thr[i]) / self.tau for i in range(4)]
        else:
            thr = [float(a) for a in target]
            dthr = [0.0, 0.0, 0.0, 0.0]

        # rigid-body Coriolis/centripetal, about the origin
        wxv0, wxv1, wxv2 = q * w - r * v, r * u - p * w, p * v - q * u
        wxrg0, wxrg1, wxrg2 = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg
        wwr0, wwr1, wwr2 = q * wxrg2 - r * wxrg1, r * wxrg0 - p * wxrg2, p * wxrg1 - q * wxrg0
        f0 = -m * (wxv0 + wwr0)
        f1 = -m * (wxv1 + wwr1)
        f2 = -m * (wxv2 + wwr2)
        hx, hy, hz = ix * p, iy * q, iz * r
        rgw0, rgw1, rgw2 = yg * wxv2 - zg * wxv1, zg * wxv0 - xg * wxv2, xg * wxv1 - yg * wxv0
        f3 = -(q * hz - r * hy) - m * rgw0
        f4 = -(r * hx - p * hz) - m * rgw1
        f5 = -(p * hy - q * hx) - m * rgw2

        # added-mass Coriolis (Kirchhoff), on relative velocities
        a0 = -c["Xud"] * ur
        a1 = -c["Yvd"] * vr - c["Yrd"] * r
        a2 = -c["Zwd"] * wr - c["Zqd"] * q
        a3 = -c["Kpd"] * p
        a4 = -c["Mqd"] * q - c["Zqd"] * wr
        a5 = -c["Nrd"] * r - c["Yrd"] * vr
        f0 -= q * a2 - r * a1
        f1 -= r * a0 - p * a2
        f2 -= p * a1 - q * a0
        f3 -= (q * a5 - r * a4) + (vr * a2 - wr * a1)
        f4 -= (r * a3 - p * a5) + (wr * a0 - ur * a2)
        f5 -= (p * a4 - q * a3) + (ur * a1 - vr * a0)

        # damping (eq. 3.24) + linear
        lx, ly, lz, lk, lm, ln = self.lin
        f0 += c["Xuu"] * ur * abs(ur) + lx * ur
        f1 += c["Yvv"] * vr * abs(vr) + ly * vr
        f2 += c["Zww"] * wr * abs(wr) + lz * wr
        f3 += c["Kpp"] * p * abs(p) + lk * p
        f4 += c["Mqq"] * q * abs(q) + c["Mww"] * wr * abs(wr) + lm * q
        f5 += c["Nrr"] * r * abs(r) + c["Nvv"] * vr * abs(vr) + ln * r

        # restoring: W at r_G + cg_offset, B at r_B, along the body-frame "down" k = (r20, r21, r22)
        wgt = veh.weight
        b = self.buoyancy(z)
        net = wgt - b
        f0 += net * r20
        f1 += net * r21
        f2 += net * r22
        gx, gy, gz = xg + self.cgd[0], yg + self.cgd[1], zg + self.cgd[2]
        bx, by, bz = veh.rb
        f3 += wgt * (gy * r22 - gz * r21) - b * (by * r22 - bz * r21)
        f4 += wgt * (gz * r20 - gx * r22) - b * (bz * r20 - bx * r22)
        f5 += wgt * (gx * r21 - gy * r20) - b * (bx * r21 - by * r20)

        # thrust
        for ti, col in zip(thr, self.tmat, strict=True):
            if ti:
                f0 += ti * col[0]
                f1 += ti * col[1]
                f2 += ti * col[2]
                f3 += ti * col[3]
                f4 += ti * col[4]
                f5 += ti * col[5]

        # physics outside the library
        if self.zuw or self.muw:
            f2 += self.zuw * ur * wr
            f4 += self.muw * ur * wr
        if self.muu:
            f4 += self.muu * ur * abs(ur)
        if self.n0:
            f5 += self.n0

        # M_A times the current's body-frame rate of change (linear part only): a_c = -w x vc
        if vcx or vcy:
            ac0, ac1, ac2 = -(q * c2 - r * c1), -(r * c0 - p * c2), -(p * c1 - q * c0)
            ma = self.m_a
            f0 += ma[0, 0] * ac0
            f1 += ma[1, 1] * ac1
            f2 += ma[2, 2] * ac2
            f4 += ma[4, 2] * ac2
            f5 += ma[5, 1] * ac1

        acc = [k0 * f0 + k1 * f1 + k2 * f2 + k3 * f3 + k4 * f4 + k5 * f5 for k0, k1, k2, k3, k4, k5 in self.minv]

        # kinematics
        xd = r00 * u + r01 * v + r02 * w
        yd = r10 * u + r11 * v + r12 * w
        zd = r20 * u + r21 * v + r22 * w
        tth = sth / cth
        phd = p + (q * sph + r * cph) * tth
        thd = q * cph - r * sph
        psd = (q * sph + r * cph) / cth
        return [xd, yd, zd, phd, thd, psd, *acc, *dthr]

    def as_dict(self) -> dict[str, Any]:
        return {"effects": {k: dict(v) for k, v in self.effects.items()}, "ballast_N": self.ballast}
