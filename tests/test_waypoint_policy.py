"""The PPO policy of ``Autolycus-Waypoint-v1`` (issue #11 part 3): a residual on line-of-sight guidance + PID.

Its action is the ``los`` controller's plus the network's (training/residual.py). Checked here: the shipped files
load and act within the action space, refuse another task; a zero network output gives LOS+PID's action bit for
bit; the weights + JSON round trip gives identical actions; the training-side wrapper sends the vehicles the same
actions the predictor gives; specs that would run the network without its baseline are refused; the config key.
Whether the policy beats LOS+PID is bench/bench_waypoint.py's question, not a test's.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

import autolycus_mj.envs  # noqa: E402, F401
from autolycus_mj.training import storage  # noqa: E402
from autolycus_mj.training.config import ConfigError, resolve_config  # noqa: E402
from autolycus_mj.training.policies import SHIPPED, SHIPPED_DIR, PolicyLoadError, load_policy  # noqa: E402
from autolycus_mj.training.residual import ResidualPredictor, ResidualVecEnv, zero_action_head  # noqa: E402

WP = "Autolycus-Waypoint-v1"
SHIPPED_SPEC = SHIPPED_DIR / "waypoint_ppo.json"
N = 6


def _venv(n: int = N, **kw):
    from autolycus_mj.envs.vector import make_vec_env

    return make_vec_env(WP, n, {"randomize": True, **kw})


def _fresh_policy(seed: int = 0):
    """An untrained SB3 policy for the waypoint spaces (random, non-zero action layer)."""
    import gymnasium
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    env = gymnasium.make(WP)
    torch.manual_seed(seed)
    pol = ActorCriticPolicy(env.observation_space, env.action_space, lambda _: 3e-4, net_arch=[16, 16],
                            log_std_init=-1.0)
    env.close()
    with torch.no_grad():  # a residual that visibly moves the actions
        pol.action_net.weight.normal_(0.0, 0.5)
        pol.action_net.bias.uniform_(-0.3, 0.3)
    return pol


def _rollout_actions(pred, steps: int = 40, seed: int = 5, restart_at: int | None = None) -> list[np.ndarray]:
    """The actions ``pred`` gives along a rollout driven by the LOS+PID controller (the same states for every
    predictor), passing the state back; at ``restart_at`` the episodes are reset (episode_start)."""
    venv = _venv()
    los = load_policy("los", WP)
    obs, _ = venv.reset(seed=seed)
    start = np.ones(N, dtype=bool)
    state = drive_state = None
    out = []
    for k in range(steps):
        if k == restart_at:
            obs, _ = venv.reset(seed=seed + 100)
            start = np.ones(N, dtype=bool)
        a, state = pred.predict(obs, state=state, episode_start=start)
        out.append(np.array(a))
        drive, drive_state = los.predict(obs, state=drive_state, episode_start=start)
        start = np.zeros(N, dtype=bool)
        obs, *_ = venv.step(drive)
    venv.close()
    return out


# ------------------------------------------------------------------------------------------ shipped policy
needs_shipped = pytest.mark.skipif(WP not in SHIPPED, reason="no PPO policy shipped for Autolycus-Waypoint-v1")


@needs_shipped
def test_shipped_policy_loads_and_acts_within_the_action_space():
    pred = load_policy("ppo", WP)
    assert isinstance(pred, ResidualPredictor)
    assert pred.residual["base"] == "los" and pred.source == str(SHIPPED_SPEC)
    assert pred.observation_space.shape == (20,) and pred.action_space.shape == (4,)
    acts = np.stack(_rollout_actions(pred, steps=30))
    assert acts.shape == (30, N, 4) and acts.dtype == np.float32
    assert np.all(np.isfinite(acts)) and np.all(acts >= -1.0) and np.all(acts <= 1.0)
    venv = _venv(1)
    obs, _ = venv.reset(seed=9)
    single, _ = pred.predict(obs[0])
    assert single.shape == (4,)
    venv.close()
    spec = json.loads(SHIPPED_SPEC.read_text())
    assert spec["format_version"] == 2 and spec["residual"]["base"] == "los" and spec["env_id"] == WP
    # registered for `autolycus-mj evaluate --policy ppo`: the same predictor
    from autolycus_mj.envs.controllers import get_policy

    np.testing.assert_array_equal(np.stack(_rollout_actions(get_policy("ppo", WP), steps=10)), acts[:10])


@needs_shipped
def test_shipped_policy_refuses_another_task():
    for other in ("Autolycus-Depth-v1", "Autolycus-Heading-v0"):
        with pytest.raises(PolicyLoadError, match=f"trained for {WP}, not {other}"):
            load_policy(str(SHIPPED_SPEC), other)
    with pytest.raises(PolicyLoadError, match="no shipped PPO policy for Autolycus-Depth-v1"):
        load_policy("ppo", "Autolycus-Depth-v1")


@needs_shipped
def test_shipped_policy_with_zero_network_output_is_los_pid():
    pred = load_policy("ppo", WP)
    trained = _rollout_actions(pred, steps=25)
    zero_action_head(pred.policy)
    zeroed = _rollout_actions(pred, steps=25)
    los = _rollout_actions(load_policy("los", WP), steps=25)
    for a, b in zip(zeroed, los, strict=True):
        np.testing.assert_array_equal(a, b)
    assert max(np.abs(a - b).max() for a, b in zip(trained, los, strict=True)) > 1e-3  # the residual acts
    # on the horizontal thrusters only (scale [1, 1, 0, 0]): fore and aft are LOS+PID's exactly
    assert pred.scale == [1.0, 1.0, 0.0, 0.0]
    for a, b in zip(trained, los, strict=True):
        np.testing.assert_array_equal(a[:, 2:], b[:, 2:])


# ------------------------------------------------------------------------------------------ residual mechanics
def test_zero_residual_reproduces_los_pid_exactly_through_episode_starts():
    pol = _fresh_policy()
    zero_action_head(pol)
    pred = ResidualPredictor(pol, residual={"base": "los", "scale": 1.0}, env_id=WP)
    assert np.all(pred.residual_action(np.zeros((3, 20))) == 0.0)
    got = _rollout_actions(pred, steps=40, restart_at=20)  # the integrators must restart with the episodes
    want = _rollout_actions(load_policy("los", WP), steps=40, restart_at=20)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)


def test_storage_round_trip_gives_identical_actions(tmp_path: Path):
    pol = _fresh_policy(seed=3)
    stats = {"obs_mean": np.linspace(-1, 1, 20).tolist(), "obs_var": np.linspace(0.5, 2, 20).tolist(),
             "count": 1000.0, "clip_obs": 10.0, "epsilon": 1e-8}
    residual = {"base": "los", "scale": 0.5}
    spec = storage.save_policy(pol, tmp_path / "wp", env_id=WP, obs_normalization=stats, residual=residual)
    assert spec["format_version"] == 2 and spec["residual"] == residual
    loaded = load_policy(str(tmp_path / "wp.json"), WP)
    assert isinstance(loaded, ResidualPredictor) and loaded.scale == 0.5
    mem = ResidualPredictor(pol, residual=residual, env_id=WP, obs_mean=np.array(stats["obs_mean"]),
                            obs_var=np.array(stats["obs_var"]), clip_obs=10.0, epsilon=1e-8)
    a_loaded = _rollout_actions(loaded, steps=30)
    a_mem = _rollout_actions(mem, steps=30)
    los = _rollout_actions(load_policy("los", WP), steps=30)
    for a, b in zip(a_loaded, a_mem, strict=True):
        np.testing.assert_array_equal(a, b)
    assert max(np.abs(a - b).max() for a, b in zip(a_loaded, los, strict=True)) > 1e-3
    # the action is base + 0.5 x the network's, clipped
    venv = _venv()
    obs, _ = venv.reset(seed=2)
    venv.close()
    base, _ = load_policy("los", WP).predict(obs, episode_start=np.ones(N, bool))
    res = loaded.residual_action(obs)
    np.testing.assert_allclose(loaded.predict(obs, episode_start=np.ones(N, bool))[0],
                               np.clip(base + 0.5 * np.clip(res, -1, 1), -1, 1), rtol=0, atol=1e-6)


def test_specs_that_would_drop_the_baseline_are_refused(tmp_path: Path):
    pol = _fresh_policy()
    storage.save_policy(pol, tmp_path / "wp", env_id=WP, residual={"base": "los", "scale": 1.0})
    spec = json.loads((tmp_path / "wp.json").read_text())

    def variant(name: str, edit) -> Path:
        d = json.loads(json.dumps(spec))
        edit(d)
        (tmp_path / f"{name}.json").write_text(json.dumps(d))
        shutil.copy(tmp_path / "wp.safetensors", tmp_path / f"{name}.safetensors")
        d["weights"]["file"] = f"{name}.safetensors"
        (tmp_path / f"{name}.json").write_text(json.dumps(d))
        return tmp_path / f"{name}.json"

    cases = [
        (lambda d: d.pop("residual"), "a 'residual' key needs format_version 2"),  # network alone: refused
        (lambda d: d.update(format_version=1), "a 'residual' key needs format_version 2"),
        (lambda d: d["residual"].update(base="ppo"), r"residual.base' = 'ppo': must be one of los, pid"),
        (lambda d: d["residual"].update(scale=0.0), r"residual.scale' = 0.0"),
        (lambda d: d["residual"].update(gain=2), r"unknown key 'residual.gain'"),
        (lambda d: d.update(format_version=3), "format_version 3 is not supported"),
    ]
    for k, (edit, msg) in enumerate(cases):
        with pytest.raises(PolicyLoadError, match=msg):
            load_policy(str(variant(f"v{k}", edit)), WP)


def test_training_wrapper_sends_the_predictors_actions():
    """ResidualVecEnv (training) and ResidualPredictor (evaluation) give the vehicles the same actions."""
    from autolycus_mj.envs.vector import make_sb3_vec_env

    pol = _fresh_policy(seed=4)
    pred = ResidualPredictor(pol, residual={"base": "los", "scale": 1.0}, env_id=WP)
    inner = make_sb3_vec_env(WP, 4, {"randomize": True, "max_episode_steps": 25}, seed=11, lean=True)
    sent: list[np.ndarray] = []
    step_async = inner.step_async
    inner.step_async = lambda a: (sent.append(np.array(a)), step_async(a))[1]
    venv = ResidualVecEnv(inner, load_policy("los", WP), 1.0)
    obs = venv.reset()
    state, start = None, np.ones(4, dtype=bool)
    for _ in range(60):  # through two automatic resets (25-step episodes): the base's integrators restart
        res = pred.residual_action(obs)
        want, state = pred.predict(obs, state=state, episode_start=start)
        venv.step_async(res)
        obs, _, dones, _ = venv.step_wait()
        np.testing.assert_array_equal(sent[-1], want)
        start = dones
    assert start.dtype == bool and len(sent) == 60
    venv.close()


def test_config_residual_key():
    cfg = resolve_config(WP)
    # the packaged table trains a residual on LOS+PID, on the horizontal thrusters
    assert cfg.residual == {"base": "los", "scale": [1.0, 1.0, 0.0, 0.0]}
    assert cfg.env_kwargs["randomize"] is True
    assert cfg.with_overrides(residual=False).residual is None
    with pytest.raises(ConfigError, match=r"residual.scale' = 3"):
        cfg.with_overrides(residual={"base": "los", "scale": 3})
    with pytest.raises(ConfigError, match=r"residual.base' = 'thesis'"):
        cfg.with_overrides(residual={"base": "thesis"})
    assert resolve_config("Autolycus-Depth-v0").residual is None
