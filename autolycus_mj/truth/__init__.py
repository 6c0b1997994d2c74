"""An independent implementation of the Autolycus equations of motion, used as ground truth.

It shares no code with the rest of ``autolycus_mj`` (a test parses every file here and fails on any import of
the project); it reads only the project's data files. See ``README.md`` in this folder.
"""

from .campaign import Campaign, campaign, parse_effects, record
from .dynamics import ALL_EFFECTS, LIBRARY_EFFECTS, OUTSIDE_EFFECTS, Dynamics, check_effects
from .maneuvers import DEFAULT_MANEUVERS, MANEUVERS, Plan, depth_controller
from .sensors import CHANNEL_SETS, DEFAULT_NOISE, GROUPS, LOGGER_RATES
from .simulate import Schedule, SurfaceBreach, TrueRun, simulate
from .vehicle import COEFFICIENT_NAMES, TruthVehicle, load_truth_vehicle

__all__ = [
    "ALL_EFFECTS", "CHANNEL_SETS", "COEFFICIENT_NAMES", "DEFAULT_MANEUVERS", "DEFAULT_NOISE", "GROUPS",
    "LIBRARY_EFFECTS", "LOGGER_RATES", "MANEUVERS", "OUTSIDE_EFFECTS", "Campaign", "Dynamics", "Plan", "Schedule",
    "SurfaceBreach", "TrueRun", "TruthVehicle", "campaign", "check_effects", "depth_controller", "load_truth_vehicle",
    "parse_effects", "record", "simulate",
]
