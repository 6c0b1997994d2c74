"""PPO training and evaluation (installed as ``autolycus_mj.training``)."""
