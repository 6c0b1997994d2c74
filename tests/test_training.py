"""PPO training (issue #4): config validation, a smoke training run with a learning signal, reloading,
interrupt checkpoints, the shipped policies and the comparison outputs.

The smoke run trains on the depth task with a short horizon (fixed seed) for a few thousand steps; timing goals
live in bench/bench_training.py, not here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

import gymnasium  # noqa: E402

import autolycus_mj.envs  # noqa: E402, F401
from autolycus_mj.training import config as tconfig  # noqa: E402
from autolycus_mj.training.config import ConfigError, TrainConfig, check_env_id, resolve_config  # noqa: E402

DEPTH, HEADING = "Autolycus-Depth-v0", "Autolycus-Heading-v0"

# Smoke run: 16 vehicles, 10 s episodes, randomised vehicles, a few thousand steps. The reward is cut down to the
# speed-tracking term (commanded speed U(0, 0.25) m/s, zero with probability 0.25): depth changes too slowly
# for a 10 s episode to show learning reliably, while holding a commanded speed is learnt in a few thousand
# steps (measured: held-out return about -8 against -16 for random and zero thrust, seeds 7 and 8).
SMOKE_ENV = {
    "randomize": True,
    "max_episode_steps": 100,
    "max_depth_change": 1.5,
    "alive_reward": 0.0,
    "speed_weight": 2.0,
    "effort_weight": 0.0,
    "attitude_weight": 0.0,
    "depth_weight": 0.0,
    "precision_weight": 0.0,
}
SMOKE = {
    "n_envs": 16,
    "n_steps": 100,
    "batch_size": 400,
    "n_epochs": 10,
    "gamma": 0.95,
    "learning_rate": 3e-3,
    "lr_schedule": "constant",
    "total_timesteps": 9_600,
    "eval_freq": 0,
    "checkpoint_freq": 3_200,
    "eval_episodes": 16,
    "seed": 7,
    "policy_kwargs": {"net_arch": [32, 32], "log_std_init": -1.0},
    "env_kwargs": SMOKE_ENV,
}
VAL_SEEDS = [tconfig.EVAL_SEED_BASE + k for k in range(16)]


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------- config


def test_packaged_hyperparams_resolve_for_both_tasks() -> None:
    for env_id in (DEPTH, HEADING):
        cfg = resolve_config(env_id)
        assert cfg.env_id == env_id
        assert cfg.env_kwargs.get("randomize") is True
        assert cfg.batch_size <= cfg.n_envs * cfg.n_steps
        assert cfg.sources[1] == f"hyperparams.toml [{env_id}]"
        assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_unknown_key_names_key_value_and_suggestion(tmp_path: Path) -> None:
    f = write_toml(tmp_path / "c.toml", '["Autolycus-Depth-v0"]\nn_step = 32\n')
    with pytest.raises(ConfigError, match=r"unknown key 'n_step' \(value 32\); did you mean 'n_steps'\?"):
        resolve_config(DEPTH, f)
    f = write_toml(tmp_path / "d.toml", '["Autolycus-Depth-v0"]\npolicy_kwargs = { net_arc = [8] }\n')
    with pytest.raises(ConfigError, match=r"'policy_kwargs.net_arc'.*did you mean 'net_arch'"):
        resolve_config(DEPTH, f)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("gamma = 1.5", r"key 'gamma' = 1.5: must be a number in \(0, 1\]"),
        ("n_envs = 0", r"key 'n_envs' = 0: must be an integer >= 1"),
        ("n_steps = 2.5", r"key 'n_steps' = 2.5"),
        ("batch_size = 100000", r"key 'batch_size' = 100000: must be at most n_envs \* n_steps"),
        ('lr_schedule = "linaer"', r"key 'lr_schedule' = 'linaer'.*did you mean 'linear'"),
        ("learning_rate = -1e-3", r"key 'learning_rate' = -0.001"),
        ("seed = 5000000", r"key 'seed' = 5000000: .*reserved"),
        ("normalize = { norm_obs = 1 }", r"'normalize.norm_obs' = 1: must be true or false"),
        ('policy_kwargs = { activation_fn = "tahn" }', r"'policy_kwargs.activation_fn' = 'tahn'.*did you mean 'tanh'"),
        ("policy_kwargs = { net_arch = [64, -1] }", r"'policy_kwargs.net_arch' = \[64, -1\]"),
        ("env_kwargs = 3", r"key 'env_kwargs' = 3"),
    ],
)
def test_bad_values_raise_clear_errors(tmp_path: Path, text: str, pattern: str) -> None:
    f = write_toml(tmp_path / "c.toml", f'["Autolycus-Depth-v0"]\n{text}\n')
    with pytest.raises(ConfigError, match=pattern) as exc:
        resolve_config(DEPTH, f)
    assert str(f) in str(exc.value)  # the message says where the value came from


def test_overrides_are_validated_too() -> None:
    with pytest.raises(ConfigError, match=r"key 'total_timesteps' = 0"):
        resolve_config(DEPTH, overrides={"total_timesteps": 0})
    cfg = resolve_config(DEPTH, overrides={"total_timesteps": 1234, "seed": None})
    assert cfg.total_timesteps == 1234 and "overrides" in cfg.sources[-1]


def test_unknown_env_id_suggests_closest() -> None:
    with pytest.raises(ValueError, match=r"unknown env id 'Autolycus-Dpth-v0'; did you mean 'Autolycus-Depth-v0'"):
        check_env_id("Autolycus-Dpth-v0")  # the envs layer's check (training.config re-exports it)
    with pytest.raises(ConfigError, match=r"did you mean 'Autolycus-Heading-v0'"):
        resolve_config("Autolycus-Headng-v0")


def test_config_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="config file not found"):
        resolve_config(DEPTH, tmp_path / "missing.toml")
    f = write_toml(tmp_path / "c.toml", '["Autolycus-Heading-v0"]\nn_steps = 32\n')
    with pytest.raises(ConfigError, match=r"no table for env id 'Autolycus-Depth-v0'"):
        resolve_config(DEPTH, f)
    f = write_toml(tmp_path / "e.toml", "n_steps = 32\n")
    with pytest.raises(ConfigError, match=r"top-level key 'n_steps' = 32 is not an env-id table"):
        resolve_config(DEPTH, f)
    f = write_toml(tmp_path / "f.toml", "[oops\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        resolve_config(DEPTH, f)


def test_user_config_merges_over_packaged(tmp_path: Path) -> None:
    f = write_toml(tmp_path / "c.toml", '["Autolycus-Depth-v0"]\nn_epochs = 3\nenv_kwargs = { obs_noise = 0.5 }\n')
    base, cfg = resolve_config(DEPTH), resolve_config(DEPTH, f)
    assert cfg.n_epochs == 3 and cfg.n_steps == base.n_steps
    assert cfg.env_kwargs == {**base.env_kwargs, "obs_noise": 0.5}


def test_seed_ranges_are_disjoint() -> None:
    from autolycus_mj.envs.metrics import DEFAULT_EVAL_SEED

    assert tconfig.TEST_SEED_BASE == DEFAULT_EVAL_SEED  # compare and `autolycus-mj evaluate` use the same seeds
    assert tconfig.MAX_TRAIN_SEED <= tconfig.TEST_SEED_BASE < tconfig.EVAL_SEED_BASE
    cfg = resolve_config(DEPTH)
    with pytest.raises(ConfigError, match="seed"):
        cfg.with_overrides(seed=tconfig.MAX_TRAIN_SEED - cfg.n_envs + 1)  # its last vehicle would be a test seed


# ------------------------------------------------------------------------------------------ smoke run


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory):
    from autolycus_mj.training.train import train

    cfg = resolve_config(DEPTH, overrides=SMOKE)
    out = tmp_path_factory.mktemp("runs") / "smoke"
    return train(cfg, out, progress=False, verbose=0)


def _returns(predictor, seeds=VAL_SEEDS) -> np.ndarray:
    from autolycus_mj.training.evaluation import BatchedEvaluator

    ev = BatchedEvaluator(DEPTH, seeds, SMOKE_ENV)
    try:
        return ev.rollout(predictor).returns
    finally:
        ev.close()


def test_smoke_training_learns(smoke_run) -> None:
    """Held-out return after a few thousand steps beats a random policy and the untrained network."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    from autolycus_mj.envs.controllers import RandomPolicy
    from autolycus_mj.training.policies import PPOPredictor

    trained = _returns(PPOPredictor.from_model(smoke_run.model, smoke_run.vecnormalize, env_id=DEPTH))
    random = _returns(RandomPolicy(seed=0))
    torch.manual_seed(0)
    model = smoke_run.model
    fresh = ActorCriticPolicy(model.observation_space, model.action_space, lambda _: 0.0, net_arch=[32, 32])
    stats = PPOPredictor.from_model(model, smoke_run.vecnormalize, env_id=DEPTH).stats()
    untrained = _returns(PPOPredictor(fresh, env_id=DEPTH, **stats))
    assert trained.mean() > random.mean() + 0.2 * abs(random.mean())
    assert trained.mean() > untrained.mean() + 0.2 * abs(untrained.mean())


