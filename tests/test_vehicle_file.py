"""Bad vehicle files are rejected with a message naming the key and the value; the packaged file is complete."""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from autolycus_mj import Simulator, VehicleFileError, load_vehicle
from autolycus_mj.effects import EffectArrays, Effects
from autolycus_mj.hydrodynamics import HydroParams
from autolycus_mj.vehicle import COEFFICIENT_UNITS, REQUIRED_COEFFICIENTS, default_vehicle_path

XUU_LINE = 'Xuu = { value = -40.0, unit = "kg/m", source = "Table 5-1" }'
PORT_DIRECTION = "direction = [1.0, 0.0, 0.0]"  # the first direction in the file: thrusters.port


@pytest.fixture
def vehicle_copy(tmp_path: Path):
    """Write a modified copy of the packaged vehicle file (with its component table) and return its path."""
    src = default_vehicle_path()
    shutil.copy(src.parent / "autolycus-components.csv", tmp_path / "autolycus-components.csv")
    text = src.read_text()

    def make(old: str, new: str, count: int = 1) -> Path:
        assert text.count(old) >= 1, f"{old!r} is not in the packaged file"
        path = tmp_path / "autolycus.toml"
        path.write_text(text.replace(old, new, count))
        return path

    return make


def _error(path: Path) -> str:
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    msg = str(info.value)
    assert str(path) in msg  # names the file
    return msg


def test_unchanged_copy_loads(vehicle_copy):
    v = load_vehicle(vehicle_copy("schema = 1", "schema = 1"))
    assert v.coefficients("final").Xuu == -40.0


def test_missing_key(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE + "\n", ""))
    assert "coefficients.final" in msg and "missing" in msg and "Xuu" in msg


def test_unknown_key(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE, XUU_LINE + '\nXqq = { value = -1.0, unit = "kg/m", source = "made up" }'))
    assert "unknown" in msg and "Xqq" in msg


def test_wrong_unit(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE, XUU_LINE.replace('"kg/m"', '"N s/m"')))
    assert "coefficients.final.Xuu" in msg and "'N s/m'" in msg and "'kg/m'" in msg


def test_damping_of_the_wrong_sign(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE, XUU_LINE.replace("-40.0", "40.0")))
    assert "coefficients.final.Xuu = 40.0" in msg and "sign" in msg


def test_added_mass_of_the_wrong_sign_in_the_file(vehicle_copy):
    msg = _error(vehicle_copy('Xud = { value = -7.216,', 'Xud = { value = 50.0,'))
    assert "coefficients.final.Xud = 50.0" in msg and "sign" in msg


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_value(vehicle_copy, bad):
    msg = _error(vehicle_copy(XUU_LINE, XUU_LINE.replace("-40.0", bad)))
    assert "coefficients.final.Xuu" in msg and bad in msg and "finite" in msg


def test_value_that_is_not_a_number(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE, XUU_LINE.replace("-40.0", '"-40"')))
    assert "coefficients.final.Xuu" in msg and "'-40'" in msg


def test_missing_source(vehicle_copy):
    msg = _error(vehicle_copy(XUU_LINE, 'Xuu = { value = -40.0, unit = "kg/m" }'))
    assert "coefficients.final.Xuu" in msg and "source" in msg


@pytest.mark.parametrize("bad", ["[1.0, 0.0]", "[2.0, 0.0, 0.0]", "[nan, 0.0, 0.0]", "[[1.0], [0.0], [0.0]]"])
def test_malformed_thruster_direction(vehicle_copy, bad):
    msg = _error(vehicle_copy(PORT_DIRECTION, f"direction = {bad}"))
    assert "thrusters.port.direction" in msg and "unit 3-vector" in msg
    assert bad in msg  # names the value


@pytest.mark.parametrize("bad", ['"forward"', '["a", "b", "c"]'])
def test_non_numeric_thruster_direction(vehicle_copy, bad):
    msg = _error(vehicle_copy(PORT_DIRECTION, f"direction = {bad}"))
    assert "thrusters.port.direction" in msg


def test_indefinite_mass_matrix_is_rejected_by_the_simulator(vehicle_copy):
    # Yrd couples sway and yaw; the sign check allows either sign. With |m xG - Yrd| > sqrt((m - Yvd)(Izz - Nrd))
    # (about 25.7 kg m) the v-r block of M_RB + M_A has a negative determinant.
    path = vehicle_copy('Yrd = { value = 1.0,', 'Yrd = { value = 30.0,')
    vehicle = load_vehicle(path)  # loads: every entry is well formed
    assert vehicle.coefficients("final").Yrd == 30.0
    with pytest.raises(ValueError, match="not positive definite") as info:
        Simulator(vehicle)
    assert "smallest eigenvalue" in str(info.value) and "'Yrd': 30.0" in str(info.value)


def test_indefinite_mass_matrix_from_coefficients_is_rejected():
    sim = Simulator()
    good = sim.vehicle.coefficients("final")
    for bad in (good.replace(Xud=50.0), good.replace(Zqd=-40.0)):
        with pytest.raises(ValueError, match="not positive definite"):
            Simulator(coefficients=bad)
        with pytest.raises(ValueError, match="not positive definite"):
            HydroParams.build(
                sim.rigid, bad, g=9.81, ballast=0.0, r_b=np.zeros(3), thrust_matrix=sim.vehicle.thrust_matrix(),
                effects=EffectArrays.build(Effects(), 1),
            )


def test_packaged_file_is_complete():
    vehicle = load_vehicle()
    assert set(vehicle.coefficient_sets) >= {"final", "strip"}
    raw = tomllib.loads(default_vehicle_path().read_text())
    for set_name in ("final", "strip"):
        table = raw["coefficients"][set_name]
        assert set(REQUIRED_COEFFICIENTS) <= set(table)
        for key, entry in table.items():
            assert entry["unit"] == COEFFICIENT_UNITS[key], f"{set_name}.{key}"
            assert isinstance(entry["source"], str) and entry["source"].strip(), f"{set_name}.{key} has no source"
            assert vehicle.sources[f"coefficients.{set_name}.{key}"] == entry["source"]
            assert math.isfinite(getattr(vehicle.coefficients(set_name), key))
    # the thesis's values (reference sheet) are the ones loaded
    final, strip = vehicle.coefficients("final"), vehicle.coefficients("strip")
    assert (final.Xuu, final.Mqq, final.Nvv, final.Xud) == (-40.0, -70.0, 14.0, pytest.approx(-0.4 * 18.04))
    assert (strip.Xuu, strip.Zww) == (-2.4787, -81.1292)
    # every other physical quantity carries a unit and a source too
    for section in ("environment", "geometry"):
        for key, entry in raw[section].items():
            assert {"value", "unit", "source"} <= set(entry), f"{section}.{key}"
    for name, thruster in raw["thrusters"].items():
        for key in ("position", "max_thrust"):
            assert {"value", "unit", "source"} <= set(thruster[key]), f"thrusters.{name}.{key}"
