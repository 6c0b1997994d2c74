"""Physics tests of the simulator: signs, steady states, energy, symmetry, exact added mass, stability, warnings.

Every test compares the MuJoCo simulation with something independent of it (a closed-form value, a mirror
run, a scipy integration of the thesis's coupled equations, the MuJoCo rotation matrix) so that each can fail.
"""

from __future__ import annotations

import inspect
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.stats import qmc

from autolycus_mj import SimulationDiverged, Simulator, frames, load_vehicle
from autolycus_mj.hydrodynamics import HydroParams, generalized_forces, kinetic_energy
from autolycus_mj.maneuvers import MANEUVERS
from autolycus_mj.model import default_model_path
from autolycus_mj.rollout import ThrustSchedule, run
from autolycus_mj.simulator import MAX_TIMESTEP
from autolycus_mj.vehicle import default_vehicle_path

NAMES = ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi")


def _backends() -> list[dict]:
    """Simulator keyword sets covering every fluid-force backend this build has (numpy reference, C kernel)."""
    if "backend" not in inspect.signature(Simulator).parameters:
        return [{}]
    from autolycus_mj import kernel

    return [{"backend": "numpy"}] + ([{"backend": "c"}] if kernel.available() else [])


BACKENDS = _backends()
BACKEND_IDS = [kw.get("backend", "default") for kw in BACKENDS]


def _state(sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
    eta, nu = sim.state()
    return eta[0], nu[0]


def _run_constant(thrust, duration, *, ballast=0.0, eta0=None, nu0=None, dt=None, coefficients="final", **kw):
    sim = Simulator(ballast=ballast, dt=dt, coefficients=coefficients, **kw)
    return run(sim, ThrustSchedule.constant(thrust), duration, eta0=eta0, nu0=nu0)


# ------------------------------------------------------------------------------------------ sign conventions
def test_positive_vertical_thrust_takes_the_vehicle_deeper():
    rec = _run_constant([0, 0, 0.75, 0.6], 10.0, eta0=np.array([0, 0, 1.0, 0, 0, 0]))
    assert rec["z"][-1] > 1.0 + 0.2  # ~0.07 m/s for most of 10 s
    assert rec["w"][-1] > 0.05


def test_starboard_thruster_alone_turns_to_port():
    rec = _run_constant([0, 1.75, 0, 0], 10.0)
    assert rec["r"][-1] < -0.05  # rad/s, about -5.5 deg/s
    assert rec["psi"][-1] < -0.3
    assert np.all(np.diff(rec["psi"][1:]) < 0)


def test_positive_pitch_points_the_bow_up():
    sim = Simulator()
    sim.reset(np.array([0, 0, 1.0, 0, 0.1, 0]))
    bid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "autolycus")
    bow_world_mj = sim.data.xmat[bid].reshape(3, 3)[:, 0]  # body x axis in MuJoCo's z-up world
    assert bow_world_mj[2] == pytest.approx(math.sin(0.1), rel=1e-9)  # up
    _, _, r_s = frames.mujoco_to_sname(sim.data.qpos, sim.data.qvel)
    assert r_s[2, 0] == pytest.approx(-math.sin(0.1), rel=1e-9)  # earth z (down) component of the bow < 0


def test_aft_vertical_thrust_pitches_nose_up():
    sim = Simulator()
    p = sim.params
    assert p.thrust_matrix[0, 3] == 0.0 and p.thrust_matrix[2, 3] == 1.0  # aft thruster: pure heave force
    assert p.thrust_matrix[4, 3] == pytest.approx(0.510)  # M = Taft * xpaft
    rec = _run_constant([0, 0, 0, 0.6], 3.0)
    assert rec["q"][-1] > 0
    assert rec["theta"][-1] > math.radians(0.5)


# ------------------------------------------------------------------------------------------ steady states
def test_terminal_surge_speed_final_set():
    c = load_vehicle().coefficients("final")
    rec = _run_constant([1.75, 1.75, 0, 0], 60.0, eta0=np.zeros(6))
    expected = math.sqrt(3.5 / abs(c.Xuu))
    late = rec["u"][rec.t >= 40]
    assert np.ptp(late) < 1e-3 * expected  # steady
    assert late.mean() == pytest.approx(expected, rel=5e-3)


