"""Classical baselines for the Autolycus tasks, with stable-baselines3's ``predict`` signature.

Every controller maps observations (physical units; one ``(obs_dim,)`` or a batch ``(N, obs_dim)``) to
normalised actions in [-1, 1] (order port, stbd, fore, aft): thrust / the thruster's forward limit where the
thrust is positive, / its reverse limit where negative -- the limits of the env the controller drives
(:func:`thrust_limits_for`: v1 the vehicle file's measured ``forward_thrust`` / ``reverse_thrust``, v0 1.75 N
both ways; the registry's factories look them up):

    action, state = controller.predict(obs, state=None, episode_start=None, deterministic=True)

Controllers with memory (the PIDs' integrators) keep it in ``state`` (an ``(N, k)`` array): pass it back, with
``episode_start`` (bool ``(N,)``) marking the rows to clear, as SB3's ``evaluate_policy`` does; with
``state=None`` the controller uses its own internal memory (cleared where ``episode_start`` is true, or when
the batch size changes). Observations are decoded by name through the task's ``OBS_NAMES``.

- :class:`ThesisDepthControl`: the thesis's DEPTHCONTROL (autodynsc.m), exactly as written.
- :class:`ThesisDepthPitchControl`: the thesis's bang-bang DEPTHPITCHCONTROL, exactly as written.
- :class:`PIDDepth`, :class:`PIDHeading`: tuned cascaded PIDs (the strong baselines).
- :class:`LOSWaypoint`: line-of-sight guidance + the PIDs for ``Autolycus-Waypoint-v1``.
- :class:`RandomPolicy`, :class:`ZeroPolicy`.

The policy registry :data:`POLICIES` maps a name to a factory ``factory(env_id, **kwargs) -> predictor``;
:func:`register_policy` adds names (e.g. ``"ppo"`` from ``autolycus_mj.training``), :func:`get_policy`
resolves them.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from .base import DEG, obs_index
from .depth import DEPTH_OBS_NAMES
from .heading import HEADING_OBS_NAMES

__all__ = [
    "POLICIES",
    "AllocatedPID",
    "PIDDepth",
    "LOSWaypoint",
    "PIDHeading",
    "Predictor",
    "RandomPolicy",
    "ThesisDepthControl",
    "ThesisDepthPitchControl",
    "ZeroPolicy",
    "check_env_id",
    "get_policy",
    "obs_names_for",
    "register_policy",
    "thrust_limits_for",
    "thruster_geometry",
]



def thruster_geometry(vehicle: Any = None) -> tuple[float, float, float, float]:
    """(T_FORCE, X_FORE, X_AFT, Y_P) of a vehicle with the thesis controllers' layout (default: the default vehicle
    file): the rated thrust of its first thruster (N, autodynsc.m Tforce), the lever arms (m) of the fore and aft
    vertical thrusters (x of the third, -x of the fourth) and the horizontal thrusters' |y| offset (the first).

    The controllers below are Autolycus's (thesis chapter 5): thrusters in the order port, stbd (pushing +x, at
    y = -+Y_P), fore, aft (pushing +z); another layout is refused here, naming its thrusters."""
    from autolycus_mj.vehicle import load_vehicle

    veh = load_vehicle() if vehicle is None else vehicle
    th = veh.thrusters
    ok = (len(th) == 4 and all(t.direction == (1.0, 0.0, 0.0) for t in th[:2])
          and all(t.direction == (0.0, 0.0, 1.0) for t in th[2:]) and th[0].position[1] == -th[1].position[1] < 0
          and th[2].position[0] > 0 > th[3].position[0])
    if not ok:
        raise ValueError(
            f"vehicle {veh.name} ({veh.path}): the thesis controllers need 4 thrusters: two horizontal (+x) at "
            f"y = -+y_p, then fore and aft vertical (+z); got {[(t.name, t.position, t.direction) for t in th]}"
        )
    return float(th[0].max_thrust), float(th[2].position[0]), float(-th[3].position[0]), float(-th[0].position[1])


# the default vehicle's (Autolycus: 1.75 N, 0.327 m, 0.510 m, 0.200 m, vehicle file / autosc.m)
T_FORCE, X_FORE, X_AFT, Y_P = thruster_geometry()


class Predictor(Protocol):
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


class _ObsLayout:
    """An observation layout (``obs_names``, ``ix``) and the column lookup that names the layout when it misses."""

    obs_names: tuple[str, ...]
    ix: dict[str, int]

    def col(self, obs: np.ndarray, name: str) -> np.ndarray:
        try:
            return obs[:, self.ix[name]]
        except KeyError:
            raise KeyError(f"{type(self).__name__} needs observation {name!r}; layout: {self.obs_names}") from None


class _Controller(_ObsLayout):
    """Shared batching, state handling and thrust -> action scaling."""

    n_state = 0

    def __init__(self, obs_names: Sequence[str] = DEPTH_OBS_NAMES, *, dt: float = 0.1,
                 max_thrust: float = T_FORCE,
                 thrust_limits: tuple[Sequence[float], Sequence[float]] | None = None) -> None:
        """``thrust_limits``: (forward, reverse) thrust magnitudes (N) at full command per thruster (port, stbd,
        fore, aft), e.g. :func:`thrust_limits_for` of the env; None: ``max_thrust`` both ways (v0)."""
        self.obs_names = tuple(obs_names)
        self.ix = obs_index(self.obs_names)
        self.dt = float(dt)
        self.max_thrust = float(max_thrust)
        if thrust_limits is None:
            fwd, rev = np.full(4, self.max_thrust), np.full(4, self.max_thrust)
        else:
            fwd, rev = (np.asarray(x, dtype=float) for x in thrust_limits)
        for name, arr in (("forward", fwd), ("reverse", rev)):
            if arr.shape != (4,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
                raise ValueError(
                    f"{type(self).__name__}: {name} thrust limits must be 4 positive finite magnitudes in N (port, "
                    f"stbd, fore, aft), got {arr.tolist()}"
                )
        self.thrust_forward, self.thrust_reverse = fwd, rev
        self._memory: np.ndarray | None = None

    def thrust(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(thrust (N, 4) in newtons, new state (N, n_state)) for a batch of observations."""
        raise NotImplementedError

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        obs2 = obs[None, :] if single else obs
        if obs2.ndim != 2 or obs2.shape[1] != len(self.obs_names):
            raise ValueError(f"observation shape {obs.shape} does not match the layout ({len(self.obs_names)},)")
        n = obs2.shape[0]
        internal = state is None
        if internal:
            st = self._memory if self._memory is not None and self._memory.shape[0] == n else None
        else:
            st = np.asarray(state, dtype=float)
            if st.shape != (n, self.n_state):
                st = None
        st = np.zeros((n, self.n_state)) if st is None else st.copy()
        if episode_start is not None:
            st[np.asarray(episode_start, dtype=bool).reshape(n)] = 0.0
        thrust, new_state = self.thrust(obs2, st)
        scale = np.where(thrust >= 0.0, self.thrust_forward, self.thrust_reverse)
        action = np.clip(thrust / scale, -1.0, 1.0).astype(np.float32)
        if internal:
            self._memory = new_state
        out_state = None if self.n_state == 0 else new_state
        return (action[0] if single else action), out_state

    def reset(self) -> None:
        """Forget the internal memory."""
        self._memory = None


