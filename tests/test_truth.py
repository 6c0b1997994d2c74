"""The independent truth model (autolycus_mj.truth): independence, cross-check with the project's simulator and
the thesis, every effect's direction and size, and the logger's output format."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest

from autolycus_mj import Effects, Simulator
from autolycus_mj.effects import EFFECT_PARAMETERS
from autolycus_mj.recording import read_recording
from autolycus_mj.truth import (
    LIBRARY_EFFECTS,
    OUTSIDE_EFFECTS,
    Plan,
    Schedule,
    SurfaceBreach,
    campaign,
    load_truth_vehicle,
    simulate,
)

TRUTH_DIR = Path(__file__).resolve().parent.parent / "autolycus_mj" / "truth"
STATE = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
IX = {k: i for i, k in enumerate(STATE)}


@pytest.fixture(scope="module")
def vehicle():
    return load_truth_vehicle()


# ---------------------------------------------------------------------- independence
def test_truth_package_imports_nothing_of_the_project():
    files = sorted(TRUTH_DIR.glob("*.py"))
    assert len(files) >= 6, files
    own = {p.stem for p in files}
    offenders = []
    for p in files:
        tree = ast.parse(p.read_text(encoding="utf-8"), filename=str(p))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                offenders += [(p.name, a.name) for a in node.names if a.name.split(".")[0] == "autolycus_mj"]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level == 0 and mod.split(".")[0] == "autolycus_mj":
                    offenders.append((p.name, mod))
                elif node.level == 1 and (mod.split(".")[0] not in own if mod else
                                          any(a.name not in own for a in node.names)):
                    offenders.append((p.name, "." + mod))  # a sibling that is not in the truth package
                elif node.level > 1:
                    offenders.append((p.name, "." * node.level + mod))
            elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) in (
                    "__import__", "import_module"):
                offenders.append((p.name, ast.unparse(node)))
    assert offenders == [], f"autolycus_mj.truth must not import the project: {offenders}"


def test_effect_vocabulary_matches_the_library():
    # registered in autolycus_mj/effects after the independent truth was written, which has no such effect yet
    not_in_truth = {"ocean_current"}
    assert set(LIBRARY_EFFECTS) == set(EFFECT_PARAMETERS) - not_in_truth
    for name, params in ((k, v) for k, v in EFFECT_PARAMETERS.items() if k not in not_in_truth):
        assert tuple(LIBRARY_EFFECTS[name]) == params, name
        neutral = Effects().params(name)
        assert LIBRARY_EFFECTS[name] == neutral, name
    assert len(OUTSIDE_EFFECTS) >= 2 and not set(OUTSIDE_EFFECTS) & set(EFFECT_PARAMETERS)


def test_mass_properties_agree_with_the_simulator(vehicle):
    rb = Simulator(visuals=False).rigid
    assert vehicle.m == pytest.approx(rb.mass, rel=1e-9)
    np.testing.assert_allclose(vehicle.rg, rb.r_g, atol=1e-9)
    np.testing.assert_allclose(vehicle.inertia, np.diag(rb.inertia), rtol=1e-6)
    thesis = load_truth_vehicle(mass="thesis")
    assert thesis.inertia[1] == pytest.approx(vehicle.inertia[1], rel=0.01)  # item 8: 1 % of Iyy


# ---------------------------------------------------------------------- cross-check
def _project(schedule: Schedule, eta0, *, ballast=0.0, effects=None, dt=0.005, rate=10.0):
    sim = Simulator(visuals=False, dt=dt, ballast=ballast, effects=Effects.from_dict(effects or {}))
    sim.reset(np.array([eta0], dtype=float), np.zeros((1, 6)))
    per = int(round(1.0 / (dt * rate)))
    k_max = int(round(schedule.duration * rate))
    out = np.empty((k_max + 1, 12))
    for k in range(k_max + 1):
        eta, nu = sim.state()
        out[k, :6], out[k, 6:] = eta[0], nu[0]
        if k < k_max:
            sim.set_command(np.array([schedule.at(k / rate)]))
            sim.step(per)
    return out


def _truth(vehicle, schedule, eta0, *, ballast=0.0, effects=None, rate=10.0):
    t = np.arange(int(round(schedule.duration * rate)) + 1) / rate
    return simulate(vehicle, schedule, t, eta0=eta0, ballast=ballast, effects=effects).state


STEADY = {
    # name: (schedule, ballast, quantity, thesis value (chapter 5 simulation))
    "surge": (Schedule([0.0], [(1.75, 1.75, 0, 0)], 50.0), 0.0, "u", 0.30),
    "wide_turn": (Schedule([0.0], [(0, 1.75, 0, 0)], 60.0), 0.0, "r_deg", -5.6),
    "narrow_turn": (Schedule([0.0], [(-1.5, 1.6, 0, 0)], 60.0), 0.0, "r_deg", -6.1),
    "descent_20.9g": (Schedule([0.0], [(0, 0, 0, 0)], 70.0), 0.205, "zdot", 0.028),
    "descent_53.4g": (Schedule([0.0], [(0, 0, 0, 0)], 60.0), 0.524, "zdot", 0.046),
    "descent_full_thrust": (Schedule([0.0], [(0, 0, 0.75, 0.60)], 50.0), 0.0, "zdot", 0.073),
}


def _steady(states, what, rate=10.0):
    if what == "u":
        return states[-1, IX["u"]]
    if what == "r_deg":
        return math.degrees(states[-1, IX["r"]])
    n = int(10 * rate)
    return (states[-1, IX["z"]] - states[-1 - n, IX["z"]]) / 10.0


@pytest.mark.parametrize("name", list(STEADY))
def test_steady_values_agree_with_simulator_and_thesis(vehicle, name):
    sched, ballast, what, thesis = STEADY[name]
    eta0 = [0.0, 0.0, 2.0, 0.0, 0.0, 0.3]
    mine = _steady(_truth(vehicle, sched, eta0, ballast=ballast), what)
    theirs = _steady(_project(sched, eta0, ballast=ballast), what)
    assert mine == pytest.approx(theirs, rel=0.005), (name, mine, theirs)  # measured: < 0.01 %
    assert mine == pytest.approx(thesis, rel=0.05), (name, mine, thesis)


CROSS_EFFECTS = {
    "thrust_chain": {"thruster_lag": {"tau": 0.6}, "thruster_deadtime": {"delay": 0.3},
                     "reverse_thrust_loss": {"eta": 0.6}, "thrust_gain": {"gain_port": 0.85, "gain_aft": 1.1}},
    "current_cg": {"current": {"vx": 0.06, "vy": -0.04}, "cg_offset": {"dx": 0.004, "dy": 0.002, "dz": -0.002}},
    "buoyancy_damping": {"buoyancy_depth": {"dB_dz": 0.3, "z0": 2.3}, "buoyancy_offset": {"dB": -0.05},
                         "linear_damping": {"Xu": -1.0, "Yv": -2.0, "Zw": -2.0, "Kp": -0.1, "Mq": -0.5, "Nr": -0.5}},
}
CROSS_SCHEDULE = Schedule([0.0, 1.0, 12.0, 20.0, 28.0],
                          [(0, 0, 0, 0), (1.2, 1.6, 0.6, 0.4), (-1.2, 1.0, -0.5, 0.3), (0.8, -1.0, 0.8, 0.8),
                           (0, 0, 0, 0)], 35.0)


@pytest.mark.parametrize("case", list(CROSS_EFFECTS))
def test_trajectories_with_effects_agree_with_simulator(vehicle, case):
    """Whole trajectories (every channel) within 1 % of its range (measured: <= 0.3 %, the simulator's
    semi-implicit Euler at 5 ms): both implementations mean the same physics by every effect's parameters."""
    eta0 = [0.0, 0.0, 2.0, 0.0, 0.0, 0.4]
    eff = CROSS_EFFECTS[case]
    mine = _truth(vehicle, CROSS_SCHEDULE, eta0, ballast=0.1, effects=eff)
    theirs = _project(CROSS_SCHEDULE, eta0, ballast=0.1, effects=eff)
    mine[:, IX["psi"]] = (mine[:, IX["psi"]] + np.pi) % (2 * np.pi) - np.pi
    err = np.abs(mine - theirs)
    err[:, IX["psi"]] = np.abs((mine[:, IX["psi"]] - theirs[:, IX["psi"]] + np.pi) % (2 * np.pi) - np.pi)
    span = np.ptp(mine, axis=0)
    span[IX["psi"]] = max(span[IX["psi"]], 0.5)
    rel = err.max(axis=0) / np.maximum(span, 1e-3)
    bad = {STATE[i]: f"{rel[i]:.1%}" for i in range(12) if rel[i] > 0.01 and span[i] > 1e-3}
    assert not bad, (case, bad)


