"""A second, real vehicle defined by files only: the BlueROV2 Heavy (assets/bluerov2/, von Benzon et al. 2022,
J. Mar. Sci. Eng. 10:1898). Its eight thrusters, published rigid body, added mass and linear + quadratic damping
in every DOF go through the same simulator, kernel, tasks and commands as Autolycus (issue #13 item 4).

The maneuver checks compare the simulator with what the published model itself implies (steady speeds where the
allocated thrust balances the published damping, the initial acceleration from the published inertia) and with the
maximum surge, sway and heave speeds the source reports (vB22 Table 4, through a transcription: VB22_TABLE_4); the
paper's measured validation runs could not be read in this session and are not compared (see the model card)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from autolycus_mj import Simulator, VehicleFileError, kernel, load_vehicle

VB22 = {  # the published values the vehicle file must hold (vB22's table, SNAME signs)
    "Xud": -6.36, "Yvd": -7.12, "Zwd": -18.68, "Kpd": -0.189, "Mqd": -0.135, "Nrd": -0.222,
    "Xu": -13.7, "Yv": 0.0, "Zw": -33.0, "Kp": 0.0, "Mq": -0.8, "Nr": 0.0,
    "Xuu": -141.0, "Yvv": -217.0, "Zww": -190.0, "Kpp": -1.19, "Mqq": -0.47, "Nrr": -1.5,
}
# vB22's thruster configuration matrix of the BlueROV2 Heavy (SNAME; rows X Y Z K M N, columns thrusters 1-8)
S = math.sqrt(0.5)
VB22_T = np.array([
    [S, S, -S, -S, 0, 0, 0, 0],
    [-S, S, -S, S, 0, 0, 0, 0],
    [0, 0, 0, 0, -1, 1, 1, -1],
    [0.085 * S, -0.085 * S, 0.085 * S, -0.085 * S, -0.218, -0.218, 0.218, 0.218],
    [0.085 * S, 0.085 * S, -0.085 * S, -0.085 * S, 0.12, -0.12, 0.12, -0.12],
    [-0.267 * S, 0.267 * S, 0.267 * S, -0.267 * S, 0, 0, 0, 0],
])


@pytest.fixture(scope="module")
def rov():
    return load_vehicle("bluerov2")


def test_the_vehicle_file_holds_the_published_model(rov):
    assert rov.path.parent.name == "bluerov2" and rov.body == "bluerov2" and len(rov.thrusters) == 8
    c = rov.coefficients("final").as_dict()
    for k, v in VB22.items():
        assert c[k] == v, k
    assert c["Yrd"] == c["Zqd"] == c["Mww"] == c["Nvv"] == 0.0  # vB22: diagonal model
    np.testing.assert_allclose(rov.thrust_matrix(), VB22_T, atol=2e-4)  # vB22 prints 4 decimals
    assert rov.rigid_body == {"mass": 13.5, "cg": (0.0, 0.0, 0.0), "inertia": (0.26, 0.23, 0.37)}
    assert rov.ballast == pytest.approx((13.5 - 1000.0 * 0.0134) * rov.g, abs=1e-3)  # W - B, V = 0.0134 m^3
    assert (rov.cb_y, rov.cb_z) == (0.0, -0.01)
    assert all("vB22" in src or "[P]" in src or "[T]" in src or "Blue Robotics" in src
               for key, src in rov.sources.items() if not key.startswith("thrusters")), rov.sources
    sim = Simulator(vehicle=rov, backend="numpy")  # the MJCF <inertial> holds the published rigid body
    assert sim.rigid.mass == 13.5


def test_a_mismatching_mjcf_inertial_is_refused(rov, tmp_path):
    folder = tmp_path / "rov"
    folder.mkdir()
    (folder / "vehicle.toml").write_text(rov.path.read_text())
    xml = (rov.path.parent / "bluerov2.xml").read_text().replace('mass="13.5"', 'mass="12.5"')
    (folder / "bluerov2.xml").write_text(xml)
    with pytest.raises(ValueError, match=r"mass.mass = 13.5 but the MJCF .*bluerov2.xml <inertial> gives 12.5"):
        Simulator(vehicle=load_vehicle(folder), backend="numpy")


def _hold(rov, tau, seconds: float, backend: str = "numpy"):
    """Run from rest with the thrust that gives the body wrench ``tau`` exactly (the thrust matrix is full rank)
    and no ballast, so one DOF moves alone; returns the simulator."""
    t = np.linalg.solve(rov.thrust_matrix() @ rov.thrust_matrix().T, np.asarray(tau, float))
    t = rov.thrust_matrix().T @ t  # the least-norm thrust for tau
    assert np.all(np.abs(t) <= 40.0)
    sim = Simulator(vehicle=rov, backend=backend, ballast=0.0)
    sim.reset(np.array([0, 0, 5.0, 0, 0, 0]), np.zeros(6))
    sim.set_command(t)
    sim.step(int(round(seconds / sim.dt)))
    return sim


@pytest.mark.parametrize(("dof", "force", "lin", "quad"), [
    (0, 60.0, 13.7, 141.0),   # surge: 60 N from the four horizontal thrusters (verticals cancel their pitch)
    (1, 30.0, 0.0, 217.0),    # sway
    (2, 30.0, 33.0, 190.0),   # heave (down)
    (5, 3.0, 0.0, 1.5),       # yaw moment (N m)
])
def test_steady_speeds_are_the_published_damping_balance(rov, dof, force, lin, quad):
    """Steady state of one DOF under a constant allocated wrench: quad v^2 + lin v = F (vB22's D(v))."""
    want = (-lin + math.sqrt(lin * lin + 4 * quad * force)) / (2 * quad)
    tau = np.zeros(6)
    tau[dof] = force
    sim = _hold(rov, tau, 30.0)
    nu = sim.state()[1][0]
    assert nu[dof] == pytest.approx(want, rel=2e-3), (nu, want)
    others = np.delete(nu, dof)
    assert np.max(np.abs(others)) < 1e-6, nu  # the allocation moves that DOF alone
    assert abs(sim.state()[0][0][3]) < 1e-6 and abs(sim.state()[0][0][4]) < 1e-6  # no roll, no pitch


# vB22 Table 4, the vehicle's maximum speeds and the forces that give them, as transcribed in a public research
# note found by this session's code search (find_string "Forward Bollard Thrust"; the index names no repository;
# the note cites "von Benzon et al. 2022, Table 4" and calls them pool measurements; the paper itself could not be
# read here, so neither the numbers nor whether they are measured or the model's own balance are checked against
# it): surge 0.72 m/s at 85 N, sway 0.63 m/s at 85 N, heave 0.71 m/s at 120 N (85 N = 4 x 30 N x cos 45 deg, 120 N =
# 4 x 30 N: about 30 N per T200 thruster). Its rotational maxima (roll 26 N m / 5.2, pitch 14 N m / 4.9, yaw 22 N m /
# 3.6 rad/s) are NOT reproduced by the published damping (this model, yaw 22 N m: 3.83 rad/s, +6 %; the damping
# balance gives roll 4.67 rad/s, -10 %, pitch 4.67 rad/s, -5 %) and are not tested.
VB22_TABLE_4 = [(0, 85.0, 0.72), (1, 85.0, 0.63), (2, 120.0, 0.71)]


@pytest.mark.parametrize(("dof", "force", "speed"), VB22_TABLE_4)
def test_maximum_speeds_reported_by_the_source(rov, dof, force, speed):
    """The source's maximum surge, sway and heave speeds (VB22_TABLE_4) under its maximum forces, allocated exactly
    to the DOF (30 N per thruster, within max_thrust): within 0.015 m/s (the table's two digits leave +-0.005 m/s;
    measured 0.7294, 0.6259, 0.7126 m/s: +1.3 %, -0.7 %, +0.4 %)."""
    tau = np.zeros(6)
    tau[dof] = force
    sim = _hold(rov, tau, 10.0)  # the speed settles within about 3 s (linear-damping tail M / Xu = 1.45 s in surge)
    nu = sim.state()[1][0]
    assert nu[dof] == pytest.approx(speed, abs=0.015), (nu, speed)
    assert np.max(np.abs(np.delete(nu, dof))) < 1e-3, nu


def test_initial_acceleration_is_force_over_rigid_plus_added_mass(rov):
    sim = _hold(rov, [60.0, 0, 0, 0, 0, 0], 0.01)
    assert sim.nu_dot[0, 0] == pytest.approx(60.0 / (13.5 + 6.36), rel=0.02)
    sim = _hold(rov, [0, 0, 0, 0, 0, 1.0], 0.01)
    assert sim.nu_dot[0, 5] == pytest.approx(1.0 / (0.37 + 0.222), rel=0.02)


def test_ballast_sinks_at_its_published_rate(rov):
    """No thrust: W - B = 0.981 N (vB22's m, V) sinks the vehicle at the heave damping balance."""
    sim = Simulator(vehicle=rov, backend="numpy")
    sim.reset(np.array([0, 0, 5.0, 0, 0, 0]), np.zeros(6))
    sim.step(3000)
    want = (-33.0 + math.sqrt(33.0**2 + 4 * 190.0 * rov.ballast)) / (2 * 190.0)
    assert sim.state()[1][0, 2] == pytest.approx(want, rel=1e-3)


@pytest.mark.skipif(not kernel.available(), reason="compiled kernel unavailable")
def test_numpy_and_c_agree_on_the_bluerov2(rov):
    from autolycus_mj.effects import Effects

    eff = Effects({"thrust_gain": {"gain_v_fr": 0.9, "gain_h_al": 1.1}, "thruster_lag": {"tau": 0.2},
                   "current": {"vx": 0.1, "vy": -0.05}})
    out = []
    for backend in ("c", "numpy"):
        rng = np.random.default_rng(5)
        sim = Simulator(vehicle=rov, n=3, backend=backend, effects=eff, visuals=False)
        sim.reset(np.array([0, 0, 3.0, 0.1, -0.1, 0.5]), np.array([0.2, 0.05, 0.05, 0.1, -0.1, 0.2]))
        traj = []
        for _ in range(6):
            sim.set_command(rng.uniform(-30, 30, size=(3, 8)))
            sim.step(30)
            traj.append(np.concatenate([*sim.state(), sim.nu_dot], axis=1))
        out.append(np.array(traj))
    np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-9)