def test_run_directory_contents(smoke_run) -> None:
    run = smoke_run.run_dir
    names = ("status.json", "config.json", "policy.json", "policy.safetensors", "metadata.json",
             "checkpoints/last.json", "checkpoints/last.safetensors")
    for name in names:
        assert (run / name).is_file(), name
    assert not [p for p in run.rglob("*") if p.suffix in (".zip", ".pkl")]  # nothing pickled
    status = json.loads((run / "status.json").read_text())
    assert status["status"] == "completed" and set(status["files"]) == set(names) - {"status.json"}
    spec = json.loads((run / "policy.json").read_text())
    assert spec["policy"]["net_arch"] == [32, 32] and spec["env_id"] == DEPTH
    assert spec["obs_normalization"]["count"] > SMOKE["total_timesteps"]  # VecNormalize's running count
    assert spec["reward_normalization"]["gamma"] == SMOKE["gamma"]
    assert spec["provenance"]["seed"] == 7 and spec["provenance"]["config"]["env_kwargs"] == SMOKE_ENV
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["env_id"] == DEPTH and meta["seed"] == 7 and meta["status"] == "completed"
    assert meta["timesteps"] >= SMOKE["total_timesteps"]
    assert meta["wall_time_s"] > 0
    assert meta["observation_space"]["shape"] == [15] and meta["action_space"]["shape"] == [4]
    assert {"stable-baselines3", "torch", "gymnasium", "mujoco"} <= set(meta["versions"])
    cfg = TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
    assert cfg.seed == 7 and cfg.env_kwargs == SMOKE_ENV