OUTSIDE_AS_TERMS = {
    # truth effect outside the library -> the same force as the project's free-form terms (autolycus_mj.force_terms)
    "hull_lift": ({"hull_lift": {"Zuw": -20.0, "Muw": 3.0}}, {"Z_u*w": -20.0, "M_u*w": 3.0}),
    "bent_fin": ({"bent_fin": {"Muu": 2.0}}, {"M_u|u|": 2.0}),
    "yaw_bias": ({"yaw_bias": {"N0": 0.03}}, {"N_1": 0.03}),
}


@pytest.mark.parametrize("case", list(OUTSIDE_AS_TERMS))
def test_outside_effects_agree_with_the_simulators_force_terms(vehicle, case):
    mine_eff, terms = OUTSIDE_AS_TERMS[case]
    sched = Schedule([0.0, 1.0, 15.0], [(0, 0, 0, 0), (1.4, 1.5, 0.6, 0.5), (1.0, 0.8, -0.3, -0.3)], 30.0)
    eta0 = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
    mine = _truth(vehicle, sched, eta0, effects=mine_eff)
    theirs = _project(sched, eta0, effects={"terms": terms})
    base = _truth(vehicle, sched, eta0)
    span = np.ptp(mine, axis=0)
    moved = np.abs(mine - base).max(axis=0)
    assert moved.max() > 0.01, case  # the effect does something
    err = np.abs(mine - theirs)
    err[:, IX["psi"]] = np.abs((mine[:, IX["psi"]] - theirs[:, IX["psi"]] + np.pi) % (2 * np.pi) - np.pi)
    rel = err.max(axis=0) / np.maximum(span, 1e-3)
    bad = {STATE[i]: f"{rel[i]:.1%}" for i in range(12) if rel[i] > 0.01 and span[i] > 1e-3}
    assert not bad, (case, bad)


