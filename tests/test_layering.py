"""Layers point one way: the physics core imports no Gymnasium, torch or Rerun (checked on the source)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "autolycus_mj"
# the physics core (maneuvers.py and plots.py sit above it: their CLI may hand a run to the Rerun layer)
CORE = [
    "vehicle", "frames", "hydrodynamics", "effects", "simulator", "model", "kernel", "recording", "rollout",
    "atomic", "mass_properties", "strip_theory",
]
FORBIDDEN = ("gymnasium", "torch", "stable_baselines3", "rerun")


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                names.add(node.module)
            elif node.level == 1 and node.module:
                names.add(f"autolycus_mj.{node.module}")
    return names


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_no_higher_layer(module: str) -> None:
    mods = imported_modules(PKG / f"{module}.py")
    bad = {m for m in mods if m.split(".")[0] in FORBIDDEN}
    bad |= {m for m in mods if m.startswith(("autolycus_mj.envs", "autolycus_mj.training", "autolycus_mj.identification",
                                              "autolycus_mj.visualization"))}
    assert not bad, f"{module}.py imports {sorted(bad)}"


def test_simulating_loads_no_torch_or_rerun() -> None:
    code = (
        "import sys; from autolycus_mj import Simulator; s = Simulator(); s.step(10); "
        "print(sorted(m for m in ('torch', 'stable_baselines3', 'rerun') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