def test_saved_model_reloads_and_acts_deterministically(smoke_run) -> None:
    from autolycus_mj.training.policies import PPOPredictor, load_policy

    env = gymnasium.make(DEPTH, randomize=True)
    obs = np.stack([env.reset(seed=tconfig.EVAL_SEED_BASE + k)[0] for k in range(8)])
    loaded = load_policy(str(smoke_run.run_dir), DEPTH)
    a1, _ = loaded.predict(obs)
    a2, _ = loaded.predict(obs)
    mem, _ = PPOPredictor.from_model(smoke_run.model, smoke_run.vecnormalize, env_id=DEPTH).predict(obs)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_allclose(a1, mem, rtol=0, atol=1e-6)
    single, _ = loaded.predict(obs[0])
    assert single.shape == (4,)
    np.testing.assert_allclose(single, a1[0], atol=1e-6)
    # the same through policy.json, and through the env id stored in the run (no env_id given)
    np.testing.assert_array_equal(load_policy(str(smoke_run.run_dir / "policy.json")).predict(obs)[0], a1)
    # normalisation matters: the raw-obs policy would act differently
    raw, _ = smoke_run.model.predict(obs, deterministic=True)
    assert not np.allclose(raw, a1)


def test_model_for_the_other_task_is_refused(smoke_run, tmp_path: Path) -> None:
    import shutil

    from autolycus_mj.training.policies import PolicyLoadError, export_policy, load_policy

    with pytest.raises(PolicyLoadError, match=r"trained for Autolycus-Depth-v0, not Autolycus-Heading-v0"):
        load_policy(str(smoke_run.run_dir), HEADING)
    # a run file edited after the run: the manifest in status.json catches it
    fake = tmp_path / "fake"
    shutil.copytree(smoke_run.run_dir, fake)
    meta = json.loads((fake / "metadata.json").read_text())
    meta["env_id"] = HEADING
    (fake / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyLoadError, match=r"metadata.json differs from the manifest in status.json"):
        load_policy(str(fake))
    # an exported spec claiming the other task: the space check catches it
    export_policy(smoke_run.run_dir, tmp_path / "exp")
    spec = json.loads((tmp_path / "exp.json").read_text())
    spec["env_id"] = HEADING
    (tmp_path / "exp.json").write_text(json.dumps(spec))
    with pytest.raises(PolicyLoadError, match=r"does not fit Autolycus-Heading-v0: observation shape \(15,\)"):
        load_policy(str(tmp_path / "exp.json"))


def test_missing_model_files_raise(tmp_path: Path, smoke_run) -> None:
    import shutil

    from autolycus_mj.training.policies import PolicyLoadError, load_policy

    with pytest.raises(FileNotFoundError, match="no model at"):
        load_policy(str(tmp_path / "nope.zip"), DEPTH)
    run = tmp_path / "run"
    shutil.copytree(smoke_run.run_dir, run)
    (run / "policy.safetensors").unlink()
    with pytest.raises(PolicyLoadError, match=r"policy.safetensors is missing \(listed in status.json\)"):
        load_policy(str(run), DEPTH)
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyLoadError, match=r"refusing to open .*bad.zip.*policy convert"):
        load_policy(str(bad), DEPTH)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(PolicyLoadError, match=r"bad.json is not valid JSON"):
        load_policy(str(tmp_path / "bad.json"), DEPTH)
    with pytest.raises(PolicyLoadError, match=r"unknown policy 'pdi'; did you mean 'pid'"):
        load_policy("pdi", DEPTH)


