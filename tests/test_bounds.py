"""The lower bound on the RMS tracking error from the vehicle's limits (envs/bounds.py)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import autolycus_mj.envs  # noqa: F401  (registers the tasks)
from autolycus_mj.envs.bounds import (
    AxisLimits,
    axis_limits,
    episode_error_bounds,
    error_lower_bound,
    reach,
    rms_bound,
    sway_coupling,
)
from autolycus_mj.envs.controllers import PIDDepth, PIDHeading, allocate_vertical, get_policy, thrust_limits_for
from autolycus_mj.envs.metrics import evaluate_policy, summarize

TIMES = np.arange(601) * 0.1


# ------------------------------------------------------------------ the axis model
def test_reach_matches_closed_forms():
    t = np.linspace(0.0, 20.0, 201)
    # no drag: x = v0 t + F t^2 / (2 M)
    a_pos, a_neg = reach(AxisLimits(10.0, 0.0, 0.0, 2.0, 1.0), 0.05, t)
    np.testing.assert_allclose(a_pos, 0.05 * t + 0.2 * t**2 / 2, atol=1e-9)
    np.testing.assert_allclose(a_neg, -0.05 * t + 0.1 * t**2 / 2, atol=1e-9)
    # quadratic drag from rest: v = V tanh(t / tau), V = sqrt(F / D), tau = M / sqrt(F D); x = V tau ln cosh(t / tau)
    m, d, f = 48.0, 250.0, 1.35
    v_top, tau = math.sqrt(f / d), m / math.sqrt(f * d)
    a_pos, _ = reach(AxisLimits(m, d, 0.0, f, 1.0), 0.0, t)
    np.testing.assert_allclose(a_pos, v_top * tau * np.log(np.cosh(t / tau)), rtol=1e-6, atol=1e-9)
    # a bias larger than the opposite force: the vehicle cannot move that way at all
    a_pos, a_neg = reach(AxisLimits(m, d, 0.0, 1.5, -0.2), 0.0, t)
    assert np.all(a_neg <= 1e-12) and a_neg[-1] < -0.4  # sinks at up to sqrt(0.2 / 250) = 0.028 m/s
    with pytest.raises(ValueError, match="sorted"):
        reach(AxisLimits(m, d, 0.0, f, f), 0.0, [1.0, 0.5])
    with pytest.raises(ValueError, match="inertia"):
        AxisLimits(0.0, d, 0.0, f, f)


def test_error_lower_bound_interval_and_wrap():
    a_pos, a_neg = np.array([0.0, 1.0, 3.0]), np.array([0.0, 0.5, 0.5])
    np.testing.assert_allclose(error_lower_bound(2.0, a_pos, a_neg), [2.0, 1.0, 0.0])
    np.testing.assert_allclose(error_lower_bound(-2.0, a_pos, a_neg), [2.0, 1.5, 1.5])
    # heading: an error of 170 deg can be closed the short way (170) or the long way (-190)
    lb = error_lower_bound(170.0, np.array([0.0, 100.0]), np.array([0.0, 185.0]), period=360.0)
    np.testing.assert_allclose(lb, [170.0, 5.0])
    assert rms_bound(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))


def test_axis_limits_use_the_episode_parameters_and_refuse_unmodelled_effects():
    env = gym.make("Autolycus-Depth-v1", randomize=True).unwrapped
    env.reset(seed=7)
    task = env.task
    lim = axis_limits(task, 0, "depth")
    g = task.effects[0].params("thrust_gain")
    c = task.coefficients[0]
    assert lim.push_pos == pytest.approx(g["gain_fore"] * 0.75 + g["gain_aft"] * 0.60 + task.ballast[0])
    assert lim.push_neg == pytest.approx(g["gain_fore"] * 0.643 + g["gain_aft"] * 0.514 - task.ballast[0])
    assert lim.inertia == pytest.approx(task._m_rb[2, 2] - c.Zwd) and lim.quad == pytest.approx(-c.Zww)
    h = axis_limits(task, 0, "heading")
    n_pos = 0.2 * (g["gain_port"] * 1.75 + g["gain_stbd"] * 1.5)  # port ahead, stbd astern
    n_neg = 0.2 * (g["gain_port"] * 1.5 + g["gain_stbd"] * 1.75)
    # the thrusters' yaw moment only: the sway-coupled allowance is added over time (sway_coupling)
    assert h is not None and h.push_pos == pytest.approx(n_pos) and h.push_neg == pytest.approx(n_neg)
    cp = sway_coupling(task, 0)
    assert cp.n_thrust == pytest.approx(max(n_pos, n_neg)) and cp.u0 == pytest.approx(abs(task.nu[0][0]))
    env2 = gym.make("Autolycus-Depth-v1", effects={"current": {"vx": 0.05, "vy": 0.0}}).unwrapped
    env2.reset(seed=7)
    assert axis_limits(env2.task, 0, "depth") is None
    assert np.all(np.isnan(episode_error_bounds(env2.task, [0], TIMES, "depth")))


# ------------------------------------------------------------------ no controller beats it
class _BangBangDepth(PIDDepth):
    """Bang-bang heave towards the time-optimal braking curve w_ref = sign(e) sqrt(2 a |e|), pitch held level
    (the allocation gives pitch priority): the most aggressive level depth change."""

    def __init__(self, *args, brake: float = 0.01, **kw):
        super().__init__(*args, **kw)
        self.brake = brake

    def vertical(self, obs, state):
        e, zdot = self.col(obs, "depth_error"), self.col(obs, "depth_rate")
        w_ref = np.sign(e) * np.sqrt(2 * self.brake * np.abs(e))
        m_des = -self.k_theta * self.col(obs, "pitch") - self.k_q * self.col(obs, "q")
        t_fore, t_aft, _ = allocate_vertical(1e4 * (w_ref - zdot), m_des, self.thrust_forward[2:],
                                             self.thrust_reverse[2:])
        return t_fore, t_aft


def _run(env_id: str, policy, n: int, seed: int):
    venv = gym.make_vec(env_id, num_envs=n, randomize=True)
    obs, info = venv.reset(seed=list(range(seed, seed + n)))
    task = venv.unwrapped.task
    lb = episode_error_bounds(task, np.arange(n), TIMES, "depth")
    snapshot = [(task.eta[i].copy(), task.nu[i].copy()) for i in range(n)]
    errs, pitch = [np.abs(info["depth_error"])], [np.abs(info["pitch"])]
    for _ in range(600):
        a, _ = policy.predict(obs)
        obs, _, term, trunc, info = venv.step(a)
        assert not term.any()
        errs.append(np.abs(info["depth_error"]))
        pitch.append(np.abs(info["pitch"]))
    # the bound relaxed to each episode's own pitch envelope (assumption 1 then holds exactly)
    max_pitch = np.max(pitch, axis=0)
    for i, (eta, nu) in enumerate(snapshot):
        task.eta[i], task.nu[i] = eta, nu
    relaxed = episode_error_bounds(task, np.arange(n), TIMES, "depth", pitch_allowance=max_pitch)
    venv.close()
    return np.array(errs).T, lb, relaxed


@pytest.mark.parametrize("env_id", ["Autolycus-Depth-v1", "Autolycus-Depth-v0"])
def test_no_controller_beats_the_depth_bound(env_id):
    limits = thrust_limits_for(env_id)
    for policy in (get_policy("pid", env_id), _BangBangDepth(thrust_limits=limits)):
        err, lb, relaxed = _run(env_id, policy, 8, 5000)
        # with the episode's pitch envelope allowed for, nothing gets below the bound
        assert np.all(err >= relaxed - 1e-5), float(np.max(relaxed - err))
        # the level bound (the one reported) holds to 2 mm: -u sin(theta) at 1-3 deg of pitch while cruising
        assert np.all(err >= lb - 2e-3), float(np.max(lb - err))
    # and the level bound is nearly tight: the bang-bang controller follows it within 10 % while it is at full
    # thrust (more than 0.5 m out; it brakes from about 0.25 m). The gap: holding pitch at zero moment it can use
    # only about 91 % of the vertical force the bound allows (0.75 + 0.48 of 0.75 + 0.60 N down).
    transit = lb > 0.5
    ratio = err[transit] / lb[transit]
    assert np.median(ratio) < 1.10 and ratio.min() > 0.99, (np.median(ratio), ratio.min())


def test_evaluation_reports_the_bound_and_the_excess():
    env_id = "Autolycus-Depth-v1"
    eps = evaluate_policy(env_id, get_policy("pid", env_id), episodes=4, env_kwargs={"randomize": True}, record=1)
    for e in eps:
        assert 0 < e["rms_error_bound"] <= e["rms_error"] + 1e-3
        assert e["excess_over_bound"] == pytest.approx(e["rms_error"] - e["rms_error_bound"])
    tr = eps[0]["trajectory"]
    assert np.all(np.abs(tr["error"]) >= tr["error_bound"] - 1e-3)
    s = summarize(eps)
    assert s["excess_over_bound"]["mean"] >= 0.0 and math.isfinite(s["rms_error_bound"]["mean"])
    # with an effect the bound does not model the numbers are NaN, not a wrong bound
    eps2 = evaluate_policy(env_id, get_policy("pid", env_id), episodes=1, record=0,
                           env_kwargs={"effects": {"buoyancy_depth": {"dB_dz": 0.1, "z0": 2.0}}})
    assert math.isnan(eps2[0]["rms_error_bound"]) and math.isnan(eps2[0]["excess_over_bound"])


def test_no_controller_beats_the_heading_bound():
    """Heading on randomised v1 episodes: the PID, the PID with its rate limit lifted, a bang-bang turn (full
    differential thrust towards the target, the short way) and a one-sided bang-bang turn (one thruster full
    ahead: the turn builds surge speed, and with it sway and the Munk moment). The bound includes the sway-coupled
    yaw moment N_x(t) (a sway-free one is beaten by 9 deg). It holds to 3e-4 rad (0.02 deg): the random start's
    roll and pitch rates (up to 0.02 rad/s) break the level assumption in the first second, where the sway
    allowance is still small (the largest breach measured 1.2e-4 rad, all in the first 1.1 s; from 2 s on 1e-6)."""
    env_id, n = "Autolycus-Heading-v1", 8
    venv = gym.make_vec(env_id, num_envs=n, randomize=True)
    for name in ("pid", "pid-fast", "bang-bang", "one-sided"):
        obs, info = venv.reset(seed=list(range(6000, 6000 + n)))
        lb = episode_error_bounds(venv.unwrapped.task, np.arange(n), TIMES, "heading")
        assert np.isfinite(lb[:, 0]).sum() >= 3  # most episodes have a bound (NaN where the balance diverges)
        pid = get_policy("pid", env_id) if name == "pid" else PIDHeading(r_max=0.2, k_psi=0.6)
        errs = [np.abs(info["heading_error"])]
        for _ in range(600):
            e = info["heading_error"]
            if name.startswith("pid"):
                a, _ = pid.predict(obs)
            else:
                a = np.zeros((n, 4), dtype=np.float32)
                a[:, 0], a[:, 1] = np.sign(e), -np.sign(e)
                if name == "one-sided":
                    a[:, 0], a[:, 1] = (e > 0), (e <= 0)
            obs, _, term, _, info = venv.step(a)
            errs.append(np.abs(info["heading_error"]))
        err = np.array(errs).T
        ok = np.isfinite(lb[:, 0])
        assert np.all(err[ok] >= lb[ok] - 3e-4), (name, float(np.max(lb[ok] - err[ok])))
        late = TIMES >= 2.0
        assert np.all(err[ok][:, late] >= lb[ok][:, late] - 1e-6), (name, float(np.max(lb[ok][:, late] - err[ok][:, late])))
    venv.close()
    eps = evaluate_policy(env_id, get_policy("pid", env_id), episodes=2, record=0, env_kwargs={"randomize": True})
    s = summarize(eps)
    assert 0.0 <= s["bounded_fraction"] <= 1.0