# ---------------------------------------------------------------------- each effect
def _run(vehicle, sched, effects=None, ballast=0.0, eta0=(0, 0, 2.0, 0, 0, 0), dt=0.1, nu0=(0.0,) * 6):
    t = np.arange(int(round(sched.duration / dt)) + 1) * dt
    return simulate(vehicle, sched, t, eta0=eta0, nu0=nu0, effects=effects, ballast=ballast)


SURGE = Schedule([0.0, 1.0, 20.0], [(0, 0, 0, 0), (1.5, 1.5, 0, 0), (-1.5, -1.5, 0, 0)], 35.0)


def test_thrust_effects(vehicle):
    base = _run(vehicle, SURGE).state
    k = 30  # t = 3 s
    lag = _run(vehicle, SURGE, {"thruster_lag": {"tau": 1.0}})
    assert lag.state[k, IX["u"]] < 0.8 * base[k, IX["u"]]
    assert lag.state[190, IX["u"]] == pytest.approx(base[190, IX["u"]], rel=0.01)  # same speed once settled
    assert lag.thrust[20, 0] == pytest.approx(1.5 * (1 - math.exp(-1.0)), rel=1e-3)  # 1 s after the step
    dead = _run(vehicle, SURGE, {"thruster_deadtime": {"delay": 0.5}})
    assert dead.state[14, IX["u"]] == pytest.approx(base[9, IX["u"]], abs=2e-4)  # the same rise, 0.5 s later
    rev = _run(vehicle, SURGE, {"reverse_thrust_loss": {"eta": 0.5}}).state
    assert rev[190, IX["u"]] == pytest.approx(base[190, IX["u"]], rel=1e-6)
    u_astern = -rev[-1, IX["u"]], -base[-1, IX["u"]]
    assert u_astern[0] == pytest.approx(u_astern[1] * math.sqrt(0.5), rel=0.03)  # quadratic drag: u ~ sqrt(T)
    gain = _run(vehicle, SURGE, {"thrust_gain": {"gain_port": 0.5}}).state
    assert gain[190, IX["r"]] < -0.02  # weaker port thruster: stbd wins, turns to port (r < 0)


