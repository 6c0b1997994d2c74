"""The Gymnasium tasks: API conformance, determinism, rewards, termination, batching, SB3 adapter."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import autolycus_mj.envs as envs_pkg
from autolycus_mj.envs.base import obs_index
from autolycus_mj.envs.depth import DepthEnv
from autolycus_mj.envs.heading import HeadingEnv
from autolycus_mj.envs.vector import DepthVectorEnv, HeadingVectorEnv
from autolycus_mj.simulator import SimulationDiverged

IDS = ("Autolycus-Depth-v0", "Autolycus-Heading-v0")
REPO = Path(__file__).resolve().parents[1]

# warnings gymnasium's checker is allowed to raise, by message; anything else fails the test
ACCEPTED_WARNINGS = (
    "A Box observation space minimum value is -infinity",  # observations are physical, unbounded by design
    "A Box observation space maximum value is infinity",
)


def _make(env_id: str, **kw):
    return gym.make(env_id, **kw)


# ------------------------------------------------------------------ registration
def test_register_envs_is_idempotent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        envs_pkg.register_envs()
        envs_pkg.register_envs()
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 600
        assert spec.vector_entry_point is not None


def _run_fresh(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)


def test_make_with_module_prefix_envs_package():
    r = _run_fresh(
        "import gymnasium as gym\n"
        "env = gym.make('autolycus_mj.envs:Autolycus-Heading-v0'); env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__)"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "HeadingEnv"


def test_make_after_importing_autolycus_mj():
    r = _run_fresh(
        "import gymnasium as gym\n"
        "env = gym.make('autolycus_mj:Autolycus-Depth-v0'); env.reset(seed=0)\n"
        "import autolycus_mj\n"
        "env2 = gym.make('Autolycus-Heading-v0'); env2.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, type(env2.unwrapped).__name__)"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "DepthEnv HeadingEnv"


# ------------------------------------------------------------------ API conformance
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = _make(env_id, randomize=True, obs_noise=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ACCEPTED_WARNINGS)]
    assert not unexpected, unexpected
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_and_control_period(env_id):
    env = _make(env_id)
    u = env.unwrapped
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.observation_space.shape == (len(u.OBS_NAMES),)
    assert env.observation_space.dtype == np.float32
    assert u.frame_skip == 10 and u.sim.dt == pytest.approx(0.01) and u.dt == pytest.approx(0.1)
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    t0 = u.sim.t
    env.step(np.zeros(4))
    assert u.sim.t - t0 == pytest.approx(0.1)
    env2 = _make(env_id, control_dt=0.2)
    assert env2.unwrapped.frame_skip == 20
    with pytest.raises(ValueError, match="whole number"):
        _make(env_id, control_dt=0.015)


def test_docstrings_document_the_tables():
    for cls in (DepthEnv, HeadingEnv):
        doc = cls.__doc__ or ""
        for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                        "## Starting State", "## Episode End", "## Arguments", "## Version History"):
            assert section in doc, (cls.__name__, section)
        for name in cls.OBS_NAMES:
            if not name.startswith("prev_action_") or cls is DepthEnv:
                assert f"`{name}`" in doc or name in ("p", "q", "r"), (cls.__name__, name)
        for term in cls.REWARD_TERMS:
            assert term in doc, (cls.__name__, term)


# ------------------------------------------------------------------ determinism, randomisation
def _rollout(env, seed: int, steps: int, action_seed: int = 0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    traj = [obs]
    rewards = []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 4))
        traj.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(traj), np.array(rewards)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_trajectory(env_id):
    a = _rollout(_make(env_id, randomize=True), seed=11, steps=80)
    b = _rollout(_make(env_id, randomize=True), seed=11, steps=80)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = _rollout(_make(env_id, randomize=True), seed=12, steps=80)
    assert not np.array_equal(a[0][0], c[0][0])


def test_start_states_and_parameters_differ_across_seeds():
    env = _make("Autolycus-Depth-v0", randomize=True)
    starts, targets, ballasts, coeffs = [], [], [], []
    for s in range(6):
        _, info = env.reset(seed=s)
        starts.append(info["eta"].copy())
        targets.append((info["target_depth"], info["target_speed"]))
        ballasts.append(info["ballast"])
        coeffs.append(env.unwrapped.task.coefficients[0].as_dict()["Zww"])
    starts = np.array(starts)
    assert len({round(float(z), 9) for z in starts[:, 2]}) == 6
    assert len({round(float(p), 9) for p in starts[:, 5]}) == 6
    assert len(set(targets)) == 6 and len(set(ballasts)) == 6 and len(set(coeffs)) == 6
    lo, hi = env.unwrapped.task.depth_range
    assert np.all((starts[:, 2] >= lo) & (starts[:, 2] <= hi))
    assert np.all(np.abs(starts[:, 3:5]) <= math.radians(3.0) + 1e-12)
    assert all(abs(ballast) <= 0.3 for ballast in ballasts)


def test_randomized_coefficients_stay_physical():
    from autolycus_mj.envs.base import sample_coefficients
    from autolycus_mj.vehicle import NEGATIVE_COEFFICIENTS, load_vehicle

    v = load_vehicle()
    env = _make("Autolycus-Depth-v0", randomize=True)
    m_rb = env.unwrapped.sim.rigid.mass_matrix()
    rng = np.random.default_rng(0)
    strip, final = v.coefficients("strip").as_dict(), v.coefficients("final").as_dict()
    for _ in range(200):
        c = sample_coefficients(rng, v.coefficients("strip"), v.coefficients("final"), m_rb).as_dict()
        for k in NEGATIVE_COEFFICIENTS:
            assert c[k] <= -0.5 * min(abs(strip[k]), abs(final[k])) + 1e-15, k
        m = m_rb + v.coefficients("final").replace(**c).added_mass_matrix()
        assert np.linalg.eigvalsh(0.5 * (m + m.T)).min() > 0


@pytest.mark.parametrize("env_id", IDS)
def test_heading_and_depth_targets_and_wraparound(env_id):
    env = _make(env_id)
    ix = obs_index(env.unwrapped.OBS_NAMES)
    for s in range(5):
        obs, info = env.reset(seed=s)
        assert -math.pi <= info["target_heading"] < math.pi
        assert obs[ix["depth_error"]] == pytest.approx(info["target_depth"] - info["depth"], abs=1e-5)
        if env_id == "Autolycus-Heading-v0":
            assert info["target_depth"] == pytest.approx(info["depth"])
            e = math.atan2(obs[ix["sin_heading_error"]], obs[ix["cos_heading_error"]])
            assert e == pytest.approx(info["heading_error"], abs=1e-5)
            assert -math.pi <= info["heading_error"] < math.pi
        else:
            assert abs(info["depth_error"]) <= 4.0 + 1e-12


# ------------------------------------------------------------------ rewards
@pytest.mark.parametrize("env_id", IDS)
def test_reward_is_sum_of_terms(env_id):
    env = _make(env_id, randomize=True, obs_noise=1.0)
    u = env.unwrapped
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(60):
        a = rng.uniform(-1.2, 1.2, 4)
        _, r, term, _, info = env.step(a)
        total = 0.0
        for k in u.REWARD_TERMS:
            total += info[k]
        assert r == total
        assert set(u.REWARD_TERMS) <= set(info)
        r2, terms2 = u._get_rew(info["eta"], info["nu"], np.clip(a, -1, 1), term)
        assert r2 == pytest.approx(r, rel=1e-12, abs=1e-12)
        assert terms2 == pytest.approx({k: info[k] for k in u.REWARD_TERMS})
        if term:
            break


def test_reward_terms_signs_and_precision_bonus():
    env = _make("Autolycus-Depth-v0")
    u = env.unwrapped
    _, info = env.reset(seed=0)
    eta, nu = info["eta"].copy(), info["nu"].copy()
    zt = info["target_depth"]
    eta_on = eta.copy()
    eta_on[2] = zt
    eta_off = eta.copy()
    eta_off[2] = zt + 2.0
    r_on, t_on = u._get_rew(eta_on, nu, np.zeros(4), False)
    r_off, t_off = u._get_rew(eta_off, nu, np.zeros(4), False)
    assert t_on["reward_precision"] == pytest.approx(1.0) and t_on["reward_depth"] == 0.0
    assert t_off["reward_depth"] == pytest.approx(-0.4) and t_off["reward_precision"] < 1e-6
    assert r_on > r_off
    _, t_term = u._get_rew(eta_on, nu, np.ones(4), True)
    assert t_term["reward_termination"] == -100.0 and t_term["reward_alive"] == 0.0
    assert t_term["reward_effort"] == pytest.approx(-0.05)


def test_heading_training_options_shape_reward_and_starts_only_when_set():
    """heading_power and large_turn_prob (training options): at their defaults the episodes and rewards are
    the task's own, bit for bit; heading_power 2 squares the error term; large_turn_prob 1 starts every
    episode 150-180 deg off; out-of-range values are refused naming the argument."""
    plain = _make("Autolycus-Heading-v0")
    default = _make("Autolycus-Heading-v0", heading_power=1.0, large_turn_prob=0.0)
    squared = _make("Autolycus-Heading-v0", heading_power=2.0)
    large = _make("Autolycus-Heading-v0", large_turn_prob=1.0)
    a = np.array([0.6, -0.4, 0.1, 0.0])
    for s in range(6):
        o1, i1 = plain.reset(seed=s)
        o2, i2 = default.reset(seed=s)
        o3, _ = squared.reset(seed=s)
        assert np.array_equal(o1, o2) and np.array_equal(o1, o3) and i1["heading_error"] == i2["heading_error"]
        _, r1, *_, j1 = plain.step(a)
        _, r2, *_, j2 = default.step(a)
        _, _, *_, j3 = squared.step(a)
        assert r1 == r2 and j1["reward_heading"] == j2["reward_heading"]
        e = abs(j1["heading_error"]) / math.pi
        assert j1["reward_heading"] == pytest.approx(-e) and j3["reward_heading"] == pytest.approx(-(e**2))
        _, il = large.reset(seed=s)
        assert 150.0 <= math.degrees(abs(il["heading_error"])) <= 180.0
    for bad in ({"heading_power": 0.0}, {"heading_power": math.nan}, {"large_turn_prob": 1.5}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            _make("Autolycus-Heading-v0", **bad)


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(env_id, bad):
    env = _make(env_id).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite action"):
        env.step(np.array([0.0, bad, 0.0, 0.0]))
    venv = gym.make_vec(env_id, num_envs=2)
    venv.reset(seed=0)
    a = np.zeros((2, 4))
    a[1, 2] = bad
    with pytest.raises(ValueError, match="non-finite action"):
        venv.step(a)


def test_out_of_range_actions_are_clipped():
    a = _make("Autolycus-Depth-v0").unwrapped
    b = _make("Autolycus-Depth-v0").unwrapped
    a.reset(seed=2)
    b.reset(seed=2)
    for _ in range(5):
        oa = a.step(np.array([5.0, -7.0, 1.5, -1.0001]))[0]
        ob = b.step(np.array([1.0, -1.0, 1.0, -1.0]))[0]
    np.testing.assert_array_equal(oa, ob)
    assert np.allclose(a.task.command[0], [1.75, -1.75, 1.75, -1.75])


def test_thruster_conventions():
    env = _make("Autolycus-Depth-v0").unwrapped
    _, info = env.reset(seed=4)
    z0 = info["depth"]
    for _ in range(50):
        _, _, _, _, info = env.step(np.array([0.0, 1.0, 0.0, 0.0]))  # starboard only
    assert info["nu"][5] < 0  # turns to port
    for _ in range(50):
        _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0, 1.0]))  # both vertical down
    assert info["depth"] > z0


# ------------------------------------------------------------------ robustness and termination
@pytest.mark.parametrize("env_id", IDS)
def test_observations_finite_under_random_and_bang_bang(env_id):
    venv = gym.make_vec(env_id, num_envs=16, randomize=True, obs_noise=1.0)
    obs, _ = venv.reset(seed=100)
    rng = np.random.default_rng(0)
    diverged = 0
    bang = np.sign(rng.uniform(-1, 1, (16, 4)))
    for k in range(1200):
        if k % 600 < 300:
            a = rng.uniform(-1, 1, (16, 4))
        else:
            if k % 25 == 0:
                bang = np.sign(rng.uniform(-1, 1, (16, 4)))
            a = bang
        obs, r, term, trunc, info = venv.step(a)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
        diverged += int(np.sum(info["diverged"] & info["_diverged"]))
    assert diverged == 0


def test_surfacing_terminates_with_penalty():
    env = _make("Autolycus-Depth-v0", depth_range=(0.5, 0.6))
    env.reset(seed=0)
    for k in range(400):
        _, r, term, trunc, info = env.step(np.array([0.0, 0.0, -1.0, -1.0]))
        if term:
            break
    assert term and info["surfaced"] and not info["diverged"] and not trunc
    assert info["reward_termination"] == -100.0 and info["reward_alive"] == 0.0
    assert k < 200


def test_time_limit_truncates():
    env = _make("Autolycus-Depth-v0", max_episode_steps=7)
    env.reset(seed=0)
    for k in range(7):
        _, _, term, trunc, _ = env.step(np.zeros(4))
    assert trunc and not term


def test_divergence_terminates_that_vehicle_only(monkeypatch):
    clean = DepthVectorEnv(3)
    faulty = DepthVectorEnv(3)
    clean.reset(seed=7)
    faulty.reset(seed=7)
    sim = faulty.task.sim
    original = sim.step
    calls = {"n": 0}

    def step_with_fault(nsteps=1):
        calls["n"] += 1
        if calls["n"] == 2:  # second control step: vehicle 1 "diverges" mid-period
            original(3)
            eta, nu = sim.state()
            raise SimulationDiverged(sim.t, 1, eta[1], nu[1], "injected")
        original(nsteps)

    monkeypatch.setattr(sim, "step", step_with_fault)
    a = np.full((3, 4), 0.3)
    for k in range(4):
        oc, rc, tc, _, ic = clean.step(a)
        of, rf, tf, _, inf = faulty.step(a)
        if k == 0:
            np.testing.assert_array_equal(of, oc)
        if k == 1:
            prev_obs = of
            assert inf["diverged"].tolist() == [False, True, False]
            assert tf.tolist() == [False, True, False]
            assert rf[1] == -100.0 and inf["reward_termination"][1] == -100.0
            assert np.all(np.isfinite(of))
        if k >= 1:
            np.testing.assert_allclose(of[[0, 2]], oc[[0, 2]], rtol=0, atol=1e-6)
            np.testing.assert_allclose(rf[[0, 2]], rc[[0, 2]], rtol=0, atol=1e-9)
    assert prev_obs.shape == (3, 15)


# ------------------------------------------------------------------ batched == single
def _compare_batched_with_sync(env_id: str, mode: AutoresetMode, steps: int = 200):
    n = 4
    kw = dict(randomize=True, obs_noise=1.0, max_episode_steps=80, depth_range=(0.3, 0.5))
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kw)
    bat = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw)
    assert bat.metadata["autoreset_mode"] == mode == sync.metadata["autoreset_mode"]
    os_, _ = sync.reset(seed=42)
    ob, _ = bat.reset(seed=42)
    np.testing.assert_allclose(ob, os_, rtol=0, atol=1e-6)
    rng = np.random.default_rng(3)
    terms = bat.unwrapped.REWARD_TERMS
    n_done = 0
    n_term = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 4))
        a[0] = [0.0, 0.0, -1.0, -1.0]  # vehicle 0 heads for the surface: terminations
        rs = sync.step(a)
        rb = bat.step(a)
        np.testing.assert_allclose(rb[0], rs[0], rtol=0, atol=2e-5)
        np.testing.assert_allclose(rb[1], rs[1], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(rb[2], rs[2])
        np.testing.assert_array_equal(rb[3], rs[3])
        for k in terms:
            ms, mb = rs[4][f"_{k}"], rb[4][f"_{k}"]
            np.testing.assert_array_equal(mb, ms)
            np.testing.assert_allclose(rb[4][k][mb], rs[4][k][ms], rtol=0, atol=1e-6)
        if mode == AutoresetMode.SAME_STEP and rb[2].any() | rb[3].any():
            done = rb[2] | rb[3]
            for i in np.flatnonzero(done):
                np.testing.assert_allclose(rb[4]["final_obs"][i], rs[4]["final_obs"][i], rtol=0, atol=2e-5)
        n_done += int(np.sum(rb[2] | rb[3]))
        n_term += int(np.sum(rb[2]))
    assert n_done >= 4 and n_term >= 1  # the comparison went through resets, terminations and truncations


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_batched_equals_single_envs_depth(mode):
    _compare_batched_with_sync("Autolycus-Depth-v0", mode)


def test_batched_equals_single_envs_heading():
    _compare_batched_with_sync("Autolycus-Heading-v0", AutoresetMode.NEXT_STEP, steps=130)


def test_make_vec_defaults_to_batched_env():
    venv = gym.make_vec("Autolycus-Depth-v0", num_envs=3)
    assert isinstance(venv.unwrapped, DepthVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.unwrapped.max_episode_steps == 600
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 15) and obs.dtype == np.float32
    assert info["_depth"].all()
    obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert r.shape == (3,) and r.dtype == np.float64 and term.dtype == np.bool_
    for k in venv.unwrapped.REWARD_TERMS:
        assert info[k].shape == (3,) and info[f"_{k}"].all()
    h = gym.make_vec("Autolycus-Heading-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(h.unwrapped, HeadingVectorEnv) and h.observation_space.shape == (2, 17)


def test_vector_reset_mask_and_disabled_mode():
    venv = DepthVectorEnv(3, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=2)
    obs0, _ = venv.reset(seed=1)
    venv.step(np.zeros((3, 4)))
    _, _, _, trunc, _ = venv.step(np.zeros((3, 4)))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.zeros((3, 4)))
    obs, info = venv.reset(seed=[None, 5, None], options={"reset_mask": np.array([False, True, False])})
    assert info["_depth"].tolist() == [False, True, False]
    single = DepthEnv()
    o5, _ = single.reset(seed=5)
    np.testing.assert_allclose(obs[1], o5, atol=1e-6)


# ------------------------------------------------------------------ SB3 adapter
def test_sb3_adapter_api():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecCheckNan, VecEnv

    from autolycus_mj.envs.vector import SB3VecEnv, make_sb3_vec_env

    venv = SB3VecEnv(gym.make_vec("Autolycus-Depth-v0", num_envs=3, max_episode_steps=5))
    assert isinstance(venv, VecEnv) and venv.num_envs == 3
    assert venv.observation_space.shape == (15,) and venv.action_space.shape == (4,)
    venv = VecCheckNan(venv, raise_exception=True)
    venv.seed(10)
    obs = venv.reset()
    assert obs.shape == (3, 15)
    for k in range(5):
        obs, rew, dones, infos = venv.step(np.zeros((3, 4), dtype=np.float32))
        assert rew.shape == (3,) and dones.shape == (3,) and len(infos) == 3
    assert dones.all()
    for inf in infos:
        assert inf["TimeLimit.truncated"] is True
        assert inf["terminal_observation"].shape == (15,)
        assert "reward_depth" in inf and isinstance(inf["reward_depth"], float)
    # after the auto-reset the returned observation is the new episode's first
    assert not np.allclose(obs, np.stack([i["terminal_observation"] for i in infos]))
    assert venv.get_attr("render_mode") == [None, None, None]
    assert "eta" not in infos[0]  # array entries only on request
    va = SB3VecEnv(gym.make_vec("Autolycus-Depth-v0", num_envs=2), array_infos=True, info_keys=["eta", "depth"])
    va.reset()
    _, _, _, infos_a = va.step(np.zeros((2, 4), dtype=np.float32))
    assert set(infos_a[0]) == {"eta", "depth", "TimeLimit.truncated"} and infos_a[1]["eta"].shape == (6,)
    v2 = make_sb3_vec_env("Autolycus-Heading-v0", 2, seed=3)
    assert v2.reset().shape == (2, 17)
    with pytest.raises(ValueError, match="SAME_STEP"):
        other = gym.make_vec("Autolycus-Depth-v0", num_envs=2)
        other.reset(seed=0)
        SB3VecEnv(other)


def test_importing_envs_does_not_import_torch_or_sb3():
    r = _run_fresh(
        "import sys, autolycus_mj.envs, autolycus_mj.envs.vector, autolycus_mj.envs.controllers, "
        "autolycus_mj.envs.metrics, autolycus_mj.envs.cli\n"
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False False"


def test_ppo_runs_on_the_batched_env():  # about 3 s on 2 cores, so not marked slow
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    from autolycus_mj.envs.vector import SB3VecEnv

    torch.set_num_threads(1)
    venv = SB3VecEnv(gym.make_vec("Autolycus-Depth-v0", num_envs=2))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 4)


# ------------------------------------------------------------------ v1: thesis-measured actuation (issue #11)
V1_IDS = ("Autolycus-Depth-v1", "Autolycus-Heading-v1")
V1_FORWARD = [1.75, 1.75, 0.75, 0.60]  # N at full positive command: vehicle file forward_thrust
V1_REVERSE = [1.5, 1.5, 0.643, 0.514]  # N at full negative command: vehicle file reverse_thrust


@pytest.mark.parametrize("env_id", V1_IDS)
def test_v1_gymnasium_check_env(env_id):
    env = _make(env_id, randomize=True, obs_noise=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ACCEPTED_WARNINGS)]
    assert not unexpected, unexpected


@pytest.mark.parametrize("version", ["v0", "v1"])
def test_actuation_scales_each_thruster_by_its_forward_or_reverse_limit(version):
    fwd = [1.75] * 4 if version == "v0" else V1_FORWARD
    rev = [1.75] * 4 if version == "v0" else V1_REVERSE
    for task in ("Depth", "Heading"):
        env = _make(f"Autolycus-{task}-{version}").unwrapped
        env.reset(seed=3)
        _, _, _, _, info = env.step(np.array([1.0, -1.0, 0.5, -0.5]))
        np.testing.assert_allclose(info["thrust"], [fwd[0], -rev[1], 0.5 * fwd[2], -0.5 * rev[3]], atol=1e-12)
        _, _, _, _, info = env.step(np.array([-1.0, 1.0, -1.0, 1.0]))
        np.testing.assert_allclose(info["thrust"], [-rev[0], fwd[1], -rev[2], fwd[3]], atol=1e-12)
        venv = gym.make_vec(f"Autolycus-{task}-{version}", num_envs=2)
        venv.reset(seed=3)
        *_, vinfo = venv.step(np.array([[1.0, -1.0, 0.5, -0.5]] * 2))
        np.testing.assert_allclose(vinfo["thrust"][1], [fwd[0], -rev[1], 0.5 * fwd[2], -0.5 * rev[3]], atol=1e-12)
        venv.close()


def test_v0_registered_as_it_was_and_v1_measured():
    for task in ("Depth", "Heading"):
        assert "actuation" not in gym.spec(f"Autolycus-{task}-v0").kwargs  # v0: the constructor's symmetric default
        assert gym.spec(f"Autolycus-{task}-v1").kwargs == {"actuation": "measured"}
        assert _make(f"Autolycus-{task}-v0").unwrapped.task.actuation == "symmetric"
    with pytest.raises(ValueError, match="actuation"):
        _make("Autolycus-Depth-v1", actuation="measurd")
    # v0 and v1 with the symmetric override are the same task
    a = _make("Autolycus-Depth-v0").unwrapped
    b = _make("Autolycus-Depth-v1", actuation="symmetric").unwrapped
    a.reset(seed=5)
    b.reset(seed=5)
    for _ in range(5):
        oa = a.step(np.array([0.3, -0.7, 1.0, -1.0]))[0]
        ob = b.step(np.array([0.3, -0.7, 1.0, -1.0]))[0]
    np.testing.assert_array_equal(oa, ob)


def test_v1_full_vertical_thrust_descends_at_the_thesis_rate():
    """Full down thrust on both vertical thrusters (the thesis's full-thrust descent: 0.075 m/s measured, 0.073
    simulated) against v0's 1.75 N each (about 0.12 m/s)."""
    rates = {}
    for version in ("v0", "v1"):
        env = _make(f"Autolycus-Depth-{version}", depth_range=(3.0, 3.0)).unwrapped
        env.reset(seed=0)
        for _ in range(400):
            _, _, _, _, info = env.step(np.array([0.0, 0.0, 1.0, 1.0]))
        rates[version] = float(info["nu"][2])
    assert 0.06 < rates["v1"] < 0.085, rates
    assert rates["v0"] > 0.11, rates
    doc = DepthEnv.__doc__
    assert "* v1:" in doc and "* v0:" in doc and "0.75" in doc and "-1.5" in doc
    assert "* v1:" in HeadingEnv.__doc__


