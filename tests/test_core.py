"""Frames, effects, recordings and schedules: the small pure pieces of the physics core."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from autolycus_mj import Effects, Simulator, frames
from autolycus_mj.effects import EffectArrays, ThrusterState, thruster_step
from autolycus_mj.recording import COLUMNS, Recording, RecordingError, read_recording
from autolycus_mj.rollout import ThrustSchedule, run

rng = np.random.default_rng(0)


def random_eta_nu(n: int) -> tuple[np.ndarray, np.ndarray]:
    eta = np.column_stack(
        [rng.normal(size=(n, 3)), rng.uniform(-1, 1, n), rng.uniform(-1.2, 1.2, n), rng.uniform(-3, 3, n)]
    )
    return eta, rng.normal(scale=0.3, size=(n, 6))


def test_frame_round_trip() -> None:
    eta, nu = random_eta_nu(50)
    qpos, qvel = frames.sname_to_mujoco(eta, nu)
    eta2, nu2, r = frames.mujoco_to_sname(qpos, qvel)
    np.testing.assert_allclose(eta2[:, :3], eta[:, :3], atol=1e-12)
    np.testing.assert_allclose(frames.wrap_angle(eta2[:, 3:] - eta[:, 3:]), 0, atol=1e-9)
    np.testing.assert_allclose(nu2, nu, atol=1e-12)
    np.testing.assert_allclose(r, frames.euler_to_matrix(eta[:, 3], eta[:, 4], eta[:, 5]), atol=1e-12)


def test_depth_is_minus_mujoco_height_and_nose_up_is_positive_pitch() -> None:
    qpos, _ = frames.sname_to_mujoco(np.array([1.0, 2.0, 5.0, 0.0, 0.2, 0.0]), np.zeros(6))
    assert qpos[2] == pytest.approx(-5.0)  # 5 m deep = 5 m below MuJoCo's z = 0
    assert qpos[1] == pytest.approx(-2.0)  # east = MuJoCo -y
    # nose-up pitch: the bow (body +x) points up, i.e. MuJoCo world +z
    r_mj = frames.quat_to_matrix(qpos[3:7])
    assert (r_mj @ np.array([1.0, 0, 0]))[2] > 0.19


def test_body_wrench_matches_mujoco_apply_ft() -> None:
    sim = Simulator()
    eta, nu = random_eta_nu(1)
    sim.reset(eta[0], nu[0])
    qpos = sim.data.qpos.reshape(1, 7)
    _, _, r_s = frames.mujoco_to_sname(qpos, sim.data.qvel.reshape(1, 6))
    tau = rng.normal(size=(1, 6))
    ours = frames.body_wrench_to_qfrc(r_s, tau)[0]
    r_mj = sim.data.xmat[1].reshape(3, 3)
    f_world = r_mj @ (frames.F @ tau[0, :3])
    t_world = r_mj @ (frames.F @ tau[0, 3:])
    theirs = np.zeros(6)
    mujoco.mj_applyFT(sim.model, sim.data, f_world, t_world, sim.data.xpos[1], 1, theirs)
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_effects_reject_unknown_names_and_parameters() -> None:
    with pytest.raises(KeyError, match="unknown effect 'buoyancy'"):
        Effects.from_dict({"buoyancy": {"dB": 1.0}})
    with pytest.raises(KeyError, match="unknown parameter"):
        Effects.from_dict({"thruster_lag": {"tau_s": 1.0}})
    with pytest.raises(ValueError, match="tau"):
        Effects.from_dict({"thruster_lag": {"tau": -1.0}})
    with pytest.raises(ValueError, match="linear_damping"):
        Effects.from_dict({"linear_damping": {"Xu": 5.0}})


def test_thruster_lag_deadtime_gain_reverse() -> None:
    dt = 0.01
    eff = EffectArrays.build(
        Effects.from_dict(
            {
                "thruster_lag": {"tau": 0.5},
                "thruster_deadtime": {"delay": 0.2},
                "reverse_thrust_loss": {"eta": 0.6},
                "thrust_gain": {"gain_stbd": 0.8},
            }
        ),
        1,
    )
    st = ThrusterState.initial(eff, 1, dt)
    cmd = np.array([[1.0, 1.0, -1.0, 0.0]])
    out = []
    for _ in range(800):
        out.append(thruster_step(eff, st, cmd, dt).copy())
    out = np.array(out)[:, 0]
    # dead time: nothing for the first 20 steps (0.2 s)
    assert np.all(out[:20] == 0)
    assert np.all(out[20, :3] != 0)
    # lag: 63 % of the final value one time constant after the dead time
    k = 20 + 50
    assert out[k, 0] == pytest.approx(1 - math.exp(-51 * dt / 0.5), rel=1e-6)
    # steady state: gain on stbd, reverse loss on fore
    np.testing.assert_allclose(out[-1], [1.0, 0.8, -0.6, 0.0], atol=1e-3)


def test_current_carries_a_passive_vehicle() -> None:
    sim = Simulator(effects=Effects.from_dict({"current": {"vx": 0.1, "vy": -0.05}}))
    deficits = []
    for _ in range(2):
        sim.step(3000)
        _, nu = sim.state()
        _, _, r = frames.mujoco_to_sname(sim.data.qpos.reshape(1, 7), sim.data.qvel.reshape(1, 6))
        deficits.append(np.array([0.1, -0.05]) - (r[0] @ nu[0, :3])[:2])
    # the water drags the vehicle along; with quadratic damping only, the relative speed decays like 1/t:
    # surge (m - Xud) du/dt = Xuu u|u| gives u(60 s) = 1 / (1/0.1 + 40/25.3 * 60) = 0.0095 m/s
    assert np.all(np.abs(deficits[1]) < np.abs(deficits[0]))
    assert 0 < deficits[1][0] < 0.0095
    assert abs(deficits[1][1]) < 0.005


def test_buoyancy_depth_makes_the_vehicle_sink_below_z0() -> None:
    eff = Effects.from_dict({"buoyancy_depth": {"dB_dz": 0.3, "z0": 1.5}})
    sim = Simulator(effects=eff)
    sim.reset(np.array([0, 0, 1.0, 0, 0, 0]))
    sim.step(2000)
    assert abs(sim.state()[0][0, 2] - 1.0) < 1e-6  # above z0: neutral, stays
    sim.reset(np.array([0, 0, 2.0, 0, 0, 0]))
    sim.step(2000)
    assert sim.state()[0][0, 2] > 2.05  # below z0: heavy, sinks


def test_recording_round_trip_and_columns(tmp_path) -> None:
    rec = run(Simulator(), ThrustSchedule.parse("0: 1.75 1.75 0 0; 5: 0 0 1 1"), 10.0)
    p = rec.to_csv(tmp_path / "r.csv")
    header = p.read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS)
    back = read_recording(p)
    for c in COLUMNS:
        np.testing.assert_allclose(back[c], rec[c], rtol=1e-15)
    assert back.meta["ballast_N"] == 0.0
    rec.to_parquet(tmp_path / "r.parquet")
    back2 = read_recording(tmp_path / "r.parquet")
    np.testing.assert_allclose(back2["z"], rec["z"])


def _write(tmp_path, text: str, name: str = "bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_recording_bad_input_names_file_column_row(tmp_path) -> None:
    head = "t,T_port,T_stbd,T_fore,T_aft,z,theta\n"
    with pytest.raises(RecordingError, match=r"missing required column\(s\) \['T_aft'\]"):
        read_recording(_write(tmp_path, "t,T_port,T_stbd,T_fore\n0,0,0,0\n1,0,0,0\n"))
    with pytest.raises(RecordingError, match=r"column 't', row 4: time 1.0 is duplicated"):
        read_recording(_write(tmp_path, head + "0,0,0,0,0,1,0\n1,0,0,0,0,1,0\n1,0,0,0,0,1,0\n"))
    with pytest.raises(RecordingError, match="decreasing"):
        read_recording(_write(tmp_path, head + "0,0,0,0,0,1,0\n2,0,0,0,0,1,0\n1,0,0,0,0,1,0\n"))
    with pytest.raises(RecordingError, match=r"column 'theta', row \d+: .* looks like degrees"):
        read_recording(_write(tmp_path, head + "".join(f"{i},0,0,0,0,1,{5 * i}\n" for i in range(5))))
    with pytest.raises(RecordingError, match=r"column 'z', row 3: 'abc' is not a number"):
        read_recording(_write(tmp_path, head + "0,0,0,0,0,1,0\n1,0,0,0,0,abc,0\n"))
    with pytest.raises(RecordingError, match="only 1 sample"):
        read_recording(_write(tmp_path, head + "0,0,0,0,0,1,0\n"))
    p = _write(tmp_path, head + "0,0,0,0,0,1,0\n1,0,0,0,0,1,0\n", "ok.csv")
    (tmp_path / "ok.json").write_text("{not json")
    with pytest.raises(RecordingError, match="malformed JSON sidecar"):
        read_recording(p)
    (tmp_path / "ok.json").write_text(json.dumps({"ballast_N": "heavy"}))
    with pytest.raises(RecordingError, match="ballast_N"):
        read_recording(p)
    before = p.read_bytes()
    (tmp_path / "ok.json").write_text(json.dumps({"ballast_N": 0.2}))
    assert read_recording(p).ballast == 0.2
    assert p.read_bytes() == before  # inputs never modified


def test_recording_keeps_missing_samples_as_nan(tmp_path) -> None:
    p = _write(tmp_path, "t,T_port,T_stbd,T_fore,T_aft,z\n0,0,0,0,0,1\n0.1,0,0,0,0,\n0.2,0,0,0,0,1.1\n")
    rec = read_recording(p)
    assert math.isnan(rec["z"][1]) and rec.measured == ["z"]
    assert isinstance(rec, Recording)


def test_schedule_parse_and_errors() -> None:
    s = ThrustSchedule.parse("0: 1 2 3 4; 10: 0,0,0,0")
    np.testing.assert_array_equal(s(9.99), [1, 2, 3, 4])
    np.testing.assert_array_equal(s(10.0), [0, 0, 0, 0])
    with pytest.raises(ValueError, match="needs 4 thrust values"):
        ThrustSchedule.parse("0: 1 2 3")
    with pytest.raises(ValueError, match="start at 0"):
        ThrustSchedule.parse("1: 1 2 3 4")


def test_non_finite_command_is_rejected() -> None:
    sim = Simulator()
    with pytest.raises(ValueError, match="finite"):
        sim.set_command([np.nan, 0, 0, 0])


def test_batched_vehicles_are_independent_and_equal_to_single() -> None:
    eta, nu = random_eta_nu(3)
    eta[:, 2] = np.abs(eta[:, 2]) + 2
    cmds = rng.uniform(-1.75, 1.75, size=(3, 4))
    batched = Simulator(n=3)
    batched.reset(eta, nu)
    batched.set_command(cmds)
    batched.step(300)
    eta_b, nu_b = batched.state()
    for i in range(3):
        single = Simulator()
        single.reset(eta[i], nu[i])
        single.set_command(cmds[i])
        single.step(300)
        e, v = single.state()
        np.testing.assert_allclose(e[0], eta_b[i], atol=1e-10)
        np.testing.assert_allclose(v[0], nu_b[i], atol=1e-10)


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_set_vehicle_parameters_equals_full_rebuild(backend: str) -> None:
    from autolycus_mj import kernel, load_vehicle
    from autolycus_mj.vehicle import Coefficients

    if backend == "c" and not kernel.available():
        pytest.skip(f"C kernel unavailable: {kernel.unavailable_reason}")
    veh = load_vehicle()
    strip, final = veh.coefficients("strip"), veh.coefficients("final")
    coeffs = [Coefficients.interpolate(strip, final, s) for s in (0.2, 0.5, 0.9, 1.0)]
    effs = [Effects.from_dict({"thrust_gain": {"gain_port": g}, "current": {"vx": 0.02 * g}}) for g in (0.8, 0.9, 1.0, 1.1)]
    eta, nu = random_eta_nu(4)
    eta[:, 2] = 3.0
    a = Simulator(n=4, backend=backend)
    a.set_vehicle_parameters([1, 3], coefficients=[coeffs[1], coeffs[3]], effects=[effs[1], effs[3]], ballast=[0.1, -0.2])
    full_c = [final, coeffs[1], final, coeffs[3]]
    full_e = [Effects(), effs[1], Effects(), effs[3]]
    b = Simulator(n=4, backend=backend, coefficients=full_c, effects=full_e, ballast=[0.0, 0.1, 0.0, -0.2])
    for sim in (a, b):
        sim.reset(eta, nu)
        sim.set_command([1.0, 0.5, 0.2, -0.3])
        sim.step(200)
    np.testing.assert_allclose(a.state()[1], b.state()[1], atol=1e-12)
    np.testing.assert_allclose(a.state()[0], b.state()[0], atol=1e-12)


def test_reset_vehicles_leaves_the_others_alone() -> None:
    sim = Simulator(n=3)
    sim.set_command([1.0, 1.0, 0.5, 0.5])
    sim.step(100)
    before_eta, before_nu = sim.state()
    sim.reset_vehicles([1], np.array([[0, 0, 5.0, 0, 0, 1.0]]), np.zeros((1, 6)))
    eta, nu = sim.state()
    np.testing.assert_array_equal(eta[[0, 2]], before_eta[[0, 2]])
    np.testing.assert_allclose(eta[1], [0, 0, 5.0, 0, 0, 1.0], atol=1e-12)
    assert np.all(nu[1] == 0) and np.all(sim.command[1] == 0) and np.all(sim.thrust[1] == 0)


@pytest.mark.parametrize("dt", [0.005, 0.01, 0.02])
def test_schedule_switches_on_time_whatever_the_step(dt: float) -> None:
    rec = run(Simulator(dt=dt), ThrustSchedule.parse("0: 0 0 0 0; 30: 1 1 0 0"), 31.0, control_dt=0.1, record_dt=0.1)
    i = int(np.argmax(rec["T_port"] > 0))
    assert rec.t[i] == pytest.approx(30.0)