def test_current_drifts_the_vehicle(vehicle):
    idle = Schedule([0.0], [(0, 0, 0, 0)], 60.0)
    cur = {"current": {"vx": 0.05, "vy": -0.03}}
    # moving with the water (heading 0): carried at the current's velocity, no force
    run = _run(vehicle, idle, cur, nu0=(0.05, -0.03, 0, 0, 0, 0)).state
    assert (run[-1, 0] - run[0, 0]) / 60 == pytest.approx(0.05, rel=1e-4)
    assert (run[-1, 1] - run[0, 1]) / 60 == pytest.approx(-0.03, rel=1e-4)
    # from rest (heading 1 rad): quadratic drag drags it along, towards the current's velocity
    rest = _run(vehicle, idle, cur, eta0=(0, 0, 2.0, 0, 0, 1.0)).state
    vel = (rest[-1, :2] - rest[-51, :2]) / 5
    assert 0.4 < vel[0] / 0.05 < 1.0 and 0.4 < vel[1] / -0.03 < 1.0
    assert np.all(np.diff(rest[:, 0]) > -1e-9) and rest[-1, 1] < -0.3


def test_buoyancy_effects(vehicle):
    idle = Schedule([0.0], [(0, 0, 0, 0)], 60.0)
    eta0 = (0, 0, 1.0, 0, 0, 0)
    base = _run(vehicle, idle, ballast=0.2, eta0=eta0).state
    comp = _run(vehicle, idle, {"buoyancy_depth": {"dB_dz": 0.3, "z0": 1.5}}, ballast=0.2, eta0=eta0).state
    z_b, z_c = base[:, IX["z"]], comp[:, IX["z"]]
    above = z_b < 1.45
    np.testing.assert_allclose(z_c[above], z_b[above], atol=1e-4)  # nothing changes above z0
    assert z_c[-1] > z_b[-1] + 0.3  # heavier below z0: sinks faster
    light = _run(vehicle, idle, {"buoyancy_offset": {"dB": 0.1}}, ballast=0.2, eta0=eta0).state
    rate_b = (z_b[-1] - z_b[-101]) / 10
    rate_l = (light[-1, IX["z"]] - light[-101, IX["z"]]) / 10
    assert rate_l == pytest.approx(rate_b * math.sqrt(0.1 / 0.2), rel=0.05)  # net weight halved, w ~ sqrt


def test_linear_damping_and_cg_offset(vehicle):
    base = _run(vehicle, SURGE).state
    lin = _run(vehicle, SURGE, {"linear_damping": {"Xu": -3.0}}).state
    assert lin[190, IX["u"]] < 0.95 * base[190, IX["u"]]
    idle = Schedule([0.0], [(0, 0, 0, 0)], 60.0)
    cg = _run(vehicle, idle, {"cg_offset": {"dx": 0.002}}).state
    # static trim with the weight 2 mm forward of the buoyancy: W (dx cos(theta) + zG sin(theta)) = 0, nose down
    assert np.mean(cg[-200:, IX["theta"]]) == pytest.approx(-math.atan(0.002 / vehicle.rg[2]), rel=0.03)


