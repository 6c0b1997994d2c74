"""Packaged MJCF model and its model card (installed as ``autolycus_mj.assets``)."""