def _symmetrised_vehicle(tmp_path: Path):
    """Autolycus with its CG at the origin and the horizontal thrust on the centre line (surge decouples)."""
    xml = default_model_path().read_text()
    xml, n = re.subn(r'<inertial pos="[^"]*" mass="([^"]*)" fullinertia="([^ ]*) ([^ ]*) ([^ ]*) [^"]*"/>',
                     r'<inertial pos="0 0 0" mass="\1" diaginertia="\2 \3 \4"/>', xml)
    assert n == 1
    model = tmp_path / "symmetric.xml"
    model.write_text(xml)
    toml = default_vehicle_path().read_text().replace("-0.200, -0.002]", "-0.200, 0.0]").replace(
        "0.200, -0.002]", "0.200, 0.0]")
    components = default_vehicle_path().parent / "autolycus-components.csv"
    (tmp_path / "autolycus-components.csv").write_text(components.read_text())
    vfile = tmp_path / "autolycus.toml"
    vfile.write_text(toml)
    vehicle = load_vehicle(vfile)
    assert all(t.position[2] == 0.0 for t in vehicle.thrusters)
    return vehicle, model


def test_terminal_surge_speed_strip_set(tmp_path):
    # The strip-theory set is violently pitch-unstable in surge on the real Autolycus (thesis Fig. 5-3: "a highly
    # unstable pitch motion"): checked here, then the surge equation is checked on a symmetrised vehicle where
    # nothing excites pitch or yaw, so the terminal speed is sqrt(T / |Xuu|) = 1.19 m/s.
    real = _run_constant([1.75, 1.75, 0, 0], 60.0, coefficients="strip", eta0=np.zeros(6))
    assert np.max(np.abs(real["theta"])) > math.radians(10)

    c = load_vehicle().coefficients("strip")
    vehicle, model = _symmetrised_vehicle(tmp_path)
    sim = Simulator(vehicle, coefficients="strip", model_path=str(model))
    assert np.allclose(sim.rigid.r_g, 0.0)
    rec = run(sim, ThrustSchedule.constant([1.75, 1.75, 0, 0]), 60.0, eta0=np.zeros(6))
    expected = math.sqrt(3.5 / abs(c.Xuu))
    assert expected > 1.1
    late = rec["u"][rec.t >= 45]
    assert np.ptp(late) < 1e-3 * expected
    assert late.mean() == pytest.approx(expected, rel=5e-3)
    assert np.max(np.abs(rec["theta"])) < 1e-9


def test_neutral_vehicle_at_rest_stays_at_rest():
    eta0 = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    rec = _run_constant([0, 0, 0, 0], 60.0, eta0=eta0)
    for i, k in enumerate(("x", "y", "z")):
        assert np.max(np.abs(rec[k] - eta0[i])) < 1e-9, k
    for k in ("phi", "theta", "psi"):
        assert np.max(np.abs(rec[k])) < 1e-9, k