def test_effects_outside_the_library(vehicle):
    base = _run(vehicle, SURGE).state
    fin = _run(vehicle, SURGE, {"bent_fin": {"Muu": 2.0}}).state
    # M = Muu u|u| > 0 at speed: nose up (theta > 0 more), reverses astern
    assert fin[190, IX["theta"]] > base[190, IX["theta"]] + math.radians(0.5)
    bias = _run(vehicle, Schedule([0.0], [(0, 0, 0, 0)], 30.0), {"yaw_bias": {"N0": 0.05}}).state
    assert bias[-1, IX["r"]] > 0.01 and bias[-1, IX["psi"]] > 0.2
    dive = Schedule([0.0, 1.0], [(0, 0, 0, 0), (1.5, 1.5, 0.6, 0.6)], 30.0)
    b2 = _run(vehicle, dive).state
    lift = _run(vehicle, dive, {"hull_lift": {"Zuw": -20.0, "Muw": 2.0}}).state
    # Z = Zuw u w < 0 while descending forward: resists the descent
    assert lift[-1, IX["z"]] < b2[-1, IX["z"]] - 0.05


def test_surface_breach_raises(vehicle):
    up = Schedule([0.0], [(0, 0, -1.5, -1.5)], 30.0)
    with pytest.raises(SurfaceBreach, match="breaches the surface"):
        _run(vehicle, up, eta0=(0, 0, 0.5, 0, 0, 0))


# ---------------------------------------------------------------------- campaigns
@pytest.fixture(scope="module")
def camp(tmp_path_factory):
    out = tmp_path_factory.mktemp("truth_campaign")
    return campaign(out, effects={"thruster_lag": {"tau": 0.8}}, channels="nav", seed=3,
                    maneuvers=["surge", "descent"], noise=None)


def test_campaign_files_and_sidecars(camp):
    out = camp.out_dir
    assert [p.name for p in camp.recordings] == ["surge.csv", "descent.csv"]
    assert [p.parent.name for p in camp.holdout] == ["holdout", "holdout"]
    assert camp.truth_path == out / "truth" / "truth.json"
    for p in [*camp.recordings, *camp.holdout]:
        rec = read_recording(p)
        assert rec.measured == ["u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi"]
        side = json.loads(p.with_suffix(".json").read_text())
        assert set(side) <= {"ballast_N", "note"} and "ballast_N" in side
        assert rec.t[0] == 0.0 and rec.t[-1] >= 60.0
    # nothing outside truth/ mentions the truth
    outside = [p for p in out.rglob("*") if p.is_file() and "truth" not in p.relative_to(out).parts]
    assert len(outside) == 8
    for p in outside:
        if p.suffix == ".json":
            text = p.read_text()
            for word in ("tau", "thruster_lag", "initial_state", "noise", "eta", "seed"):
                assert word not in text, (p, word)
        else:
            assert p.read_text().splitlines()[0] == ("t,u,v,w,p,q,r,x,y,z,phi,theta,psi,"
                                                     "T_port,T_stbd,T_fore,T_aft"), p
    truth = json.loads(camp.truth_path.read_text())
    assert truth["effects"] == {"thruster_lag": {"tau": 0.8}}
    assert len(truth["recordings"]) == 2 and truth["recordings"][0]["initial_state"]["eta"][2] > 1.0
    assert set(truth["noise"]) == set(truth["channels"])