def test_force_terms_take_the_bluerov2_thrusters(rov):
    """The free-form force terms' thrust features are the vehicle's thrusters (T_<name> in its order, feature id
    THRUST_FEATURE0 + j), so the term search can propose a force tied to any of the eight: a term on the eighth
    thruster's thrust (id 27, past the default vehicle's four) acts in numpy and C alike and as c x thrust; a term
    on a thruster the vehicle lacks is refused naming its thrusters."""
    from autolycus_mj import force_terms
    from autolycus_mj.effects import Effects

    feats = force_terms.features(rov.thruster_names)
    assert list(feats)[force_terms.THRUST_FEATURE0:] == [f"T_{n}" for n in rov.thruster_names]
    assert force_terms.parse_key("K_T_v_al", rov.thruster_names) == (3, force_terms.THRUST_FEATURE0 + 7)
    terms = {"K_T_v_al": 0.05, "Y_T_h_fr": -0.2}
    coef = force_terms.dense([terms], rov.thruster_names)
    thrust = np.array([[3.0, 0, 0, 0, 0, 0, 0, -2.0]])
    tau = force_terms.term_force(coef, np.zeros((1, 6)), np.ones(1), thrust)
    np.testing.assert_allclose(tau, [[0, -0.2 * 3.0, 0, 0.05 * -2.0, 0, 0]])
    runs = []
    for backend, eff in (("c", Effects({"terms": terms})), ("numpy", Effects({"terms": terms})), ("numpy", Effects())):
        if backend == "c" and not kernel.available():
            continue
        sim = Simulator(vehicle=rov, n=1, backend=backend, effects=eff, visuals=False)
        sim.reset(np.array([0, 0, 3.0, 0, 0, 0]), np.zeros(6))
        sim.set_command([[20.0, 0, 0, 0, 0, 0, 0, 15.0]])
        sim.step(200)
        runs.append(np.concatenate(sim.state(), axis=1))
    if len(runs) == 3:
        np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-9)
    assert np.abs(runs[-2] - runs[-1]).max() > 1e-3  # the terms act
    with pytest.raises(ValueError, match=r"force term 'X_T_port': the vehicle has no thruster 'port' \(its "
                                         r"thrusters: \['h_fr'.*'T_v_al'"):
        Simulator(vehicle=rov, backend="numpy", effects=Effects({"terms": {"X_T_port": 0.1}}))