def test_interrupt_saves_a_loadable_checkpoint(tmp_path: Path) -> None:
    from stable_baselines3.common.callbacks import BaseCallback

    from autolycus_mj.training.policies import load_policy
    from autolycus_mj.training.train import train

    class InterruptAfter(BaseCallback):
        def __init__(self, steps: int) -> None:
            super().__init__()
            self.steps = steps

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.steps:
                raise KeyboardInterrupt
            return True

    cfg = resolve_config(DEPTH, overrides={**SMOKE, "n_envs": 8, "n_steps": 50, "batch_size": 200,
                                           "total_timesteps": 100_000, "checkpoint_freq": 0})
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, out, progress=False, verbose=0, callbacks=[InterruptAfter(1_000)])
    ck = out / "checkpoints" / "last.json"
    assert ck.is_file() and (out / "checkpoints" / "last.safetensors").is_file()
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["status"] == "interrupted" and 1_000 <= meta["timesteps"] < 2_000
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "interrupted" and "checkpoints/last.safetensors" in status["files"]
    assert not (out / "policy.json").exists() and not (out / ".lock").read_text()  # lock released
    pol = load_policy(str(ck), DEPTH)  # the checkpoint of a finished (interrupted) run loads ...
    obs = gymnasium.make(DEPTH).reset(seed=1)[0]
    a, _ = pol.predict(obs)
    assert a.shape == (4,) and np.all(np.abs(a) <= 1)
    from autolycus_mj.training.policies import PolicyLoadError

    with pytest.raises(PolicyLoadError, match=r"is not completed \(status 'interrupted'.*checkpoints/last.json"):
        load_policy(str(out), DEPTH)  # ... but the run itself is not a completed one


def test_periodic_checkpoint_written_during_training(smoke_run) -> None:
    from autolycus_mj.training.policies import load_policy

    # checkpoint_freq = 3200 in the smoke run: last.json is rewritten during training (and equals the final
    # model here, since the run ends on a checkpoint boundary)
    pol = load_policy(str(smoke_run.run_dir / "checkpoints" / "last.json"), DEPTH)
    obs = gymnasium.make(DEPTH).reset(seed=3)[0]
    assert np.all(np.isfinite(pol.predict(obs)[0]))


# --------------------------------------------------------------------------------------- shipped policies


@pytest.mark.parametrize("env_id", [DEPTH, HEADING])
def test_shipped_policies_load_and_act_in_bounds(env_id: str) -> None:
    from autolycus_mj.envs.controllers import get_policy
    from autolycus_mj.training.policies import SHIPPED, SHIPPED_DIR, load_policy

    pol = load_policy("ppo", env_id)
    venv = gymnasium.make_vec(env_id, num_envs=16, randomize=True)
    obs, _ = venv.reset(seed=tconfig.TEST_SEED_BASE)
    for _ in range(20):
        a, _ = pol.predict(obs)
        assert a.shape == (16, 4) and a.dtype == np.float32
        assert np.all(a >= -1) and np.all(a <= 1)
        obs, *_ = venv.step(a)
    assert pol.obs_mean is not None  # normalisation statistics shipped and applied
    assert (SHIPPED_DIR / f"{SHIPPED[env_id]}_ppo.safetensors").stat().st_size < 400_000
    assert not list(SHIPPED_DIR.glob("*.zip")) and not list(SHIPPED_DIR.glob("*.pkl"))
    # registered in the envs registry for `autolycus-mj evaluate --policy ppo`
    np.testing.assert_array_equal(get_policy("ppo", env_id).predict(obs)[0], pol.predict(obs)[0])


def test_shipped_policy_refuses_other_task() -> None:
    from autolycus_mj.training.policies import SHIPPED_DIR, PolicyLoadError, load_policy

    with pytest.raises(PolicyLoadError, match="trained for Autolycus-Depth-v0, not Autolycus-Heading-v0"):
        load_policy(str(SHIPPED_DIR / "depth_ppo.json"), HEADING)


def test_classical_names_delegate_to_envs_controllers() -> None:
    from autolycus_mj.envs.controllers import PIDDepth, PIDHeading, ThesisDepthControl
    from autolycus_mj.training.policies import load_policy

    assert isinstance(load_policy("pid", DEPTH), PIDDepth)
    assert isinstance(load_policy("pid", HEADING), PIDHeading)
    assert isinstance(load_policy("thesis", DEPTH), ThesisDepthControl)
    a, _ = load_policy("random", DEPTH).predict(np.zeros((3, 15), np.float32))
    assert a.shape == (3, 4)


# ------------------------------------------------------------------------------------------ evaluation


