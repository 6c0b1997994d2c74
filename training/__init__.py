"""PPO training and evaluation (installed as ``autolycus_mj.training``).

- :mod:`.config`: hyperparameters keyed by env id (``hyperparams.toml``), validated with clear errors;
- :mod:`.train`: PPO (stable-baselines3) on the batched vector env, VecNormalize, held-out evaluation,
  checkpoints; the ``autolycus-mj train`` command is in :mod:`.cli`;
- :mod:`.policies`: ``load_policy(name, env_id)`` for the shipped PPO policies (``policies/``), saved runs and
  the classical controllers; importing it registers ``"ppo"`` in ``autolycus_mj.envs.controllers``;
- :mod:`.storage`: policy files (``NAME.safetensors`` weights + ``NAME.json`` spec; nothing is unpickled) and run
  folders (lock, ``status.json`` with a manifest of file hashes, pre-flight checks of output paths);
- :mod:`.legacy`: ``autolycus-mj policy convert OLD --trust-pickle --out NEW`` for old pickled SB3 files you trust;
- :mod:`.evaluation`: controller comparison (``autolycus-mj compare``): table, JSON, plot.

This package imports nothing heavy: torch and stable-baselines3 load only when a model is trained or loaded.
"""

__all__ = ["load_policy"]


def __getattr__(name: str) -> object:
    """``from autolycus_mj.training import load_policy`` (imported on first use; nothing heavy)."""
    if name == "load_policy":
        from .policies import load_policy

        return load_policy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