def test_tasks_and_the_allocated_controller_on_the_bluerov2():
    import gymnasium

    import envs  # noqa: F401  (registers the tasks)
    from envs.controllers import get_policy

    for env_id in ("Autolycus-Depth-v1", "Autolycus-Heading-v1"):
        env = gymnasium.make(env_id, vehicle="bluerov2")
        assert env.action_space.shape == (8,)
        names = env.unwrapped.task.OBS_NAMES
        assert [n for n in names if n.startswith("prev_action_")] == [f"prev_action_{n}" for n in
                                                                      load_vehicle("bluerov2").thruster_names]
        ix = {n: i for i, n in enumerate(names)}
        pol = get_policy("allocated-pid", env_id, vehicle="bluerov2")
        obs, _ = env.reset(seed=2)
        e0 = abs(float(obs[ix["depth_error"]]))
        state, done = None, False
        while not done:
            a, state = pol.predict(obs, state)
            obs, reward, term, trunc, info = env.step(a)
            done = term or trunc
        assert not term and abs(float(obs[ix["depth_error"]])) < 0.05, obs  # reaches / holds the target depth
        if env_id == "Autolycus-Depth-v1":
            assert e0 > 0.3, e0  # it started well away from it
        assert abs(float(obs[ix["u"]] - obs[ix["target_speed"]])) < 0.01
        if "sin_heading_error" in ix:
            assert abs(math.atan2(obs[ix["sin_heading_error"]], obs[ix["cos_heading_error"]])) < math.radians(1)
        # an observation of another layout (here one column short) is refused, naming the layout
        with pytest.raises(ValueError, match=r"AllocatedPID: observation shape \(\d+,\) does not match"):
            pol.predict(obs[:-1])
        env.close()
    with pytest.raises(ValueError, match=r"randomize=True .*'strip' and 'final'.*BlueROV2 Heavy.*\['final'\]"):
        gymnasium.make("Autolycus-Depth-v1", vehicle="bluerov2", randomize=True)
    with pytest.raises(ValueError, match=r"thesis controllers need 4 thrusters"):
        get_policy("pid", "Autolycus-Depth-v1", vehicle="bluerov2")