def test_batched_evaluator_matches_envs_metrics() -> None:
    from autolycus_mj.envs.controllers import get_policy
    from autolycus_mj.envs.metrics import evaluate_policy
    from autolycus_mj.training.evaluation import BatchedEvaluator

    seeds = [tconfig.TEST_SEED_BASE + k for k in range(3)]
    kw = {"randomize": True, "max_episode_steps": 150}
    ev = BatchedEvaluator(HEADING, seeds, kw)
    ours = ev.run(get_policy("pid", HEADING))
    again = ev.run(get_policy("pid", HEADING))  # the env is reused: same episodes again
    ref = evaluate_policy(HEADING, get_policy("pid", HEADING), seeds=seeds, env_kwargs=kw, record=0)
    for a, b, c in zip(ours, again, ref, strict=True):
        for k in ("rms_error", "effort", "overshoot", "rms_pitch", "return", "length"):
            assert a[k] == pytest.approx(c[k], rel=1e-12) and b[k] == a[k], k


def test_compare_table_json_and_plot(tmp_path: Path) -> None:
    from autolycus_mj.cli import main

    js, png = tmp_path / "cmp.json", tmp_path / "cmp.png"
    rc = main(["compare", "--env", DEPTH, "--policies", "ppo", "pid", "thesis", "--episodes", "3",
               "--json", str(js), "--plot", str(png)])
    assert rc == 0
    data = json.loads(js.read_text())
    assert list(data["policies"]) == ["ppo", "pid", "thesis"]
    for name, r in data["policies"].items():
        assert len(r["per_episode"]) == 3, name
        assert [e["seed"] for e in r["per_episode"]] == [tconfig.TEST_SEED_BASE + k for k in range(3)]
        assert r["summary"]["rms_error"]["mean"] > 0
        assert len(r["example"]["t"]) == len(r["example"]["error"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_format_table_lists_metrics() -> None:
    from autolycus_mj.training.evaluation import compare, comparison_table

    res = compare(DEPTH, ["pid"], 2, env_kwargs={"randomize": True, "max_episode_steps": 50})
    table = comparison_table(res)
    assert table.splitlines()[0].startswith(f"{DEPTH}: 2 held-out episodes")
    for header in ("RMS err (m)", "settling (s)", "overshoot (m)", "RMS pitch (deg)", "effort (N s)"):
        assert header in table
    assert table.splitlines()[-1].startswith("pid")
    assert math.isfinite(res["policies"]["pid"]["summary"]["effort"]["mean"])


# ------------------------------------------------------------------------------------------------- CLI


def test_cli_train_reports_config_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from autolycus_mj.cli import main

    assert main(["train", "--env", "Autolycus-Dpth-v0", "--out", str(tmp_path / "r")]) == 1
    assert "did you mean 'Autolycus-Depth-v0'" in capsys.readouterr().err
    f = write_toml(tmp_path / "c.toml", '["Autolycus-Depth-v0"]\nclip_rnage = 0.1\n')
    assert main(["train", "--env", DEPTH, "--config", str(f), "--out", str(tmp_path / "r")]) == 1
    assert "did you mean 'clip_range'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_cli_train_smoke(tmp_path: Path) -> None:
    from autolycus_mj.cli import main

    f = tmp_path / "smoke.toml"
    env = ", ".join(f"{k} = {json.dumps(v)}" for k, v in SMOKE_ENV.items())
    f.write_text(f'["Autolycus-Depth-v0"]\nn_envs = 8\nn_steps = 50\nbatch_size = 200\nn_epochs = 1\n'
                 f"eval_freq = 0\nenv_kwargs = {{ {env} }}\n")
    out = tmp_path / "run"
    assert main(["train", "--env", DEPTH, "--config", str(f), "--timesteps", "400", "--seed", "3",
                 "--out", str(out), "--no-progress", "--export", str(tmp_path / "exported")]) == 0
    assert json.loads((out / "metadata.json").read_text())["seed"] == 3
    side = json.loads((tmp_path / "exported.json").read_text())
    assert side["env_id"] == DEPTH and len(side["obs_normalization"]["obs_mean"]) == 15


# ------------------------------------------------------------------------------ run folders (issue #10, 5)

TINY = {**SMOKE, "n_envs": 2, "n_steps": 16, "batch_size": 32, "n_epochs": 1, "total_timesteps": 32,
        "checkpoint_freq": 0, "eval_freq": 0}
HUGE = str(10**9)  # timesteps for CLI calls that must fail before any training (else the test would hang)


def _tiny(**kw) -> TrainConfig:
    return resolve_config(DEPTH, overrides={**TINY, **kw})


def test_train_refuses_a_finished_run_unless_overwrite(smoke_run, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    from autolycus_mj.cli import main
    from autolycus_mj.training.policies import load_policy
    from autolycus_mj.training.storage import RunFolderError
    from autolycus_mj.training.train import train

    run = tmp_path / "run"
    shutil.copytree(smoke_run.run_dir, run)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with pytest.raises(RunFolderError, match=r"holds a completed run .*pass --overwrite"):
        train(_tiny(total_timesteps=10**9), run, progress=False, verbose=0)
    assert main(["train", "--env", DEPTH, "--out", str(run), "--timesteps", HUGE, "--no-progress"]) == 1
    assert "holds a completed run" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before  # untouched
    res = train(_tiny(seed=11), run, progress=False, verbose=0, overwrite=True)
    assert res.metadata["seed"] == 11 and json.loads((run / "status.json").read_text())["status"] == "completed"
    assert json.loads((run / "config.json").read_text())["seed"] == 11
    assert not (run / "checkpoints" / "last.json").exists()  # the old run's checkpoint went with it
    assert load_policy(str(run), DEPTH).predict(np.zeros(15, np.float32))[0].shape == (4,)


_KILLED_RUN = """
import json, os, signal, sys
from stable_baselines3.common.callbacks import BaseCallback
from autolycus_mj.training.config import resolve_config
from autolycus_mj.training.train import train

class Kill(BaseCallback):
    def _on_step(self):
        if self.num_timesteps >= 64:
            os.kill(os.getpid(), signal.SIGKILL)
        return True

cfg = resolve_config("Autolycus-Depth-v0", overrides=json.loads(sys.argv[2]))
train(cfg, sys.argv[1], progress=False, verbose=0, callbacks=[Kill()], overwrite=True)
"""


def test_killed_run_is_refused_then_cleaned_by_the_next_run(smoke_run, tmp_path: Path) -> None:
    """A run killed (SIGKILL) midway in a folder that held a finished run: load_policy refuses the folder (and its
    checkpoint); the next run into it removes the killed run's files, temporary files included, and completes."""
    import shutil
    import subprocess
    import sys

    from autolycus_mj.training.policies import PolicyLoadError, load_policy
    from autolycus_mj.training.train import train

    run = tmp_path / "run"
    shutil.copytree(smoke_run.run_dir, run)
    over = json.dumps({**TINY, "total_timesteps": 10_000, "checkpoint_freq": 32, "seed": 5})
    proc = subprocess.run([sys.executable, "-c", _KILLED_RUN, str(run), over], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == -9, proc.stderr[-2000:]
    assert json.loads((run / "status.json").read_text())["status"] == "running"
    assert json.loads((run / "config.json").read_text())["seed"] == 5  # the new config ...
    assert not (run / "policy.json").exists()  # ... never beside the old policy: that went at the start
    (run / ".policy.x1y2z3.tmp.safetensors").write_bytes(b"half a file")  # as left by a write cut short
    (run / "checkpoints" / ".last.a1b2c3.tmp.json").write_text("{")
    for target in (run, run / "checkpoints" / "last.json"):
        with pytest.raises(PolicyLoadError, match=r"not completed \(status 'running': no process holds its lock: "
                                                  r"the training was killed\)"):
            load_policy(str(target), DEPTH)
    res = train(_tiny(seed=6), run, progress=False, verbose=0)  # no --overwrite needed for a killed run
    assert res.metadata["status"] == "completed"
    assert not [p for p in run.rglob(".*") if p.name != ".lock"]  # temporary files cleaned
    assert json.loads((run / "config.json").read_text())["seed"] == 6
    assert not (run / "checkpoints" / "last.json").exists()  # the killed run's checkpoint is gone too
    load_policy(str(run), DEPTH)


_HOLD_LOCK = """
import sys, time
from autolycus_mj.training.storage import RunWriter
with RunWriter(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(120)
"""


def test_second_writer_fails_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import subprocess
    import sys

    from autolycus_mj.cli import main
    from autolycus_mj.training.policies import PolicyLoadError, load_policy
    from autolycus_mj.training.storage import RunBusyError
    from autolycus_mj.training.train import train

    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["train", "--env", DEPTH, "--out", str(run), "--timesteps", HUGE, "--no-progress"]) == 1
        assert f"is being written by another process (status 'running', lock held: pid {holder.pid}" in (
            capsys.readouterr().err)
        with pytest.raises(RunBusyError, match="being written by another process"):
            train(_tiny(), run, progress=False, verbose=0, overwrite=True)
        with pytest.raises(PolicyLoadError, match=r"status 'running': it is being written now"):
            load_policy(str(run), DEPTH)
        assert sorted(p.name for p in run.iterdir()) == [".lock", "status.json"]  # nothing of ours mixed in
    finally:
        holder.kill()
        holder.wait()


def test_output_paths_are_checked_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os
    import subprocess

    from autolycus_mj.cli import main

    def train_cli(out: Path, *extra: str) -> str:
        assert main(["train", "--env", DEPTH, "--out", str(out), "--timesteps", HUGE, "--no-progress", *extra]) == 1
        return capsys.readouterr().err

    f = tmp_path / "afile"
    f.write_text("x")
    assert "is an existing file, not a folder" in train_cli(f)
    assert f"{f} is a file, not a folder" in train_cli(f / "run")
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert "holds files that are not a run's (notes.txt)" in train_cli(foreign)
    assert train_cli(foreign, "--overwrite")  # --overwrite never deletes files that are not a run's
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]
    (tmp_path / "exp.json").write_text("{}")
    assert "exp.json exists; pass --overwrite" in train_cli(tmp_path / "r2", "--export", str(tmp_path / "exp"))
    assert not (tmp_path / "r2").exists()
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:  # root ignores permission bits: make the folder immutable instead, if possible
        if subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode != 0:
            pytest.skip("cannot make a read-only folder as root here (chattr +i failed)")
    else:
        ro.chmod(0o555)
    try:
        assert f"{ro} is not writable" in train_cli(ro / "run")
    finally:
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(ro)], check=True)
        else:
            ro.chmod(0o755)