# ------------------------------------------------------------------ Autolycus-Waypoint-v1 (issue #11 part 3)
def test_waypoint_check_env_and_docstring():
    from autolycus_mj.envs.waypoint import WAYPOINT_OBS_NAMES, WaypointEnv

    env = _make("Autolycus-Waypoint-v1", randomize=True, obs_noise=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ACCEPTED_WARNINGS)]
    assert not unexpected, unexpected
    assert env.observation_space.shape == (len(WAYPOINT_OBS_NAMES),) == (20,)
    assert gym.spec("Autolycus-Waypoint-v1").max_episode_steps == 1800
    doc = WaypointEnv.__doc__
    for section in ("## Action Space", "## Observation Space", "## Rewards", "## Starting State", "## Episode End",
                    "## Version History", "`cross_track_error`"):
        assert section in doc
    with pytest.raises(ValueError, match="cruise speed"):
        _make("Autolycus-Waypoint-v1", zero_speed_prob=0.5)


def test_waypoint_batched_equals_single_envs():
    n = 4
    kw = dict(randomize=True, obs_noise=1.0, max_episode_steps=120, leg_length=(0.4, 0.8), accept_radius=0.6)
    sync = gym.make_vec("Autolycus-Waypoint-v1", num_envs=n, vectorization_mode="sync", **kw)
    bat = gym.make_vec("Autolycus-Waypoint-v1", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    os_, _ = sync.reset(seed=11)
    ob, _ = bat.reset(seed=11)
    np.testing.assert_allclose(ob, os_, rtol=0, atol=1e-6)
    rng = np.random.default_rng(4)
    reached = 0
    for _ in range(260):
        a = rng.uniform(-1, 1, (n, 4))
        a[:, :2] = 1.0  # full ahead: the vehicles pass through some of the short legs' waypoints
        rs, rb = sync.step(a), bat.step(a)
        np.testing.assert_allclose(rb[0], rs[0], rtol=0, atol=2e-5)
        np.testing.assert_allclose(rb[1], rs[1], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(rb[2], rs[2])
        np.testing.assert_array_equal(rb[3], rs[3])
        reached += int(np.sum(rb[4]["reward_waypoint"] > 0))
    assert reached >= 1  # the comparison went through waypoint switches
    sync.close()
    bat.close()


def test_los_baseline_completes_routes():
    from autolycus_mj.envs.controllers import LOSWaypoint, get_policy
    from autolycus_mj.envs.metrics import evaluate_policy

    pol = get_policy("los", "Autolycus-Waypoint-v1")
    assert isinstance(pol, LOSWaypoint)
    env = _make("Autolycus-Waypoint-v1", randomize=True)
    obs, info = env.reset(seed=3)
    total, terms_sum = 0.0, 0.0
    for _ in range(1800):
        a, _ = pol.predict(obs)
        obs, r, term, trunc, info = env.step(a)
        total += r
        terms_sum += sum(info[k] for k in env.unwrapped.REWARD_TERMS)
        if term or trunc:
            break
    assert term and info["route_complete"] and info["waypoint_index"] == 3
    assert not (info["surfaced"] or info["attitude_runaway"] or info["diverged"])
    assert total == pytest.approx(terms_sum)
    eps = evaluate_policy("Autolycus-Waypoint-v1", pol, episodes=3, env_kwargs={"randomize": True}, record=0)
    for e in eps:
        assert e["error_unit"] == "m" and e["rms_error"] < 1.5  # cross-track RMS
        assert e["length"] < 1800  # every route completed before the time limit