def test_commands_on_the_bluerov2(tmp_path, capsys):
    from autolycus_mj.cli import main
    from autolycus_mj.recording import read_recording

    rov = load_vehicle("bluerov2")
    out = tmp_path / "out"
    # surge ahead: the four horizontals at 5 N (X = 14.14 N), the verticals at -+2.505 N cancelling the pitch moment
    # of the horizontals (mounted 85 mm below the CG); no ballast. Slow on purpose: above u = 0.327 m/s the
    # published model is pitch-unstable open loop (Munk moment (Xud - Zwd) u^2 = 12.3 u^2 N m/rad beats the
    # restoring B |z_B| = 1.31 N m/rad; the model card says so)
    assert main(["simulate", "--vehicle", "bluerov2", "--schedule", "0: 5 5 -5 -5 -2.505 2.505 -2.505 2.505",
                 "--ballast", "0", "--duration", "20", "--out", str(out), "--no-plots"]) == 0
    rec = read_recording(out / "custom.csv", vehicle=rov)
    assert rec.thrust_columns == tuple(f"T_{n}" for n in rov.thruster_names)
    want = (-13.7 + math.sqrt(13.7**2 + 4 * 141.0 * 20 * S)) / (2 * 141.0)  # 141 u^2 + 13.7 u = 14.14 N
    assert float(rec["u"][-1]) == pytest.approx(want, rel=0.01)
    assert float(np.nanmax(np.abs(rec["theta"]))) < 0.05
    capsys.readouterr()
    assert main(["simulate", "surge", "--vehicle", "bluerov2", "--out", str(out)]) == 2
    assert "are the thesis's for the default vehicle's thrusters" in capsys.readouterr().err
    assert main(["strip-theory", "--vehicle", "bluerov2"]) != 0
    with pytest.raises(VehicleFileError, match=r"strip theory needs a hull of revolution"):
        from autolycus_mj import strip_theory

        strip_theory.from_vehicle(rov.path)


