"""Layers point one way: the physics core imports no Gymnasium, torch or Rerun (checked on the source)."""

from __future__ import annotations

import ast
import re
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


def imported_modules(path: Path, package: str = "autolycus_mj") -> set[str]:
    """Absolute names of the modules a file of ``package`` imports: relative imports resolved (``.x`` is
    package.x, ``..x`` the parent's x; ``from . import x`` names package.x too)."""
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    parts = package.split(".")
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(parts[: len(parts) - node.level + 1]) if node.level else ""
            mod = ".".join(p for p in (base, node.module or "") if p)
            names.add(mod)
            if node.module is None:
                names.update(f"{mod}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_no_higher_layer(module: str) -> None:
    """A core module is a file, or a package (every file in it)."""
    if (PKG / module).is_dir():
        files = sorted((PKG / module).rglob("*.py"))
        mods = set().union(*(imported_modules(f, ".".join(("autolycus_mj", *f.relative_to(PKG).parent.parts)))
                             for f in files))
    else:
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


ENVS = Path(__file__).resolve().parents[1] / "envs"
_TRAINING_NAME = re.compile(r"^(autolycus_mj\.)?training(\.\w+)*$")


def envs_imports(path: Path) -> set[str]:
    """The modules an envs/ file imports (:func:`imported_modules` in autolycus_mj.envs), plus string constants
    that name a training module (what an ``importlib.import_module`` of a plugin list would load)."""
    names = imported_modules(path, "autolycus_mj.envs")
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and _TRAINING_NAME.match(node.value):
            names.add(node.value)
    return names


@pytest.mark.parametrize("path", sorted(ENVS.glob("*.py")), ids=lambda p: p.name)
def test_envs_import_nothing_from_training(path: Path) -> None:
    """The tasks do not know who trains on them: commands combining the layers live in the CLI layer."""
    bad = {m for m in envs_imports(path) if _TRAINING_NAME.match(m)}
    assert not bad, f"envs/{path.name} imports {sorted(bad)}"


def test_envs_layer_check_sees_a_training_import(tmp_path: Path) -> None:
    """The check above catches each form a leak can take."""
    for line in ("from autolycus_mj.training.policies import load_policy", "import autolycus_mj.training",
                 "from ..training import policies", "from .. import training",
                 "PLUGINS = ('autolycus_mj.training.policies',)"):
        f = tmp_path / "leak.py"
        f.write_text(line + "\n")
        assert {m for m in envs_imports(f) if _TRAINING_NAME.match(m)}, line


def test_importing_every_envs_module_loads_no_training_module() -> None:
    mods = ", ".join(f"autolycus_mj.envs.{p.stem}" for p in sorted(ENVS.glob("*.py")) if p.stem != "__init__")
    code = f"import sys, {mods}; print(sorted(m for m in sys.modules if m.startswith('autolycus_mj.training')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