def test_campaign_logs_commanded_thrust_and_realistic_noise(camp):
    rec = read_recording(camp.recordings[0])
    true = np.genfromtxt(camp.out_dir / "truth" / "surge.csv", delimiter=",", names=True)
    assert np.array_equal(rec.t, true["t"])  # 10 Hz uniform, no jitter: the same grid
    # commanded (the schedule), not the lagged actual thrust
    np.testing.assert_array_equal(rec["T_port"], true["T_port"])
    assert np.max(np.abs(true["F_port"] - true["T_port"])) > 0.5
    res = {c: rec[c] - true[c] for c in ("z", "u", "theta", "x")}
    res["psi"] = (rec["psi"] - true["psi"] + np.pi) % (2 * np.pi) - np.pi
    want = {"z": 0.02, "u": 0.01, "theta": math.radians(0.3), "x": 0.05, "psi": math.radians(0.3)}
    for c, s in want.items():
        assert np.std(res[c]) == pytest.approx(s, rel=0.15), c
        assert abs(np.mean(res[c])) < 4 * s / math.sqrt(len(res[c]))
    assert np.all(np.abs(rec["psi"]) <= math.pi)


def test_campaign_reproducible_and_seeded(tmp_path):
    kw = dict(maneuvers=["zigzag"], channels="real", holdout=True)
    a = campaign(tmp_path / "a", seed=5, **kw)
    b = campaign(tmp_path / "b", seed=5, **kw)
    c = campaign(tmp_path / "c", seed=6, **kw)
    assert a.recordings[0].read_bytes() == b.recordings[0].read_bytes()
    assert a.holdout[0].read_bytes() == b.holdout[0].read_bytes()
    assert a.recordings[0].read_bytes() != c.recordings[0].read_bytes()
    assert a.recordings[0].read_bytes() != a.holdout[0].read_bytes()
    assert read_recording(a.recordings[0]).measured == ["u", "z", "theta", "psi"]


def test_logger_rates_jitter_heading_bias_unwrapped(tmp_path):
    narrow = Plan("narrow_turn", "Table 5-2 inputs", Schedule([0.0, 1.0], [(0, 0, 0, 0), (-1.5, 1.6, 0, 0)], 80.0),
                  [0, 0, 2.0, 0, 0, 3.0], [0.0] * 6)
    c = campaign(tmp_path, seed=2, maneuvers=[narrow], channels="ahrs", rates="logger", jitter=0.004,
                 heading="unwrapped", heading_bias=0.05, noise=0.0, holdout=False)
    rec = read_recording(c.recordings[0])
    assert rec.measured == ["p", "q", "r", "z", "phi", "theta", "psi"]
    n_z, n_psi = np.isfinite(rec["z"]).sum(), np.isfinite(rec["psi"]).sum()
    assert n_z == pytest.approx(80 * 5 + 1, abs=2) and n_psi == pytest.approx(80 * 20 + 1, abs=3)
    assert np.isnan(rec["z"]).sum() > 1000  # empty cells where the depth sensor has no sample
    assert np.all(np.diff(rec.t) > 0)
    dt = np.diff(rec.t[np.isfinite(rec["z"])])
    assert 0.001 < np.std(dt) < 0.01  # sample-time jitter
    psi = rec["psi"][np.isfinite(rec["psi"])]
    assert np.max(np.abs(np.diff(psi))) < 0.1 and np.ptp(psi) > 2 * math.pi  # continuous over full circles
    true = c.true_runs["fit/narrow_turn"]
    assert psi[0] - true.state[0, IX["psi"]] == pytest.approx(0.05, abs=0.02)  # the bias (no noise)


def test_coefficient_error_and_outside_effect_in_truth_only(tmp_path):
    c = campaign(tmp_path, seed=4, maneuvers=["descent"], channels="real", coefficient_error=0.1,
                 unknown="hull_lift:Zuw=-10,Muw=1", holdout=False)
    t = json.loads(c.truth_path.read_text())
    f = np.array(list(t["coefficient_factors"].values()))
    assert len(f) == 19 and np.all(np.abs(f - 1) >= 0.05 - 1e-12) and np.all(np.abs(f - 1) <= 0.1 + 1e-12)
    assert t["coefficients_true"]["Nrr"] == pytest.approx(t["coefficients_base"]["Nrr"] * t["coefficient_factors"]["Nrr"])
    assert t["unknown"] == {"hull_lift": {"Zuw": -10.0, "Muw": 1.0}} and t["effects"] == {}
    assert json.loads(c.recordings[0].with_suffix(".json").read_text())["ballast_N"] > 0.19