def test_rerun_draws_the_bluerov2_from_its_own_files(tmp_path):
    pytest.importorskip("rerun")
    from autolycus_mj.maneuvers import simulate_schedule
    from autolycus_mj.rollout import ThrustSchedule
    from autolycus_mj.visualization import _thrusters, log_recording, vehicle_geometry

    rov = load_vehicle("bluerov2")
    rec = simulate_schedule(ThrustSchedule.parse("0: 5 5 -5 -5 -2.505 2.505 -2.505 2.505", rov.thruster_names), 2.0,
                            vehicle=rov)
    pos, dirs, names = _thrusters(rec)  # from the vehicle file the recording names
    assert names == rov.thruster_names and pos.shape == dirs.shape == (8, 3)
    assert [g for g, _ in vehicle_geometry(rov.model_path, rov.body)] == ["frame_port", "frame_stbd", "foam", "tube"]
    out = log_recording(rec, tmp_path / "rov.rrd")
    assert (tmp_path / "rov.rrd").stat().st_size > 10_000, out


def test_the_vector_env_takes_eight_actions():
    from envs.vector import make_vec_env

    env = make_vec_env("Autolycus-Depth-v1", 3, {"vehicle": "bluerov2"})
    assert env.single_action_space.shape == (8,) and env.single_observation_space.shape == (19,)
    env.reset(seed=0)
    obs, reward, term, trunc, info = env.step(np.zeros((3, 8), dtype=np.float32))
    assert obs.shape == (3, 19) and np.all(np.isfinite(obs))
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 8\)"):
        env.step(np.zeros((3, 4), dtype=np.float32))
    env.close()


def test_a_ros2_bag_of_the_bluerov2_round_trips_with_its_vehicle_in_the_mapping(tmp_path):
    pytest.importorskip("rosbags")
    from autolycus_mj.maneuvers import simulate_schedule
    from autolycus_mj.recording import RecordingError
    from autolycus_mj.rollout import ThrustSchedule
    from autolycus_mj.rosbag import mapping_from_dict, read_bag, write_bag

    rov = load_vehicle("bluerov2")
    rec = simulate_schedule(ThrustSchedule.parse("0: 5 5 -5 -5 -2.505 2.505 -2.505 2.505; 1: 0 0 0 0 0 0 0 0",
                                                 rov.thruster_names), 3.0, vehicle=rov)
    path = write_bag(rec, tmp_path / "rov.mcap")
    back = read_bag(path, mapping_from_dict({"vehicle": "bluerov2"}))
    assert back.thrust_columns == rec.thrust_columns
    np.testing.assert_array_equal(back.thrust, rec.thrust)
    with pytest.raises(RecordingError, match=r"missing required column\(s\) \['T_port', 'T_stbd', 'T_fore', 'T_aft'\]"):
        read_bag(path)  # without the mapping's vehicle: the default vehicle's four columns, refused
    with pytest.raises(RecordingError, match=r"vehicle = 'nautilus': no vehicle named"):
        mapping_from_dict({"vehicle": "nautilus"})


