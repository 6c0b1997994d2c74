"""autolycus-mj: the Autolycus AUV (Tang, MIT 1999) in MuJoCo, with its hydrodynamics as fluid forces."""

from __future__ import annotations

from .effects import EFFECT_PARAMETERS, Effects
from .simulator import SimulationDiverged, Simulator
from .vehicle import Coefficients, Vehicle, VehicleFileError, load_vehicle

__version__ = "0.1.0"


def _register_envs() -> None:
    """Register the Gymnasium tasks (string entry points: nothing heavy is imported until gymnasium.make)."""
    try:
        from .envs import register_envs
    except ImportError:  # pragma: no cover - envs not installed
        return
    register_envs()


_register_envs()

__all__ = [
    "EFFECT_PARAMETERS",
    "Coefficients",
    "Effects",
    "SimulationDiverged",
    "Simulator",
    "Vehicle",
    "VehicleFileError",
    "__version__",
    "load_vehicle",
]