def test_custom_plan_and_hover(tmp_path, vehicle):
    plan = Plan("step", "one step", Schedule([0.0, 2.0], [(0, 0, 0, 0), (1, 1, 0, 0)], 12.0),
                [0, 0, 2.0, 0, 0, 0], [0.0] * 6)
    c = campaign(tmp_path, seed=0, maneuvers=[plan, "hover"], channels="real", holdout=False,
                 effects="buoyancy_offset:dB=0.1")
    assert [p.stem for p in c.recordings] == ["step", "hover"]
    hover = c.true_runs["fit/hover"]
    z_ref = json.loads(c.truth_path.read_text())["recordings"][1]["depth_hold"]
    assert abs(hover.state[-1, IX["z"]] - z_ref) < 0.1  # held against 0.1 N of extra buoyancy
    rec = read_recording(c.recordings[1])
    assert np.mean(rec["T_fore"][-100:]) > 0.02  # pushing down against the buoyancy, as commanded


def test_rerun_into_the_same_folder_removes_only_stale_recordings(tmp_path):
    keep = tmp_path / "notes.csv"
    keep.write_text("a,b\n1,2\n")
    campaign(tmp_path, seed=0, maneuvers=["zigzag", "descent"], channels="real")
    c = campaign(tmp_path, seed=0, maneuvers=["descent"], channels="real")
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["descent.csv", "notes.csv"]
    assert {p.name for p in c.removed} == {"zigzag.csv", "zigzag.json"}
    assert not (tmp_path / "holdout" / "zigzag.csv").exists() and not (tmp_path / "truth" / "zigzag.csv").exists()
    assert keep.read_text() == "a,b\n1,2\n"


def test_command_line(tmp_path, capsys):
    from autolycus_mj.truth.__main__ import main

    assert main([str(tmp_path), "--maneuvers", "descent", "--channels", "z,theta", "--no-holdout", "--seed", "1",
                 "--effects", "buoyancy_depth:dB_dz=0.2,z0=1.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    rec = read_recording(out["recordings"][0])
    assert rec.measured == ["z", "theta"] and out["holdout"] == []
    assert json.loads(Path(out["truth"]).read_text())["effects"]["buoyancy_depth"] == {"dB_dz": 0.2, "z0": 1.5}


def test_kinetic_energy_conserved_without_damping_and_gravity(vehicle):
    """Coriolis, centripetal and Munk terms do no work: with damping and restoring off, 1/2 nu' M nu stays."""
    from dataclasses import replace

    from autolycus_mj.truth import COEFFICIENT_NAMES, Dynamics

    coeffs = {k: (0.0 if k[1:] in ("uu", "vv", "ww", "pp", "qq", "rr") else v)
              for k, v in vehicle.coefficients.items()}
    assert sum(1 for k in COEFFICIENT_NAMES if coeffs[k] == 0.0) == 8  # Xuu Yvv Zww Kpp Mqq Mww Nrr Nvv
    free = replace(vehicle, coefficients=coeffs, g=0.0)
    nu0 = [0.2, -0.05, 0.08, 0.3, -0.1, 0.15]
    run = simulate(free, Schedule([0.0], [(0, 0, 0, 0)], 20.0), np.linspace(0, 20, 41),
                   eta0=[0, 0, 5.0, 0.1, -0.1, 0.5], nu0=nu0)
    m = Dynamics(free).m_total
    energy = np.einsum("ki,ij,kj->k", run.state[:, 6:], m, run.state[:, 6:]) / 2
    assert np.ptp(run.state[:, 6:], axis=0).max() > 0.05  # the motion is not trivial
    np.testing.assert_allclose(energy, energy[0], rtol=1e-6)