# ---------------------------------------------------------------------------- a PPO run trained on the BlueROV2

TINY_RUN = """["Autolycus-Depth-v1"]
n_envs = 4
n_steps = 128
batch_size = 128
n_epochs = 1
total_timesteps = 1024
eval_freq = 0
checkpoint_freq = 0
eval_episodes = 2
seed = 3
policy_kwargs = { net_arch = [16] }
env_kwargs = { randomize = false }
"""


@pytest.fixture(scope="module")
def rov_run(tmp_path_factory):
    """``train --vehicle-file bluerov2``: 1024 steps (a few seconds), the run folder."""
    from autolycus_mj.cli import main

    tmp = tmp_path_factory.mktemp("rov_run")
    cfg = tmp / "tiny.toml"
    cfg.write_text(TINY_RUN)
    run = tmp / "run"
    assert main(["train", "--env", "Autolycus-Depth-v1", "--vehicle-file", "bluerov2", "--config", str(cfg),
                 "--out", str(run), "--no-progress"]) == 0
    return run


def test_a_run_records_the_vehicle_it_trained_on(rov_run):
    import json

    from autolycus_mj.atomic import sha256_file
    from autolycus_mj.training.config import TrainConfig

    rov = load_vehicle("bluerov2")
    cfg = json.loads((rov_run / "config.json").read_text())
    rec = cfg["vehicle"]
    assert rec["name"] == rov.name and rec["thrusters"] == list(rov.thruster_names)
    assert rec["path"] == str(rov.path.resolve()) and rec["sha256"] == sha256_file(rov.path)
    assert rec["mjcf"]["sha256"] == sha256_file(rov.model_path)
    assert cfg["env_kwargs"]["vehicle"] == str(rov.path)
    assert TrainConfig.from_dict(cfg).vehicle == rec  # config.json still reads back
    spec = json.loads((rov_run / "policy.json").read_text())
    assert spec["provenance"]["config"]["vehicle"] == rec
    assert json.loads((rov_run / "metadata.json").read_text())["vehicle"] == rec


def test_a_bluerov2_run_loads_and_evaluates_on_its_vehicle(rov_run, tmp_path, capsys):
    import gymnasium

    from autolycus_mj.cli import main
    from autolycus_mj.training.policies import PPOPredictor, load_policy

    pred = load_policy(str(rov_run), "Autolycus-Depth-v1")  # spaces built for the vehicle it trained on
    assert isinstance(pred, PPOPredictor) and pred.observation_space.shape == (19,)
    assert pred.vehicle["name"] == "BlueROV2 Heavy"
    env = gymnasium.make("Autolycus-Depth-v1", vehicle="bluerov2")
    obs, _ = env.reset(seed=1)
    action, _ = pred.predict(obs)
    assert action.shape == (8,) and np.all(np.abs(action) <= 1)
    env.close()
    assert load_policy(str(rov_run), "Autolycus-Depth-v1", vehicle="bluerov2").vehicle == pred.vehicle
    out = tmp_path / "ev.json"
    capsys.readouterr()
    assert main(["evaluate", "--policies", str(rov_run), "zero", "--env", "Autolycus-Depth-v1", "--vehicle",
                 "bluerov2", "--episodes", "1", "--no-randomize", "--json", str(out),
                 "--rerun", str(tmp_path / "ev.rrd")]) == 0
    import json

    doc = json.loads(out.read_text())
    ep = doc["policies"][str(rov_run)]["episodes"][0]
    assert np.isfinite(ep["rms_error"]) and ep["effort"] > 0  # the policy drove the eight thrusters
    assert (tmp_path / "ev.rrd").stat().st_size > 10_000
    assert main(["compare", "--policies", str(rov_run), "zero", "--env", "Autolycus-Depth-v1", "--vehicle",
                 "bluerov2", "--episodes", "1", "--no-randomize"]) == 0