def test_timesteps_round_up_to_whole_rollouts(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue #14: the progress bar's total (SB3 reads the total_timesteps passed to learn) equals the steps run."""
    from stable_baselines3.common.callbacks import BaseCallback

    from autolycus_mj.training.train import train

    class Record(BaseCallback):
        def _on_training_start(self) -> None:
            self.total = self.locals["total_timesteps"]

        def _on_step(self) -> bool:
            return True

    rec = Record()
    res = train(_tiny(total_timesteps=40), tmp_path / "run", progress=False, verbose=1, callbacks=[rec])
    assert rec.total == res.model.num_timesteps == 64  # 2 whole rollouts of 2 vehicles x 16 steps
    assert res.metadata["total_timesteps"] == 64 and res.metadata["requested_timesteps"] == 40
    assert "total_timesteps 40 rounded up to 64 = 2 whole rollouts of 2 vehicles x 16 steps" in capsys.readouterr().out


def test_compare_checks_its_outputs_before_evaluating(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from autolycus_mj.cli import main
    from autolycus_mj.training.policies import SHIPPED_DIR, export_policy

    export_policy(SHIPPED_DIR / "depth_ppo.json", tmp_path / "mine")
    before = (tmp_path / "mine.json").read_bytes()
    args = ["compare", "--env", DEPTH, "--episodes", "100000"]  # would take hours if the check came after
    assert main([*args, "--policies", "pid", str(tmp_path / "mine.json"), "--json", str(tmp_path / "mine.json")]) == 1
    assert "is one of the input policy files" in capsys.readouterr().err
    assert (tmp_path / "mine.json").read_bytes() == before
    assert main([*args, "--policies", "pid", "--json", str(tmp_path)]) == 1
    assert "is a folder, not a file" in capsys.readouterr().err
    assert main([*args, "--policies", "pid", "--plot", str(tmp_path / "mine.json" / "x.png")]) == 1
    assert "is a file, not a folder" in capsys.readouterr().err


# --------------------------------------------------------------------- warm start (issue #11 part 2)


def test_init_policy_starts_from_its_weights_and_observation_statistics(tmp_path: Path) -> None:
    """``init_policy``: the first rollout acts exactly as the initial policy (weights and observation statistics
    loaded, on raw observations), the statistics keep its weight, and the run records which policy it was."""
    from stable_baselines3.common.callbacks import BaseCallback

    from autolycus_mj.training import storage
    from autolycus_mj.training.policies import SHIPPED_DIR, PPOPredictor, load_policy
    from autolycus_mj.training.train import train

    shipped = load_policy("ppo", DEPTH)
    rng = np.random.default_rng(0)
    raw = (shipped.obs_mean + rng.standard_normal((64, 15)) * np.sqrt(shipped.obs_var)).astype(np.float32)
    want = shipped.predict(raw, deterministic=True)[0]

    class AtStart(BaseCallback):
        def _on_training_start(self) -> None:
            pred = PPOPredictor.from_model(self.model, self.model.get_vec_normalize_env(), env_id=DEPTH)
            self.actions = pred.predict(raw, deterministic=True)[0]

        def _on_step(self) -> bool:
            return True

    cb = AtStart()
    cfg = _tiny(init_policy="ppo", policy_kwargs={"net_arch": [64, 64], "log_std_init": -2.0})
    res = train(cfg, tmp_path / "run", progress=False, verbose=0, callbacks=[cb])
    np.testing.assert_allclose(cb.actions, want, atol=1e-4)  # the reset's 2 observations moved the statistics
    assert np.abs(want).max() > 0.5  # a trained policy, not a fresh network's near-zero actions
    vn = res.vecnormalize
    assert vn.obs_rms.count > 1.2e6  # the shipped policy's 1204224 training steps (+ this run's 32 and resets)
    np.testing.assert_allclose(vn.obs_rms.mean, shipped.obs_mean, rtol=1e-3, atol=1e-3)
    init = res.metadata["init_policy"]
    assert init["name"] == "ppo" and init["spec"] == str(SHIPPED_DIR / "depth_ppo.json")
    assert init["spec_sha256"] == storage.sha256_file(SHIPPED_DIR / "depth_ppo.json")
    assert json.loads((tmp_path / "run" / "config.json").read_text())["init_policy"] == "ppo"


def test_init_policy_refusals(tmp_path: Path) -> None:
    from autolycus_mj.training.train import train

    with pytest.raises(ConfigError, match="init_policy"):
        _tiny(init_policy=3)
    with pytest.raises(ConfigError, match="classical controller"):
        train(_tiny(init_policy="pid"), tmp_path / "a", progress=False, verbose=0)
    with pytest.raises(ConfigError, match=r"another architecture.*net_arch: \[64, 64\] vs \[32, 32\]"):
        train(_tiny(init_policy="ppo"), tmp_path / "b", progress=False, verbose=0)  # TINY's net is [32, 32]
    with pytest.raises(ConfigError, match="observation normalisation"):
        train(_tiny(init_policy="ppo", policy_kwargs={"net_arch": [64, 64]}, normalize=False), tmp_path / "c",
              progress=False, verbose=0)


# ------------------------------------------------------------------ derived angle inputs (training/features.py)
def test_angle_features_train_store_and_reload_with_the_same_actions(tmp_path: Path) -> None:
    """``policy_kwargs.angle_features = ["heading_error"]``: the network's input gains atan2 of the normalised
    sin/cos pair, which jumps at +-180 deg; the spec records the pair; the reloaded policy acts as the
    in-memory one; a spec whose pair points outside the observation, or an unknown name, is refused."""
    import shutil

    from autolycus_mj.training import storage
    from autolycus_mj.training.features import AngleFeaturesExtractor
    from autolycus_mj.training.policies import PolicyLoadError, PPOPredictor, load_policy
    from autolycus_mj.training.train import train

    tiny = {**TINY, "env_kwargs": {"max_episode_steps": 50}}
    cfg = resolve_config(HEADING, overrides={**tiny, "policy_kwargs": {"net_arch": [8], "angle_features": ["heading_error"]}})
    res = train(cfg, tmp_path / "run", progress=False, verbose=0)
    assert isinstance(res.model.policy.features_extractor, AngleFeaturesExtractor)
    spec = json.loads((res.run_dir / "policy.json").read_text())
    names = gymnasium.make(HEADING).unwrapped.OBS_NAMES
    (pair,) = spec["policy"]["angle_features"]
    assert names[pair["sin"]] == "sin_heading_error" and names[pair["cos"]] == "cos_heading_error"
    env = gymnasium.make(HEADING, randomize=True)
    obs = np.stack([env.reset(seed=tconfig.EVAL_SEED_BASE + k)[0] for k in range(8)])
    loaded = load_policy(str(res.run_dir), HEADING)
    mem, _ = PPOPredictor.from_model(res.model, res.vecnormalize, env_id=HEADING).predict(obs)
    np.testing.assert_allclose(loaded.predict(obs)[0], mem, rtol=0, atol=1e-6)
    # the feature itself: the angle of the pair, a jump of 2 across the negative cos axis
    import torch

    ext = res.model.policy.features_extractor
    x = torch.zeros((2, len(names)))
    x[:, pair["cos"]] = -1.0
    x[0, pair["sin"]], x[1, pair["sin"]] = 1e-3, -1e-3
    f = ext(x)
    assert f.shape == (2, len(names) + 1) and float(f[0, -1]) > 0.99 and float(f[1, -1]) < -0.99
    # refusals: an index outside the observation; a name with no sin/cos pair in the observation
    bad = tmp_path / "bad"
    shutil.copytree(res.run_dir, bad)
    spec["policy"]["angle_features"] = [{"sin": 15, "cos": 99}]
    (bad / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(PolicyLoadError, match="angle_features"):
        storage.read_spec(bad / "policy.json")
    with pytest.raises(ValueError, match="no 'sin_depth_error'"):
        train(resolve_config(HEADING, overrides={**tiny, "policy_kwargs": {"angle_features": ["depth_error"]}}),
              tmp_path / "run2", progress=False, verbose=0)
    with pytest.raises(ConfigError, match="angle_features"):
        resolve_config(HEADING, overrides={**tiny, "policy_kwargs": {"angle_features": "heading_error"}})