# ------------------------------------------------------------------------------------------ energy
@pytest.mark.parametrize("backend", BACKENDS, ids=BACKEND_IDS)
@pytest.mark.parametrize("seed", [0, 1])
def test_mechanical_energy_never_increases_without_thrust(seed, backend):
    # E = rigid + added-mass kinetic energy - W z_G + B z_B (earth z down). In continuous time dE/dt is the
    # damping power, <= 0 for the final set (the cross terms Nvv v|v| r and Mww w|w| q are dominated by the
    # Yvv, Nrr, Zww, Mqq cubes); the Coriolis/Munk terms do no work. MuJoCo's semi-implicit Euler at
    # dt = 0.01 s keeps that step by step here (the per-step loss is >= 5e-6 J even at 30 s), so only a
    # round-off allowance of 1e-12 J is given.
    rng = np.random.default_rng(seed)
    sim = Simulator(**backend)
    p = sim.params
    assert p.buoyancy[0] == p.weight  # neutral
    r_b = np.array([sim.rigid.r_g[0], 0.0, 0.0])  # CB under the CG (even trim), on the axis
    assert np.allclose(p.r_b, r_b)
    eta0 = np.r_[0.0, 0.0, 2.0, rng.uniform(-0.5, 0.5, 3)]
    nu0 = np.r_[rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.5, 0.5, 3)]
    sim.reset(eta0, nu0)

    def energy() -> float:
        eta, nu = sim.state()
        r = frames.euler_to_matrix(*eta[0, 3:6])
        z_g = eta[0, 2] + (r @ sim.rigid.r_g)[2]
        z_b = eta[0, 2] + (r @ r_b)[2]
        return float(kinetic_energy(p, nu)[0] - p.weight * z_g + p.buoyancy[0] * z_b)

    e = [energy()]
    for _ in range(3000):
        sim.step()
        e.append(energy())
    de = np.diff(e)
    assert de.max() <= 1e-12, f"energy rose by {de.max():.3g} J at step {int(de.argmax())}"
    assert e[-1] < e[0] - 0.05  # it really dissipates


# ------------------------------------------------------------------------------------------ symmetry
@pytest.mark.parametrize("backend", BACKENDS, ids=BACKEND_IDS)
def test_mirrored_thrust_gives_mirrored_trajectory(backend):
    a = _run_constant([1.2, 0.4, 0.3, -0.2], 40.0, eta0=np.zeros(6), **backend)
    b = _run_constant([0.4, 1.2, 0.3, -0.2], 40.0, eta0=np.zeros(6), **backend)
    assert np.max(np.abs(a["r"])) > 0.02  # it does turn
    for k in ("y", "v", "p", "r", "phi", "psi"):
        np.testing.assert_allclose(b[k], -a[k], atol=1e-9, err_msg=k)
    for k in ("u", "w", "q", "x", "z", "theta"):
        np.testing.assert_allclose(b[k], a[k], atol=1e-9, err_msg=k)


# ------------------------------------------------------------------------------------------ exact added mass
def _body_acceleration(sim: Simulator) -> np.ndarray:
    """nu_dot (SNAME body frame) from MuJoCo's qacc: v_dot = R^T a_world - omega x v."""
    _, nu, r_s = frames.mujoco_to_sname(sim.data.qpos, sim.data.qvel)
    a_world_s = frames.F @ sim.data.qacc[0:3]
    omega_dot_s = frames.F @ sim.data.qacc[3:6]
    v_dot = r_s.T @ a_world_s - np.cross(nu[3:6], nu[0:3])
    return np.r_[v_dot, omega_dot_s]


@pytest.mark.parametrize("backend", BACKENDS, ids=BACKEND_IDS)
def test_mujoco_acceleration_equals_coupled_solution(backend):
    rng = np.random.default_rng(7)
    for coeffs in ("final", "strip"):
        sim = Simulator(coefficients=coeffs, ballast=0.3, **backend)
        m_tot = sim.params.m_rb + sim.params.m_a[0]
        for _ in range(20):
            eta = np.r_[rng.uniform(-1, 1, 2), rng.uniform(0.5, 3), rng.uniform(-0.6, 0.6, 3)]
            nu = np.r_[rng.uniform(-0.4, 0.4, 3), rng.uniform(-0.5, 0.5, 3)]
            sim.reset(eta, nu)
            sim.thrust = rng.uniform(-1.75, 1.75, (1, 4))
            tau_other, nu_dot, qfrc = sim.forces()
            sim.data.qfrc_applied[:] = qfrc.ravel()
            mujoco.mj_forward(sim.model, sim.data)
            got = _body_acceleration(sim)
            want = np.linalg.solve(m_tot, tau_other[0])
            np.testing.assert_allclose(nu_dot[0], want, atol=1e-12)
            np.testing.assert_allclose(got, want, atol=1e-9, rtol=0)