class ThesisDepthControl(_Controller):
    """The thesis's DEPTHCONTROL (Tang 1999, Appendix A-2, autodynsc.m), exactly as written:

    - Tport = Tstbd = commanded_speed: the MATLAB puts the speed value (m/s) directly in as thrust (N);
    - depth_cmd = clip(kdp (z_cmd - z), -1, 1) with kdp = 0.1;
    - pitch_cmd = kpp (commanded_pitch - z) + kpd q, kpp = 1, kpd = 100, commanded_pitch = 0 -- the quirk:
      the pitch error uses the depth z, not the pitch theta (``pitch_error = commanded_pitch - z``);
    - Taft = depth_cmd + pitch_cmd, Tfore = depth_cmd - pitch_cmd, each clipped to +-Tforce = 1.75 N.

    z_cmd is the task's target depth (the MATLAB's ``commanded_depth = 10``) and the speed the task's
    commanded speed. In our model (SNAME, + thrust down, pitch moment Taft x_aft - Tfore x_fore) the -z term
    saturates the vertical thrusters in opposition once z exceeds about 2.75 m (Taft = -1.75 N up, Tfore =
    +1.75 N down: a nose-down moment of 1.46 N m, about the restoring moment at 80-90 deg), and the +100 q term
    feeds the pitch rate back with the destabilising sign (q > 0 raises Taft and lowers Tfore: more nose-up
    moment). Measured over 100 episodes from 2-20 m on v0 (1.75 N): the vehicle pitches nose-down and the 60
    deg attitude limit ends every episode after about 11 s. On v1 (the measured 0.75 / 0.60 N) the saturated
    moment is smaller: no episode terminates, but the RMS pitch is 18 deg and 2 of 100 episodes settle
    (RMS error 2.55 m against the PID's 0.97 m). Stateless.
    """

    def __init__(self, obs_names: Sequence[str] = DEPTH_OBS_NAMES, *, kdp: float = 0.1, kpp: float = 1.0,
                 kpd: float = 100.0, commanded_pitch: float = 0.0, t_force: float = T_FORCE, **kw: Any) -> None:
        super().__init__(obs_names, **kw)
        self.kdp, self.kpp, self.kpd = kdp, kpp, kpd
        self.commanded_pitch, self.t_force = commanded_pitch, t_force

    def thrust(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.col(obs, "depth")
        commanded_depth = z + self.col(obs, "depth_error")
        q = self.col(obs, "q")
        commanded_speed = self.col(obs, "target_speed")
        t_port = commanded_speed
        t_stbd = commanded_speed
        depth_error = commanded_depth - z
        depth_cmd = np.clip(depth_error * self.kdp, -1.0, 1.0)
        pitch_error = self.commanded_pitch - z  # sic (autodynsc.m): z, not theta
        pitch_cmd = pitch_error * self.kpp + self.kpd * q
        t_aft = np.clip(depth_cmd + pitch_cmd, -self.t_force, self.t_force)
        t_fore = np.clip(depth_cmd - pitch_cmd, -self.t_force, self.t_force)
        return np.column_stack([t_port, t_stbd, t_fore, t_aft]), state


class ThesisDepthPitchControl(_Controller):
    """The thesis's bang-bang DEPTHPITCHCONTROL (autodynsc.m), exactly as written:

    - Tport = Tstbd = commanded_speed (the speed value used as thrust, as in DEPTHCONTROL);
    - Taft = +Tforce if z < z_cmd - 0.1 m, -Tforce if z > z_cmd + 0.1 m, else 0;
    - Tfore = +Tforce if theta < theta_cmd - 2 deg, -Tforce if theta > theta_cmd + 2 deg, else 0
      (theta_cmd = 0).

    Signs in our model: + vertical thrust pushes down, so the depth rule has the right sign; but a fore thrust
    of +Tforce (down, at the bow) gives a nose-down moment, so the pitch rule pushes the bow further the way it
    is already pitched: it destabilises pitch. Measured: the aft thruster's moment (Taft x_aft) pitches the
    vehicle past the 2 deg band (nose up when it has to descend), the fore thruster then adds to it, and the
    episode ends on the 60 deg attitude limit (99 of 100 depth episodes; the other started inside both bands).
    ``pitch_sign=-1`` gives the sign-corrected variant (not the thesis's). Stateless.
    """

    def __init__(self, obs_names: Sequence[str] = DEPTH_OBS_NAMES, *, depth_tolerance: float = 0.1,
                 pitch_tolerance: float = 2.0 * DEG, commanded_pitch: float = 0.0, t_force: float = T_FORCE,
                 pitch_sign: float = 1.0, **kw: Any) -> None:
        super().__init__(obs_names, **kw)
        self.depth_tolerance, self.pitch_tolerance = depth_tolerance, pitch_tolerance
        self.commanded_pitch, self.t_force, self.pitch_sign = commanded_pitch, t_force, pitch_sign

    def thrust(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = self.col(obs, "depth")
        commanded_depth = z + self.col(obs, "depth_error")
        theta = self.col(obs, "pitch")
        commanded_speed = self.col(obs, "target_speed")
        tf = self.t_force
        too_shallow = z < commanded_depth - self.depth_tolerance
        too_deep = z > commanded_depth + self.depth_tolerance
        t_aft = np.where(too_shallow, tf, np.where(too_deep, -tf, 0.0))
        t_fore = self.pitch_sign * np.where(
            theta < self.commanded_pitch - self.pitch_tolerance,
            tf,
            np.where(theta > self.commanded_pitch + self.pitch_tolerance, -tf, 0.0),
        )
        return np.column_stack([commanded_speed, commanded_speed, t_fore, t_aft]), state


def _pair(limit: float | Sequence[float]) -> tuple[float, float]:
    a = np.broadcast_to(np.asarray(limit, dtype=float), (2,))
    return float(a[0]), float(a[1])


def allocate_vertical(
    z_force: np.ndarray, m_pitch: np.ndarray, t_max: float | Sequence[float],
    t_rev: float | Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Tfore, Taft, z_force used) for a heave force Z = Tfore + Taft and pitch moment M = Taft x_aft - Tfore x_fore.

    ``t_max``: forward (+ = down) limit, one value or (fore, aft); ``t_rev``: reverse magnitude likewise
    (default ``t_max``). Pitch has priority: M is clipped to what the pair can give, then Z to the interval that
    keeps -t_rev <= T <= t_max for both thrusters at that M.
    """
    ff, fa = _pair(t_max)
    rf, ra = _pair(t_max if t_rev is None else t_rev)
    lever = X_FORE + X_AFT
    m = np.clip(m_pitch, -(ra * X_AFT + ff * X_FORE), fa * X_AFT + rf * X_FORE)
    # Taft = (M + x_fore Z) / lever in [-ra, fa]  and  Tfore = (x_aft Z - M) / lever in [-rf, ff]
    lo = np.maximum((-ra * lever - m) / X_FORE, (m - rf * lever) / X_AFT)
    hi = np.minimum((fa * lever - m) / X_FORE, (m + ff * lever) / X_AFT)
    z = np.clip(z_force, lo, hi)
    t_aft = (m + X_FORE * z) / lever
    t_fore = (X_AFT * z - m) / lever
    return t_fore, t_aft, z


def allocate_horizontal(
    x_force: np.ndarray, n_yaw: np.ndarray, t_max: float | Sequence[float],
    t_rev: float | Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Tport, Tstbd, x_force used) for surge X = Tport + Tstbd and yaw moment N = (Tport - Tstbd) y_p.

    ``t_max``: forward limit, one value or (port, stbd); ``t_rev``: reverse magnitude likewise (default
    ``t_max``). Yaw has priority: N is clipped to [-(r_port + f_stbd) y_p, (f_port + r_stbd) y_p], then X to
    keep -t_rev <= T <= t_max for both thrusters.
    """
    fp, fs = _pair(t_max)
    rp, rs = _pair(t_max if t_rev is None else t_rev)
    n = np.clip(n_yaw, -(rp + fs) * Y_P, (fp + rs) * Y_P)
    d = n / Y_P  # Tport - Tstbd
    # Tport = (X + d) / 2 in [-rp, fp], Tstbd = (X - d) / 2 in [-rs, fs]
    lo = np.maximum(-2 * rp - d, -2 * rs + d)
    hi = np.minimum(2 * fp - d, 2 * fs + d)
    x = np.clip(x_force, lo, hi)
    return (x + d) / 2, (x - d) / 2, x


class PIDDepth(_Controller):
    """Cascaded depth + pitch PID with anti-windup and saturation-aware thrust allocation.

    - Depth: a depth-rate reference w_ref = clip(k_z e, +-w_max) (e = target - depth), then the heave force
      Z = Zww_ff w_ref |w_ref| + k_w (w_ref - dz/dt) + I, with the integrator I += k_i e dt, clamped to
      +-i_max and integrating only within |e| < i_window (no wind-up during the transit) and while Z is not
      saturated in the direction of e. The integrator learns the ballast W - B.
    - Pitch: moment M = -k_theta theta - k_q q, allocated with priority over Z (:func:`allocate_vertical`).
    - Speed: X = Xuu_ff u_cmd |u_cmd| + k_u (u_cmd - u) + I_u (anti-windup likewise); yaw-rate damping
      N = -k_r r (the depth task does not ask for a heading), allocated with :func:`allocate_horizontal`.

    The feed-forwards use the thesis's fitted drag (Zww = -250 kg/m, Xuu = -40 kg/m). State: (I, I_u, I_psi).
    """

    n_state = 3

    def __init__(
        self,
        obs_names: Sequence[str] = DEPTH_OBS_NAMES,
        *,
        k_z: float = 0.4,
        w_max: float = 0.1,
        k_w: float = 45.0,
        k_i: float = 0.6,
        i_max: float = 0.6,
        i_window: float = 0.3,
        zww_ff: float = 250.0,
        k_theta: float = 4.0,
        k_q: float = 10.0,
        k_u: float = 15.0,
        k_iu: float = 2.0,
        iu_max: float = 1.0,
        xuu_ff: float = 40.0,
        k_r: float = 3.0,
        **kw: Any,
    ) -> None:
        super().__init__(obs_names, **kw)
        self.k_z, self.w_max, self.k_w, self.zww_ff = k_z, w_max, k_w, zww_ff
        self.k_i, self.i_max, self.i_window = k_i, i_max, i_window
        self.k_theta, self.k_q = k_theta, k_q
        self.k_u, self.k_iu, self.iu_max, self.xuu_ff, self.k_r = k_u, k_iu, iu_max, xuu_ff, k_r

    def vertical(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e = self.col(obs, "depth_error")
        zdot = self.col(obs, "depth_rate")
        theta, q = self.col(obs, "pitch"), self.col(obs, "q")
        w_ref = np.clip(self.k_z * e, -self.w_max, self.w_max)
        integ = state[:, 0]
        z_des = self.zww_ff * w_ref * np.abs(w_ref) + self.k_w * (w_ref - zdot) + integ
        m_des = -self.k_theta * theta - self.k_q * q
        t_fore, t_aft, z_used = allocate_vertical(z_des, m_des, self.thrust_forward[2:], self.thrust_reverse[2:])
        saturated = np.abs(z_used - z_des) > 1e-9
        pushing = np.sign(e) == np.sign(z_des - z_used)  # error asks for more of what is saturated
        grow = ~(saturated & pushing) & (np.abs(e) < self.i_window)
        state[:, 0] = np.where(grow, np.clip(integ + self.k_i * e * self.dt, -self.i_max, self.i_max), integ)
        return t_fore, t_aft

    def speed(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u_cmd = self.col(obs, "target_speed")
        eu = self.col(obs, "speed_error")
        integ = state[:, 1]
        x_des = self.xuu_ff * u_cmd * np.abs(u_cmd) + self.k_u * eu + integ
        return x_des, integ

    def thrust(self, obs: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t_fore, t_aft = self.vertical(obs, state)
        x_des, integ_u = self.speed(obs, state)
        n_des = self.yaw(obs, state)
        t_port, t_stbd, x_used = allocate_horizontal(x_des, n_des, self.thrust_forward[:2], self.thrust_reverse[:2])
        eu = self.col(obs, "speed_error")
        sat = (np.abs(x_used - x_des) > 1e-9) & (np.sign(eu) == np.sign(x_des - x_used))
        state[:, 1] = np.where(sat, integ_u, np.clip(integ_u + self.k_iu * eu * self.dt, -self.iu_max, self.iu_max))
        return np.column_stack([t_port, t_stbd, t_fore, t_aft]), state

    def yaw(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        return -self.k_r * self.col(obs, "r")


class PIDHeading(PIDDepth):
    """:class:`PIDDepth` (depth hold, pitch, speed) plus a cascaded heading loop on differential thrust:

    yaw-rate reference r_ref = clip(k_psi e_psi, +-r_max) with e_psi = atan2(sin e, cos e) (wrap-around safe),
    yaw moment N = Nrr_ff r_ref |r_ref| + k_r (r_ref - r) + I_psi, I_psi += k_ipsi e_psi dt (clamped, only
    within |e_psi| < ipsi_window and while N is not saturated). Yaw has priority over speed in the horizontal
    allocation.
    """

    def __init__(
        self,
        obs_names: Sequence[str] = HEADING_OBS_NAMES,
        *,
        k_psi: float = 0.4,
        r_max: float = 0.09,
        k_r: float = 20.0,
        nrr_ff: float = 55.0,
        k_ipsi: float = 0.1,
        ipsi_max: float = 0.2,
        ipsi_window: float = 5.0 * DEG,
        **kw: Any,
    ) -> None:
        super().__init__(obs_names, k_r=k_r, **kw)
        self.k_psi, self.r_max, self.nrr_ff = k_psi, r_max, nrr_ff
        self.k_ipsi, self.ipsi_max, self.ipsi_window = k_ipsi, ipsi_max, ipsi_window

    def heading_error(self, obs: np.ndarray) -> np.ndarray:
        """wrap(target heading - psi) in rad from the observations."""
        return np.arctan2(self.col(obs, "sin_heading_error"), self.col(obs, "cos_heading_error"))

    def yaw(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        e = self.heading_error(obs)
        r = self.col(obs, "r")
        r_ref = np.clip(self.k_psi * e, -self.r_max, self.r_max)
        integ = state[:, 2]
        n_des = self.nrr_ff * r_ref * np.abs(r_ref) + self.k_r * (r_ref - r) + integ
        (fp, fs), (rp, rs) = self.thrust_forward[:2], self.thrust_reverse[:2]
        n_lim = np.where(n_des >= 0, (fp + rs) * Y_P, (rp + fs) * Y_P)
        hold = ((np.abs(n_des) > n_lim) & (np.sign(e) == np.sign(n_des))) | (np.abs(e) >= self.ipsi_window)
        state[:, 2] = np.where(hold, integ, np.clip(integ + self.k_ipsi * e * self.dt, -self.ipsi_max, self.ipsi_max))
        return n_des


class LOSWaypoint(PIDHeading):
    """Line-of-sight guidance + :class:`PIDHeading` for ``Autolycus-Waypoint-v1``: the desired heading is the
    leg course plus atan(-cross-track error / ``lookahead``) (Fossen's lookahead LOS: steer towards the point
    ``lookahead`` m ahead on the leg); depth, pitch and speed as :class:`PIDDepth`, the depth target being the
    current waypoint's."""

    def __init__(self, obs_names: Sequence[str] | None = None, *, lookahead: float = 2.0, **kw: Any) -> None:
        from .waypoint import WAYPOINT_OBS_NAMES

        super().__init__(WAYPOINT_OBS_NAMES if obs_names is None else obs_names, **kw)
        if not lookahead > 0:
            raise ValueError(f"lookahead must be > 0 m, got {lookahead}")
        self.lookahead = float(lookahead)

    def heading_error(self, obs: np.ndarray) -> np.ndarray:
        course_err = np.arctan2(self.col(obs, "sin_course_error"), self.col(obs, "cos_course_error"))
        e = course_err - np.arctan(self.col(obs, "cross_track_error") / self.lookahead)
        return np.arctan2(np.sin(e), np.cos(e))


class AllocatedPID(_ObsLayout):
    """A classical controller for any thruster layout: PD loops on depth (with an integral and the vehicle file's
    W - B as feed-forward), roll, pitch, heading (the heading tasks; elsewhere yaw rate is damped) and surge speed
    (with the published damping at the target speed as feed-forward) give a generalised force demand
    [X, 0, Z, K, M, N] (SNAME body axes), allocated to the thrusters by the least-squares pseudo-inverse of the
    vehicle's thrust matrix, then turned into normalised actions by each thruster's forward / reverse limit (the
    whole vector scaled down, keeping its direction, when one would exceed 1).

    Loop gains are natural frequencies ``w_*`` (rad/s, critically damped) times the DOF's rigid-body plus added
    inertia, so the same numbers suit vehicles of any size. Registered as ``"allocated-pid"`` (the thesis
    controllers ``pid`` / ``thesis`` are Autolycus's layout only)."""

    n_state = 1  # the depth error's integral

    def __init__(self, vehicle: Any, obs_names: Sequence[str], *, actuation: str = "measured", dt: float = 0.1,
                 w_depth: float = 0.6, w_attitude: float = 2.0, w_heading: float = 0.8, k_speed: float = 1.0,
                 k_integral: float = 0.1) -> None:
        from autolycus_mj.model import build_model, rigid_body, vehicle_bodies
        from autolycus_mj.vehicle import load_vehicle

        veh = vehicle if hasattr(vehicle, "thrust_matrix") else load_vehicle(vehicle)
        self.vehicle = veh
        self.obs_names = tuple(obs_names)
        self.ix = obs_index(self.obs_names)
        self.dt = float(dt)
        self.fwd, self.rev = (np.asarray(a, float) for a in veh.thrust_limits(actuation))
        self.alloc = np.linalg.pinv(veh.thrust_matrix())  # (n_thrusters, 6)
        c = veh.coefficients("final")
        model = build_model(1, veh.model_path, sensors=False, visuals=False, body=veh.body)
        rb = rigid_body(model, vehicle_bodies(model, veh.body)[0])
        m = rb.mass
        inertia = np.diag(rb.inertia)
        self.m_eff = np.array([m - c.Xud, m - c.Yvd, m - c.Zwd, inertia[0] - c.Kpd, inertia[1] - c.Mqd,
                               inertia[2] - c.Nrd])
        self.c, self.ballast = c, float(veh.ballast)
        self.w_depth, self.w_att, self.w_head = float(w_depth), float(w_attitude), float(w_heading)
        self.k_speed, self.k_i = float(k_speed), float(k_integral)
        self.heading = "sin_heading_error" in self.ix
        self._memory: np.ndarray | None = None

    def wrench(self, obs: np.ndarray, integral: np.ndarray) -> np.ndarray:
        """The generalised force demand (N, 6) for a batch of observations."""
        me, c = self.m_eff, self.c
        u, target_u = self.col(obs, "u"), self.col(obs, "target_speed")
        e_z, w_z = self.col(obs, "depth_error"), self.col(obs, "depth_rate")
        tau = np.zeros((obs.shape[0], 6))
        tau[:, 0] = me[0] * self.k_speed * (target_u - u) - (c.Xu * target_u + c.Xuu * target_u * np.abs(target_u))
        wd = self.w_depth
        tau[:, 2] = me[2] * (wd * wd * (e_z + self.k_i * integral) - 2 * wd * w_z) - self.ballast
        wa = self.w_att
        tau[:, 3] = me[3] * (-wa * wa * self.col(obs, "roll") - 2 * wa * self.col(obs, "p"))
        tau[:, 4] = me[4] * (-wa * wa * self.col(obs, "pitch") - 2 * wa * self.col(obs, "q"))
        wh, r = self.w_head, self.col(obs, "r")
        if self.heading:
            e_psi = np.arctan2(self.col(obs, "sin_heading_error"), self.col(obs, "cos_heading_error"))
            tau[:, 5] = me[5] * (wh * wh * e_psi - 2 * wh * r)
        else:
            tau[:, 5] = me[5] * (-2 * wh * r)
        return tau

    def actions(self, tau: np.ndarray) -> np.ndarray:
        """Normalised actions (N, n_thrusters) for force demands ``tau`` (N, 6)."""
        t = tau @ self.alloc.T
        a = np.where(t >= 0, t / self.fwd, t / self.rev)
        peak = np.max(np.abs(a), axis=1, keepdims=True)
        return a / np.maximum(peak, 1.0)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=float)
        single = obs.ndim == 1
        obs2 = obs[None, :] if single else obs
        if obs2.ndim != 2 or obs2.shape[1] != len(self.obs_names):
            raise ValueError(f"{type(self).__name__}: observation shape {obs.shape} does not match the layout "
                             f"({len(self.obs_names)},): {self.obs_names}")
        n = obs2.shape[0]
        if state is None:
            state = self._memory if self._memory is not None and self._memory.shape[0] == n else np.zeros((n, 1))
        state = np.array(state, dtype=float).reshape(n, 1)
        if episode_start is not None:
            state[np.asarray(episode_start, bool).reshape(n)] = 0.0
        integral = np.clip(state[:, 0] + self.dt * self.col(obs2, "depth_error"), -5.0, 5.0)
        act = self.actions(self.wrench(obs2, integral)).astype(np.float32)
        new_state = integral[:, None]
        self._memory = new_state
        return (act[0] if single else act), (new_state[0] if single else new_state)


def _n_actions(vehicle: Any) -> int:
    if vehicle is None:
        from autolycus_mj.vehicle import THRUSTER_NAMES

        return len(THRUSTER_NAMES)
    if not hasattr(vehicle, "thrusters"):
        from autolycus_mj.vehicle import load_vehicle

        vehicle = load_vehicle(vehicle)
    return len(vehicle.thrusters)


class RandomPolicy:
    """Uniformly random actions in [-1, 1] from its own seeded generator (``n_actions``: the vehicle's thrusters,
    default the default vehicle's)."""

    def __init__(self, seed: int | None = None, n_actions: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.n_actions = _n_actions(None) if n_actions is None else int(n_actions)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        k = self.n_actions
        shape = (k,) if obs.ndim == 1 else (obs.shape[0], k)
        return self.rng.uniform(-1.0, 1.0, size=shape).astype(np.float32), None


class ZeroPolicy:
    """All thrusters off (``n_actions`` as :class:`RandomPolicy`)."""

    def __init__(self, n_actions: int | None = None) -> None:
        self.n_actions = _n_actions(None) if n_actions is None else int(n_actions)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        k = self.n_actions
        shape = (k,) if obs.ndim == 1 else (obs.shape[0], k)
        return np.zeros(shape, dtype=np.float32), None


# ---------------------------------------------------------------------- registry
def check_env_id(env_id: str) -> str:
    """``env_id`` if Gymnasium knows it (the Autolycus tasks are registered first), else ValueError naming it,
    the closest registered id and the Autolycus task ids. The one check of an env id (training's config, the
    CLI and the vector-env factory call it)."""
    import gymnasium

    from . import register_envs

    register_envs()
    ids = list(gymnasium.registry)
    if env_id in ids:
        return env_id
    autolycus = [i for i in ids if i.startswith("Autolycus")]
    close = difflib.get_close_matches(env_id, autolycus, n=1, cutoff=0.3) or difflib.get_close_matches(
        env_id, ids, n=1, cutoff=0.6
    )
    hint = f"; did you mean {close[0]!r}?" if close else ""
    listed = f" (Autolycus tasks: {', '.join(sorted(autolycus))})" if autolycus else ""
    raise ValueError(f"unknown env id {env_id!r}{hint}{listed}")


def obs_names_for(env_id: str) -> tuple[str, ...]:
    """The observation layout of a task (``OBS_NAMES`` of its env class)."""
    import gymnasium
    from gymnasium.envs.registration import load_env_creator

    check_env_id(env_id)
    ep = gymnasium.spec(env_id).entry_point
    cls = load_env_creator(ep) if isinstance(ep, str) else ep
    names = getattr(cls, "OBS_NAMES", None)
    if names is None:
        raise ValueError(f"{env_id} is not an Autolycus task (its env class has no OBS_NAMES)")
    return tuple(names)


def _is_heading(env_id: str) -> bool:
    return "sin_heading_error" in obs_names_for(env_id)


def thrust_limits_for(
    env_id: str, *, actuation: str | None = None, vehicle: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """(forward, reverse) thrust magnitudes (N, port stbd fore aft) of the env ``env_id`` at full command.

    ``actuation`` defaults to the one registered for ``env_id`` (v1: ``"measured"``, v0: ``"symmetric"``), and
    ``vehicle`` to the default vehicle file; pass the env's own when it was made with other ``actuation`` /
    ``vehicle`` keyword arguments.
    """
    import gymnasium

    from autolycus_mj.vehicle import load_vehicle

    check_env_id(env_id)
    if actuation is None:
        actuation = str(gymnasium.spec(env_id).kwargs.get("actuation", "symmetric"))
    veh = load_vehicle() if vehicle is None else vehicle
    return veh.thrust_limits(actuation)


def _with_limits(env_id: str, kw: dict[str, Any]) -> dict[str, Any]:
    """``kw`` with the env's thrust limits (of ``vehicle=``, a Vehicle or NAME | PATH, default the default file)."""
    kw = dict(kw)
    vehicle = kw.pop("vehicle", None)
    if "thrust_limits" not in kw:
        if vehicle is not None and not hasattr(vehicle, "thrust_limits"):
            from autolycus_mj.vehicle import load_vehicle

            vehicle = load_vehicle(vehicle)
        kw["thrust_limits"] = thrust_limits_for(env_id, vehicle=vehicle)
    if vehicle is not None and hasattr(vehicle, "thrusters"):
        thruster_geometry(vehicle)  # the thesis controllers' layout, or a refusal naming the vehicle's thrusters
    return kw


def _pid(env_id: str, **kw: Any) -> Predictor:
    names = obs_names_for(env_id)
    kw = _with_limits(env_id, kw)
    if "cross_track_error" in names:
        return LOSWaypoint(names, **kw)
    return PIDHeading(names, **kw) if _is_heading(env_id) else PIDDepth(names, **kw)


def _allocated(env_id: str, vehicle: Any = None, actuation: str | None = None, **kw: Any) -> Predictor:
    import gymnasium

    from autolycus_mj.vehicle import load_vehicle

    from .base import vehicle_obs_names

    veh = load_vehicle(vehicle) if not hasattr(vehicle, "thrust_matrix") else vehicle
    if actuation is None:
        actuation = str(gymnasium.spec(env_id).kwargs.get("actuation", "symmetric"))
    names = vehicle_obs_names(obs_names_for(env_id), veh.thruster_names)
    return AllocatedPID(veh, names, actuation=actuation, **kw)


PolicyFactory = Callable[..., Predictor]

POLICIES: dict[str, PolicyFactory] = {
    "pid": _pid,
    "los": _pid,  # on Autolycus-Waypoint-v1: line-of-sight guidance + PID (the same as "pid" there)
    "thesis": lambda env_id, **kw: ThesisDepthControl(obs_names_for(env_id), **_with_limits(env_id, kw)),
    "thesis-bangbang": lambda env_id, **kw: ThesisDepthPitchControl(obs_names_for(env_id), **_with_limits(env_id, kw)),
    "random": lambda env_id, seed=None, vehicle=None, **kw: RandomPolicy(seed, _n_actions(vehicle)),
    "zero": lambda env_id, vehicle=None, **kw: ZeroPolicy(_n_actions(vehicle)),
    "allocated-pid": lambda env_id, **kw: _allocated(env_id, **kw),
}


def register_policy(name: str, factory: PolicyFactory, *, overwrite: bool = False) -> None:
    """Add ``name`` -> ``factory(env_id, **kwargs) -> predictor`` to :data:`POLICIES`."""
    if not name or not isinstance(name, str):
        raise ValueError(f"policy name must be a non-empty string, got {name!r}")
    if name in POLICIES and not overwrite:
        raise ValueError(f"policy {name!r} is already registered (pass overwrite=True to replace it)")
    POLICIES[name] = factory


def get_policy(name: str, env_id: str, **kwargs: Any) -> Predictor:
    """The predictor registered as ``name`` for ``env_id`` (unknown names: ValueError listing the known)."""
    if name not in POLICIES:
        close = difflib.get_close_matches(name, list(POLICIES), n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown policy {name!r}{hint}; known policies: {', '.join(sorted(POLICIES))}")
    check_env_id(env_id)
    return POLICIES[name](env_id, **kwargs)