def test_a_bluerov2_run_on_another_vehicle_is_refused_naming_both(rov_run, tmp_path, capsys):
    from autolycus_mj.cli import main
    from autolycus_mj.training.policies import PolicyLoadError, load_policy

    both = r"trained on vehicle BlueROV2 Heavy \(.*bluerov2/vehicle.toml.*8 thrusters\), not on Autolycus \("
    with pytest.raises(PolicyLoadError, match=both):
        load_policy(str(rov_run), "Autolycus-Depth-v1", vehicle="autolycus")
    # asked for explicitly, the spaces still decide: 8 thrusters' policy, 4 thrusters' task
    with pytest.raises(PolicyLoadError, match=r"observation shape \(19,\) vs the task's \(15,\).*built for vehicle Autolycus"):
        load_policy(str(rov_run), "Autolycus-Depth-v1", vehicle="autolycus", allow_other_vehicle=True)
    for cmd in ("evaluate", "compare"):  # without --vehicle the episodes run on the default vehicle: refused
        capsys.readouterr()
        assert main([cmd, "--policies", str(rov_run), "--env", "Autolycus-Depth-v1", "--episodes", "1",
                     "--no-randomize"]) == 1
        err = capsys.readouterr().err
        assert "trained on vehicle BlueROV2 Heavy" in err and "not on Autolycus" in err, err
    # the shipped policies were trained on the default vehicle: refused on the BlueROV2
    with pytest.raises(PolicyLoadError, match=r"trained on vehicle Autolycus .*not on BlueROV2 Heavy"):
        load_policy("ppo", "Autolycus-Depth-v0", vehicle="bluerov2")

    # the same eight thrusters with other damping: same spaces, another vehicle file -> only on request
    import shutil

    other = tmp_path / "rov_b"
    shutil.copytree(load_vehicle("bluerov2").path.parent, other)
    text = (other / "vehicle.toml").read_text()
    assert text.count("-141.0") >= 1
    (other / "vehicle.toml").write_text(text.replace("-141.0", "-160.0", 1).replace('name = "BlueROV2 Heavy"',
                                                                                     'name = "BlueROV2 B"', 1))
    with pytest.raises(PolicyLoadError, match=r"trained on vehicle BlueROV2 Heavy .*not on BlueROV2 B \("):
        load_policy(str(rov_run), "Autolycus-Depth-v1", vehicle=str(other))
    pred = load_policy(str(rov_run), "Autolycus-Depth-v1", vehicle=str(other), allow_other_vehicle=True)
    assert pred.vehicle["name"] == "BlueROV2 Heavy"  # it still says what it was trained on
    capsys.readouterr()
    assert main(["evaluate", "--policies", str(rov_run), "--env", "Autolycus-Depth-v1", "--vehicle", str(other),
                 "--episodes", "1", "--no-randomize"]) == 1
    assert "not on BlueROV2 B" in capsys.readouterr().err
    assert main(["evaluate", "--policies", str(rov_run), "--env", "Autolycus-Depth-v1", "--vehicle", str(other),
                 "--episodes", "1", "--no-randomize", "--allow-other-vehicle"]) == 0