def _reference(sim: Simulator, thrust, duration: float, record_dt: float = 0.1):
    """Independent integration (DOP853) of (M_RB + M_A) nu_dot = tau_other with Euler-angle kinematics."""
    th = np.asarray(thrust, float)[None]

    def f(t, y):
        eta, nu = y[:6], y[6:]
        r = frames.euler_to_matrix(eta[3], eta[4], eta[5])
        tau, _ = generalized_forces(sim.params, nu[None], r[None], np.array([eta[2]]), th)
        nu_dot = np.linalg.solve(sim.params.m_rb + sim.params.m_a[0], tau[0])
        phi, theta = eta[3], eta[4]
        p, q, rr = nu[3:]
        euler_dot = [p + math.sin(phi) * math.tan(theta) * q + math.cos(phi) * math.tan(theta) * rr,
                     math.cos(phi) * q - math.sin(phi) * rr,
                     (math.sin(phi) * q + math.cos(phi) * rr) / math.cos(theta)]
        return np.r_[r @ nu[:3], euler_dot, nu_dot]

    ts = np.arange(0.0, duration + 1e-9, record_dt)
    sol = solve_ivp(f, (0.0, duration), np.zeros(12), t_eval=ts, method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success
    out = {k: sol.y[6 + i] for i, k in enumerate(NAMES[:6])}
    out.update({k: sol.y[i] for i, k in enumerate(NAMES[6:])})
    return out


@pytest.mark.parametrize("name", list(MANEUVERS))
def test_simulation_matches_independent_integration(name):
    # (default backend; the numpy backend's accelerations are checked exactly in the test above)
    # Fact sheet: semi-implicit Euler stays within about 1 % of each channel's range at dt = 0.01 s and about
    # 0.2 % at 0.002 s. Measured over 60 s: the well-damped channels are within 0.5 % / 0.1 %; the worst are the
    # lightly damped oscillations, whose phase error grows linearly in time: heave/pitch in surge (27 s pitch
    # mode) 1.54 % / 0.31 %, roll rate in the turns 1.08 % / 0.21 % (about twice that over 120 s). Hence 2 % and
    # 0.4 % here, plus a first-order convergence check. Channels that stay ~0 by symmetry get 1e-9 absolute.
    m = MANEUVERS[name]
    duration = 60.0
    worst = {}
    for dt, tol in ((0.01, 0.02), (0.002, 0.004)):
        sim = Simulator(ballast=m.ballast, dt=dt)
        rec = run(sim, ThrustSchedule.constant(m.thrust), duration, eta0=np.zeros(6))
        ref = _reference(sim, m.thrust, duration)
        assert len(ref["u"]) == len(rec)
        errs = {}
        for k in NAMES:
            got = np.unwrap(rec[k]) if k == "psi" else rec[k]
            err = float(np.max(np.abs(got - ref[k])))
            span = float(np.ptp(ref[k]))
            assert err <= tol * span + 1e-9, f"{name} dt={dt} {k}: error {err:.3g}, range {span:.3g}"
            errs[k] = err / span if span > 1e-6 else 0.0
        worst[dt] = max(errs.values())
    if worst[0.002] > 0:
        assert 3.0 < worst[0.01] / worst[0.002] < 7.0  # first-order convergence (ratio 5 expected)


# ------------------------------------------------------------------------------------------ stability
def _heavy_added_mass(sim: Simulator):
    c = sim.vehicle.coefficients("final")
    m, inertia = sim.rigid.mass, np.diag(sim.rigid.inertia)
    return c.replace(Xud=-10 * m, Yvd=-10 * m, Zwd=-10 * m, Kpd=-10 * inertia[0], Mqd=-10 * inertia[1],
                     Nrd=-10 * inertia[2])


def _random_thrust(seed: int, n: int, hold: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.75, 1.75, (n // hold + 1, 4)), hold, axis=0)[:n]


def _naive_lagged_added_mass(params: HydroParams, thrust: np.ndarray, dt: float) -> np.ndarray:
    """The scheme the simulator must NOT use: apply -M_A times the previous step's acceleration, integrate
    M_RB nu_dot = tau_other - M_A nu_dot_prev with semi-implicit Euler. Returns |nu| per step."""
    eta, nu, acc = np.array([0, 0, 1.0, 0, 0, 0]), np.zeros(6), np.zeros(6)
    m_rb, m_a = params.m_rb, params.m_a[0]
    speeds = []
    with np.errstate(all="ignore"):
        for th in thrust:
            r = frames.euler_to_matrix(*eta[3:6])
            tau, _ = generalized_forces(params, nu[None], r[None], np.array([eta[2]]), th[None])
            acc = np.linalg.solve(m_rb, tau[0] - m_a @ acc)
            nu = nu + dt * acc
            phi, theta = eta[3], eta[4]
            t_ang = np.array([[1, math.sin(phi) * math.tan(theta), math.cos(phi) * math.tan(theta)],
                              [0, math.cos(phi), -math.sin(phi)],
                              [0, math.sin(phi) / math.cos(theta), math.cos(phi) / math.cos(theta)]])
            eta = eta + dt * np.r_[r @ nu[:3], t_ang @ nu[3:]]
            speeds.append(float(np.max(np.abs(nu))))
            if not np.isfinite(speeds[-1]) or speeds[-1] > 1e6:
                break
    return np.array(speeds)


def test_stable_with_added_mass_ten_times_rigid_at_max_timestep():
    dt = MAX_TIMESTEP
    base = Simulator(dt=dt)
    heavy = _heavy_added_mass(base)
    sim = Simulator(coefficients=heavy, dt=dt)
    assert np.all(np.diag(sim.params.m_a[0]) >= 10 * np.diag(sim.params.m_rb) - 1e-9)
    n = int(60.0 / dt)
    thrust = _random_thrust(3, n, hold=int(2.0 / dt))
    sim.reset()
    speeds = []
    for th in thrust:
        sim.set_command(th)
        sim.step()
        speeds.append(np.max(np.abs(sim.state()[1])))
    eta, nu = sim.state()
    assert np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))
    assert max(speeds) < 1.0  # m/s or rad/s: bounded (heavier than the real vehicle, so slower)

    # Contrast: the lagged "minus M_A times last step's acceleration" scheme with the same equations blows up
    # (its acceleration iteration has gain -M_RB^-1 M_A = -10 per step), so the check above would catch it.
    naive = _naive_lagged_added_mass(sim.params, thrust, dt)
    assert not np.isfinite(naive[-1]) or naive[-1] > 1e6
    assert len(naive) < 200


# ------------------------------------------------------------------------------------------ warnings, divergence
def test_no_mujoco_warnings_under_quasi_random_thrust():
    sim = Simulator()
    halton = qmc.Halton(d=4, seed=11).random(250)
    thrust = np.repeat(qmc.scale(halton, -1.75 * np.ones(4), 1.75 * np.ones(4)), 10, axis=0)  # 2500 steps
    sim.reset()
    for th in thrust:
        sim.set_command(th)
        sim.step()
    assert len(sim.data.warning) == int(mujoco.mjtWarning.mjNWARNING)
    assert [w.number for w in sim.data.warning] == [0] * len(sim.data.warning)
    assert np.all(np.isfinite(sim.data.qvel))


def test_divergence_raises_with_time_and_state():
    sim = Simulator(dt=0.05)
    sim.reset(None, np.array([40.0, 0, 0, 0, 0, 0]))  # absurd: quadratic drag overshoots at this step
    with pytest.raises(SimulationDiverged) as info:
        sim.step(100)
    msg = str(info.value)
    assert "t =" in msg and "eta" in msg and "nu" in msg
    assert info.value.t > 0 and info.value.eta.shape == (6,)
    # run() never turns that into a recording full of NaN: it raises
    with pytest.raises(SimulationDiverged):
        run(sim, ThrustSchedule.constant([0, 0, 0, 0]), 10.0, nu0=np.array([40.0, 0, 0, 0, 0, 0]))


def test_recordings_are_finite_under_random_thrust():
    sim = Simulator(dt=MAX_TIMESTEP)
    times = np.arange(0.0, 60.0, 3.0)
    rng = np.random.default_rng(5)
    rec = run(sim, ThrustSchedule(times, rng.uniform(-1.75, 1.75, (len(times), 4))), 60.0)
    for k in NAMES:
        assert np.all(np.isfinite(rec[k])), k
