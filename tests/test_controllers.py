"""Classical baselines, metrics, evaluation and the evaluate CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import autolycus_mj.envs  # noqa: F401  (registers the tasks)
from autolycus_mj.envs.base import obs_index
from autolycus_mj.envs.controllers import (
    POLICIES,
    PIDDepth,
    PIDHeading,
    RandomPolicy,
    ThesisDepthControl,
    ThesisDepthPitchControl,
    ZeroPolicy,
    allocate_horizontal,
    allocate_vertical,
    check_env_id,
    get_policy,
    register_policy,
)
from autolycus_mj.envs.depth import DEPTH_OBS_NAMES
from autolycus_mj.envs.heading import HEADING_OBS_NAMES
from autolycus_mj.envs.metrics import episode_metrics, evaluate_policy, summarize

IX = obs_index(DEPTH_OBS_NAMES)


def _obs(names=DEPTH_OBS_NAMES, **values: float) -> np.ndarray:
    ix = obs_index(names)
    o = np.zeros(len(names), dtype=np.float32)
    for k, v in values.items():
        o[ix[k]] = v
    return o


# ------------------------------------------------------------------ the thesis's controllers
@pytest.mark.parametrize(
    "z, z_cmd, q, u_cmd, expected_n",
    [
        # depth_cmd = clip(0.1 (12 - 10)) = 0.2; pitch_cmd = (0 - 10) + 100 (0.001) = -9.9
        # Taft = clip(0.2 - 9.9) = -1.75, Tfore = clip(0.2 + 9.9) = +1.75; Tport = Tstbd = 0.2 (speed as N)
        (10.0, 12.0, 0.001, 0.2, [0.2, 0.2, 1.75, -1.75]),
        # depth_cmd = 0.25; pitch_cmd = -0.5 - 0.4 = -0.9; Taft = -0.65, Tfore = 1.15
        (0.5, 3.0, -0.004, 0.0, [0.0, 0.0, 1.15, -0.65]),
        # depth_cmd = clip(2.47) = 1; pitch_cmd = -0.3 + 0.2 = -0.1; Taft = 0.9, Tfore = 1.1
        (0.3, 25.0, 0.002, 0.1, [0.1, 0.1, 1.1, 0.9]),
        # depth_cmd = clip(-0.5) = -0.5; pitch_cmd = -1 + 1 = 0; Taft = Tfore = -0.5
        (1.0, -4.0, 0.01, 0.25, [0.25, 0.25, -0.5, -0.5]),
    ],
)
def test_thesis_depth_control_matches_the_matlab(z, z_cmd, q, u_cmd, expected_n):
    c = ThesisDepthControl()
    obs = _obs(depth=z, depth_error=z_cmd - z, q=q, target_speed=u_cmd, pitch=0.3)  # pitch is ignored (sic)
    action, state = c.predict(obs)
    assert state is None
    np.testing.assert_allclose(action * 1.75, expected_n, atol=2e-6)
    # theta does not enter: the MATLAB's pitch error uses z
    a2, _ = c.predict(_obs(depth=z, depth_error=z_cmd - z, q=q, target_speed=u_cmd, pitch=-0.3))
    np.testing.assert_array_equal(a2, action)


@pytest.mark.parametrize(
    "z, z_cmd, theta_deg, expected_n",
    [
        (9.0, 10.0, 0.0, [0.0, 0.0, 0.0, 1.75]),  # too shallow: aft down; pitch in band
        (10.5, 10.0, 3.0, [0.0, 0.0, -1.75, -1.75]),  # too deep: aft up; nose up > 2 deg: fore -Tforce
        (10.05, 10.0, -2.5, [0.0, 0.0, 1.75, 0.0]),  # depth in band; nose down < -2 deg: fore +Tforce
        (10.0, 10.0, 1.9, [0.0, 0.0, 0.0, 0.0]),  # both in band
    ],
)
def test_thesis_depth_pitch_control_matches_the_matlab(z, z_cmd, theta_deg, expected_n):
    c = ThesisDepthPitchControl()
    action, _ = c.predict(_obs(depth=z, depth_error=z_cmd - z, pitch=math.radians(theta_deg)))
    np.testing.assert_allclose(action * 1.75, expected_n, atol=2e-6)
    fixed, _ = ThesisDepthPitchControl(pitch_sign=-1.0).predict(
        _obs(depth=z, depth_error=z_cmd - z, pitch=math.radians(theta_deg))
    )
    np.testing.assert_allclose(fixed[2] * 1.75, -expected_n[2], atol=2e-6)


def test_batched_predict_equals_single_and_state_handling():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, len(HEADING_OBS_NAMES))).astype(np.float32)
    for c in (ThesisDepthControl(HEADING_OBS_NAMES), ThesisDepthPitchControl(HEADING_OBS_NAMES),
              PIDDepth(HEADING_OBS_NAMES), PIDHeading()):
        batch, st = c.predict(obs, state=None, episode_start=np.ones(5, bool))
        assert batch.shape == (5, 4) and batch.dtype == np.float32
        assert np.all(np.abs(batch) <= 1.0)
        for i in range(5):
            single, _ = type(c)(HEADING_OBS_NAMES).predict(obs[i])
            np.testing.assert_allclose(single, batch[i], atol=1e-6)
    pid = PIDDepth()
    o = _obs(depth_error=0.1)  # inside the integration window: the integrator grows
    _, s1 = pid.predict(o, state=np.zeros((1, 3)))
    _, s2 = pid.predict(o, state=s1)
    assert s2[0, 0] > s1[0, 0] > 0
    _, s3 = pid.predict(o, state=s2, episode_start=np.array([True]))
    np.testing.assert_allclose(s3, s1)
    far = _obs(depth_error=3.0)  # outside the window: no wind-up during the transit
    _, s4 = pid.predict(far, state=np.zeros((1, 3)))
    assert s4[0, 0] == 0.0


def test_allocation_respects_saturation_and_is_exact_when_feasible():
    rng = np.random.default_rng(1)
    z = rng.uniform(-6, 6, 500)
    m = rng.uniform(-3, 3, 500)
    tf, ta, zu = allocate_vertical(z, m, 1.75)
    assert np.all(np.abs(tf) <= 1.75 + 1e-9) and np.all(np.abs(ta) <= 1.75 + 1e-9)
    m_got = ta * 0.510 - tf * 0.327
    feasible = np.abs(m) <= 1.75 * 0.837
    np.testing.assert_allclose(m_got[feasible], m[feasible], atol=1e-9)  # pitch has priority
    np.testing.assert_allclose(tf + ta, zu, atol=1e-9)
    small = (np.abs(z) < 0.5) & (np.abs(m) < 0.3)
    np.testing.assert_allclose(zu[small], z[small], atol=1e-12)
    x = rng.uniform(-5, 5, 500)
    n = rng.uniform(-1, 1, 500)
    tp, ts, xu = allocate_horizontal(x, n, 1.75)
    assert np.all(np.abs(tp) <= 1.75 + 1e-9) and np.all(np.abs(ts) <= 1.75 + 1e-9)
    ok = np.abs(n) <= 0.7
    np.testing.assert_allclose(((tp - ts) * 0.2)[ok], n[ok], atol=1e-9)  # yaw has priority
    np.testing.assert_allclose(tp + ts, xu, atol=1e-9)


def test_pid_heading_turns_the_short_way_round():
    c = PIDHeading()
    for e_deg, sign in ((179.0, 1.0), (-179.0, -1.0), (30.0, 1.0), (-30.0, -1.0)):
        e = math.radians(e_deg)
        a, _ = c.predict(_obs(HEADING_OBS_NAMES, sin_heading_error=math.sin(e), cos_heading_error=math.cos(e),
                              target_speed=0.1))
        # positive error: turn to starboard (r > 0) -> port thrust above starboard
        assert np.sign(a[0] - a[1]) == sign


# ------------------------------------------------------------------ closed loop
def test_pid_beats_the_thesis_controller_on_depth():
    pid = evaluate_policy("Autolycus-Depth-v0", get_policy("pid", "Autolycus-Depth-v0"), episodes=4, record=0)
    thesis = evaluate_policy("Autolycus-Depth-v0", get_policy("thesis", "Autolycus-Depth-v0"), episodes=4, record=0)
    sp, st = summarize(pid), summarize(thesis)
    assert sp["rms_error"]["mean"] < st["rms_error"]["mean"]
    assert sp["terminated_fraction"] == 0.0 and sp["settled_fraction"] == 1.0
    assert sp["rms_error_last"]["mean"] < 0.05 and sp["overshoot"]["mean"] < 0.1
    # as written, the thesis's controller pitches the vehicle past the attitude limit
    assert st["terminated_fraction"] == 1.0


def test_pid_heading_holds_heading_and_depth_with_randomisation():
    res = evaluate_policy("Autolycus-Heading-v0", get_policy("pid", "Autolycus-Heading-v0"), episodes=4,
                          env_kwargs={"randomize": True}, record=1)
    s = summarize(res)
    assert s["terminated_fraction"] == 0.0 and s["settled_fraction"] == 1.0
    assert s["rms_error_last"]["mean"] < 1.0  # deg
    tr = res[0]["trajectory"]
    assert np.max(np.abs(tr["target_depth"] - tr["eta"][:, 2])) < 0.3


def test_thesis_bang_bang_signs_destabilise_pitch_in_our_model():
    res = evaluate_policy("Autolycus-Depth-v0", ThesisDepthPitchControl(), episodes=3, record=3)
    assert all(r["terminated"] for r in res)
    assert all(abs(r["trajectory"]["eta"][-1, 4]) > math.radians(60) for r in res)


# ------------------------------------------------------------------ metrics
def test_episode_metrics_on_a_hand_made_signal():
    dt = 0.5
    t = np.arange(9) * dt
    e = np.array([1.0, 0.6, 0.2, -0.15, -0.05, 0.02, 0.0, 0.01, 0.0])
    pitch = np.full(9, math.radians(2.0))
    thrust = np.ones((8, 4)) * 0.5
    m = episode_metrics(t, e, pitch, thrust, np.zeros(9), np.ones(8), dt=dt, band=0.1, terminated=False)
    assert m["settling_time"] == pytest.approx(2.0)  # last sample outside the band is t = 1.5 (-0.15)
    assert m["overshoot"] == pytest.approx(0.15)
    assert m["rms_error"] == pytest.approx(math.sqrt(np.mean(e**2)))
    assert m["rms_pitch"] == pytest.approx(2.0)
    assert m["effort"] == pytest.approx(8 * 4 * 0.5 * dt)
    assert m["final_abs_error"] == 0.0 and m["length"] == 8 and m["return"] == 8.0
    m2 = episode_metrics(t, e, pitch, thrust, np.zeros(9), np.ones(8), dt=dt, band=0.1, terminated=True)
    assert math.isnan(m2["settling_time"])
    s = summarize([m, m2])
    assert s["settled_fraction"] == 0.5 and s["settling_time"]["mean"] == pytest.approx(2.0)


def test_evaluate_policy_is_reproducible_and_uses_held_out_seeds():
    a = evaluate_policy("Autolycus-Depth-v0", PIDDepth(), episodes=3, seed=5, record=0)
    b = evaluate_policy("Autolycus-Depth-v0", PIDDepth(), episodes=3, seed=5, record=0, batch_size=2)
    assert [r["seed"] for r in a] == [5, 6, 7]
    for x, y in zip(a, b, strict=True):
        assert x["rms_error"] == pytest.approx(y["rms_error"], abs=1e-9)
    c = evaluate_policy("Autolycus-Depth-v0", ZeroPolicy(), episodes=2, record=0)
    assert c[0]["seed"] == 1_000_000 and c[0]["effort"] == 0.0


# ------------------------------------------------------------------ registry and CLI
def test_registry():
    assert {"pid", "thesis", "thesis-bangbang", "random", "zero"} <= set(POLICIES)
    assert isinstance(get_policy("pid", "Autolycus-Heading-v0"), PIDHeading)
    assert isinstance(get_policy("pid", "Autolycus-Depth-v0"), PIDDepth)
    assert isinstance(get_policy("random", "Autolycus-Depth-v0", seed=1), RandomPolicy)
    with pytest.raises(ValueError, match="known policies: .*pid"):
        get_policy("pdi", "Autolycus-Depth-v0")
    with pytest.raises(ValueError, match="did you mean 'Autolycus-Depth-v0'"):
        check_env_id("Autolycus-Depht-v0")
    register_policy("test-zero", lambda env_id, **kw: ZeroPolicy())
    try:
        assert isinstance(get_policy("test-zero", "Autolycus-Depth-v0"), ZeroPolicy)
        with pytest.raises(ValueError, match="already registered"):
            register_policy("test-zero", lambda env_id, **kw: ZeroPolicy())
    finally:
        POLICIES.pop("test-zero", None)


def test_evaluate_cli(tmp_path, capsys):
    from autolycus_mj.cli import main

    out = tmp_path / "ev.json"
    plots = tmp_path / "plots"
    rc = main(["evaluate", "--policy", "pid", "thesis", "--episodes", "2", "--json", str(out), "--plots", str(plots)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "pid" in text and "thesis" in text and "RMS err (m)" in text
    doc = json.loads(out.read_text())
    assert set(doc["policies"]) == {"pid", "thesis"} and len(doc["policies"]["pid"]["episodes"]) == 2
    assert (plots / "error_distribution.png").stat().st_size > 0
    assert (plots / "example_episode.png").stat().st_size > 0
    assert main(["evaluate", "--policy", "nope", "--episodes", "1"]) == 1
    assert "known policies" in capsys.readouterr().err
    assert main(["evaluate", "--env", "Autolycus-Heding-v0", "--episodes", "1"]) == 1
    assert "did you mean 'Autolycus-Heading-v0'" in capsys.readouterr().err


def test_evaluate_cli_rerun_hook(tmp_path):
    pytest.importorskip("rerun")
    from autolycus_mj.cli import main

    rrd = tmp_path / "ep.rrd"
    assert main(["evaluate", "--env", "Autolycus-Heading-v0", "--episodes", "1", "--rerun", str(rrd)]) == 0
    assert rrd.stat().st_size > 0


def test_episode_recording_columns():
    from autolycus_mj.envs.cli import episode_recording

    res = evaluate_policy("Autolycus-Depth-v0", PIDDepth(), episodes=1, record=1)
    rec = episode_recording(res[0], "Autolycus-Depth-v0", "pid")
    n = res[0]["length"] + 1
    assert len(rec) == n
    for col in ("depth_cmd", "heading_cmd", "error", "reward", "reward_depth", "z", "theta", "T_aft"):
        assert len(rec[col]) == n
    np.testing.assert_allclose(rec["depth_cmd"] - rec["z"], rec["error"], atol=1e-9)


# ------------------------------------------------------------------ asymmetric limits (issue #11, v1)
def test_asymmetric_allocation_stays_within_forward_and_reverse_limits():
    rng = np.random.default_rng(2)
    z, m = rng.uniform(-3, 3, 2000), rng.uniform(-1.5, 1.5, 2000)
    fwd, rev = (0.75, 0.60), (0.643, 0.514)
    tf, ta, zu = allocate_vertical(z, m, fwd, rev)
    assert np.all(tf <= 0.75 + 1e-9) and np.all(tf >= -0.643 - 1e-9)
    assert np.all(ta <= 0.60 + 1e-9) and np.all(ta >= -0.514 - 1e-9)
    np.testing.assert_allclose(tf + ta, zu, atol=1e-9)
    m_got = ta * 0.510 - tf * 0.327
    feasible = (m >= -(0.514 * 0.510 + 0.75 * 0.327)) & (m <= 0.60 * 0.510 + 0.643 * 0.327)
    np.testing.assert_allclose(m_got[feasible], m[feasible], atol=1e-9)  # pitch has priority
    # the full down force is reachable at zero moment only up to what both can give with M = 0
    tf0, ta0, z0 = allocate_vertical(np.array([5.0, -5.0]), np.zeros(2), fwd, rev)
    assert z0[0] > 1.0 and z0[1] < -0.9
    x, n = rng.uniform(-4, 4, 2000), rng.uniform(-0.8, 0.8, 2000)
    tp, ts, xu = allocate_horizontal(x, n, (1.75, 1.75), (1.5, 1.5))
    assert np.all(tp <= 1.75 + 1e-9) and np.all(tp >= -1.5 - 1e-9)
    assert np.all(ts <= 1.75 + 1e-9) and np.all(ts >= -1.5 - 1e-9)
    ok = np.abs(n) <= 3.25 * 0.2
    np.testing.assert_allclose(((tp - ts) * 0.2)[ok], n[ok], atol=1e-9)
    np.testing.assert_allclose(tp + ts, xu, atol=1e-9)
    # symmetric limits give exactly the old allocation
    for args in ((z, m), ):
        np.testing.assert_array_equal(np.array(allocate_vertical(*args, 1.75)),
                                      np.array(allocate_vertical(*args, 1.75, 1.75)))


def test_controllers_use_the_limits_of_the_env_they_drive():
    from autolycus_mj.envs.controllers import thrust_limits_for

    f1, r1 = thrust_limits_for("Autolycus-Depth-v1")
    np.testing.assert_allclose(f1, [1.75, 1.75, 0.75, 0.60])
    np.testing.assert_allclose(r1, [1.5, 1.5, 0.643, 0.514])
    f0, r0 = thrust_limits_for("Autolycus-Depth-v0")
    np.testing.assert_allclose(f0, 1.75)
    np.testing.assert_allclose(r0, 1.75)
    for env_id in ("Autolycus-Depth-v1", "Autolycus-Heading-v1"):
        pid = get_policy("pid", env_id)
        np.testing.assert_allclose(pid.thrust_forward, f1)
        np.testing.assert_allclose(pid.thrust_reverse, r1)
    # a large depth error saturates the vertical thrusters at their v1 limits exactly (action +-1, not beyond)
    pid = get_policy("pid", "Autolycus-Depth-v1")
    a, _ = pid.predict(_obs(depth_error=3.0, target_speed=0.0), state=np.zeros((1, 3)))
    t = np.where(a >= 0, a * f1, a * r1)
    # level (no pitch moment asked): the fore thruster at its 0.75 N limit, the aft at the zero-moment share
    assert abs(t[2] - 0.75) < 1e-6 and abs(t[3] * 0.510 - t[2] * 0.327) < 1e-6
    assert np.all(np.abs(a) <= 1.0)
    with pytest.raises(ValueError, match="thrust limits"):
        PIDDepth(thrust_limits=([1.0, 1.0, 0.0, 1.0], [1.0] * 4))


def test_pid_on_v1_settles_depth_and_heading():
    for env_id in ("Autolycus-Depth-v1", "Autolycus-Heading-v1"):
        s = summarize(evaluate_policy(env_id, get_policy("pid", env_id), episodes=4,
                                      env_kwargs={"randomize": True}, record=0))
        assert s["terminated_fraction"] == 0.0 and s["settled_fraction"] == 1.0, (env_id, s)
