"""Loading the MJCF model (one vehicle, or N independent vehicles in one model) and reading its mass data."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from .frames import F, quat_to_matrix
from .hydrodynamics import RigidBody

__all__ = ["BODY_NAME", "THRUSTER_SITES", "build_model", "default_model_path", "rigid_body"]

BODY_NAME = "autolycus"
THRUSTER_SITES = ("thruster_port", "thruster_stbd", "thruster_fore", "thruster_aft")


def default_model_path() -> Path:
    """The packaged MJCF: ``assets/autolycus.xml`` in a checkout, ``autolycus_mj/assets`` in a wheel."""
    try:
        p = Path(str(resources.files("autolycus_mj.assets") / "autolycus.xml"))
        if p.is_file():
            return p
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parents[1] / "assets" / "autolycus.xml"


def build_model(n: int = 1, path: str | Path | None = None, *, spacing: float = 3.0) -> mujoco.MjModel:
    """Compile a model holding n independent vehicles (no contacts between them).

    n = 1 compiles the MJCF as it is (body ``autolycus``); n > 1 attaches n copies of the vehicle body
    with prefixes ``v0/``, ``v1/``, ... laid out ``spacing`` metres apart in y.
    """
    path = Path(path) if path is not None else default_model_path()
    if n < 1:
        raise ValueError(f"number of vehicles must be >= 1, got {n}")
    if not path.is_file():
        raise FileNotFoundError(f"MJCF model {path} does not exist")
    if n == 1:
        return mujoco.MjModel.from_xml_path(str(path))
    spec = mujoco.MjSpec.from_file(str(path))
    spec.delete(spec.body(BODY_NAME))
    template = mujoco.MjSpec.from_file(str(path))
    for i in range(n):
        child = template.copy()  # attaching moves the body out of its spec
        frame = spec.worldbody.add_frame(pos=[0.0, spacing * i, 0.0])
        frame.attach_body(child.body(BODY_NAME), f"v{i}/", "")
    return spec.compile()


def vehicle_bodies(model: mujoco.MjModel) -> list[int]:
    """Body ids of the vehicles, in order."""
    ids = [i for i in range(model.nbody) if model.body(i).name.split("/")[-1] == BODY_NAME]
    if not ids:
        raise ValueError(f"model has no body named {BODY_NAME!r}")
    return ids


def rigid_body(model: mujoco.MjModel, body_id: int | None = None) -> RigidBody:
    """Mass properties of a vehicle body, about its origin, in SNAME axes."""
    bid = vehicle_bodies(model)[0] if body_id is None else body_id
    m = float(model.body_mass[bid])
    r_g = F @ model.body_ipos[bid]
    rot = quat_to_matrix(model.body_iquat[bid])
    i_cg_mj = rot @ np.diag(model.body_inertia[bid]) @ rot.T
    i_cg = F @ i_cg_mj @ F
    i_o = i_cg + m * (np.dot(r_g, r_g) * np.eye(3) - np.outer(r_g, r_g))
    return RigidBody(mass=m, r_g=r_g, inertia=i_o)


def thruster_sites(model: mujoco.MjModel, body_id: int) -> list[int]:
    prefix = model.body(body_id).name[: -len(BODY_NAME)]
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + s) for s in THRUSTER_SITES]
