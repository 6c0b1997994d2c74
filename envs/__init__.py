"""Gymnasium tasks for Autolycus (installed as ``autolycus_mj.envs``)."""


def register_envs() -> None:
    """Gymnasium entry point; the tasks register themselves when this package is imported."""