def test_a_changed_or_moved_training_vehicle_file(rov_run, tmp_path):
    import json

    from autolycus_mj.training.policies import PolicyLoadError, export_policy, load_policy

    export_policy(rov_run, tmp_path / "rov", "Autolycus-Depth-v1")
    spec_path = tmp_path / "rov.json"
    spec = json.loads(spec_path.read_text())
    rec = spec["provenance"]["config"]["vehicle"]
    # moved (another checkout): the packaged vehicle with the recorded SHA-256 is found
    spec["provenance"]["config"]["vehicle"] = {**rec, "path": str(tmp_path / "gone" / "vehicle.toml")}
    spec_path.write_text(json.dumps(spec))
    assert load_policy(str(spec_path), "Autolycus-Depth-v1").observation_space.shape == (19,)
    # the recorded file's content is not there any more: refused rather than guessed
    spec["provenance"]["config"]["vehicle"] = {**rec, "sha256": "0" * 64}
    spec_path.write_text(json.dumps(spec))
    with pytest.raises(PolicyLoadError, match=r"trained on vehicle BlueROV2 Heavy .*has changed since"):
        load_policy(str(spec_path), "Autolycus-Depth-v1")
    with pytest.raises(PolicyLoadError, match=r"not on BlueROV2 Heavy"):  # the record's hash is not the file's
        load_policy(str(spec_path), "Autolycus-Depth-v1", vehicle="bluerov2")
    assert load_policy(str(spec_path), "Autolycus-Depth-v1", vehicle="bluerov2",
                       allow_other_vehicle=True).observation_space.shape == (19,)


def test_fit_and_diagnose_take_the_vehicle(tmp_path, monkeypatch, capsys):
    """``fit``/``diagnose --vehicle``: the recordings are read against that vehicle's thrusters (an Autolycus
    recording is refused, naming the columns it lacks) and the vehicle reaches the diagnosis."""
    from autolycus_mj.cli import main
    from autolycus_mj.identification._src import diagnose as diagnose_mod

    turn = Path(__file__).parents[1] / "autolycus_mj" / "data" / "thesis_narrow_turn_table_5_2.csv"
    assert main(["fit", str(turn), "--vehicle", "bluerov2"]) != 0
    assert "missing required column(s) ['T_h_fr'" in capsys.readouterr().err
    seen = {}

    def fake(recordings, **kw):
        seen.update(kw)
        raise RuntimeError("stop here")

    monkeypatch.setattr(diagnose_mod, "diagnose", fake)
    assert main(["diagnose", str(turn), "--vehicle", "bluerov2", "--out", str(tmp_path / "d")]) != 0
    assert "stop here" in capsys.readouterr().err
    assert seen["vehicle"].name == load_vehicle("bluerov2").name and len(seen["vehicle"].thrusters) == 8
    assert main(["diagnose", str(turn), "--vehicle", str(tmp_path / "nowhere"), "--out", str(tmp_path / "e")]) != 0
    assert "nowhere" in capsys.readouterr().err


def test_the_separating_maneuver_is_one_the_vehicle_can_fly():
    # the diagnosis proposes the synth maneuver that best separates two undecided models; on the BlueROV2 it skips
    # the ones synth refuses for it (depth_steps commands a pitch moment), instead of raising
    from autolycus_mj.effects import Effects
    from autolycus_mj.identification._src.diagnose import _separating_maneuver
    from autolycus_mj.identification._src.synth import MANEUVERS, ManeuverError, check_maneuver

    rov = load_vehicle("bluerov2")
    with pytest.raises(ManeuverError, match="depth_steps"):
        check_maneuver(MANEUVERS["depth_steps"](None), rov)
    c = rov.coefficients("final")
    sep = _separating_maneuver((c, Effects()), (c, Effects.from_dict({"buoyancy_offset": {"dB": 0.5}})), ["z"], rov)
    assert sep["maneuver"] in MANEUVERS and sep["maneuver"] != "depth_steps"
    assert sep["predicted_rms_difference_sigma"]["z"] > 1.0
