"""Loading the MJCF model (one vehicle, or N independent vehicles in one model) and reading its mass data."""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from .frames import F, quat_to_matrix
from .hydrodynamics import RigidBody
from .vehicle import THRUSTER_NAMES, VehicleFileError, assets_dir, default_vehicle_path, read_vehicle_toml

__all__ = ["BODY_NAME", "THRUSTER_SITES", "build_model", "default_model_path", "rigid_body"]



def _default_body() -> str:
    """The default vehicle file's [model] body (Autolycus: ``autolycus``)."""
    try:
        doc = read_vehicle_toml(default_vehicle_path())
    except VehicleFileError:
        return "autolycus"  # a broken packaged file: load_vehicle() says why when it is used
    body = doc.get("model", {}).get("body") if isinstance(doc.get("model"), dict) else None
    return str(body) if body else "autolycus"


BODY_NAME = _default_body()
# MJCF site per thruster of the default vehicle: thruster_<name> (its vehicle file's thruster list, in order)
THRUSTER_SITES: tuple[str, ...] = tuple(f"thruster_{n}" for n in THRUSTER_NAMES)


def default_model_path() -> Path:
    """The packaged MJCF: ``assets/autolycus.xml`` in a checkout, ``autolycus_mj/assets`` in a wheel."""
    return assets_dir() / "autolycus.xml"


def build_model(
    n: int = 1,
    path: str | Path | None = None,
    *,
    spacing: float = 3.0,
    sensors: bool | None = None,
    visuals: bool | None = None,
    body: str | None = None,
) -> mujoco.MjModel:
    """Compile a model holding n independent vehicles (no contacts between them).

    n = 1 compiles the MJCF as it is (body ``autolycus``). n > 1 replicates the vehicle body with name
    prefixes ``v0/``, ``v1/``, ... laid out ``spacing`` metres apart in y. For n > 1 the defaults drop what a
    batch of simulations does not need and MuJoCo would otherwise update every step (measured at n = 1024:
    1.5 us per vehicle-step with them, 0.45 us without): the sensors (``sensors``) and the visual geoms,
    sites and cameras with collision detection (``visuals``). The simulator reads the state directly and
    applies thrust from the vehicle file, so neither changes the dynamics (a test checks it).
    """
    path = Path(path) if path is not None else default_model_path()
    if n < 1:
        raise ValueError(f"number of vehicles must be >= 1, got {n}")
    if not path.is_file():
        raise FileNotFoundError(f"MJCF model {path} does not exist")
    sensors = n == 1 if sensors is None else sensors
    visuals = n == 1 if visuals is None else visuals
    if n == 1 and sensors and visuals:
        return mujoco.MjModel.from_xml_path(str(path))
    xml = multi_vehicle_xml(path, n, spacing=spacing, sensors=sensors, visuals=visuals, body=body)
    # compile from text with the model's folder as the asset directory
    return mujoco.MjModel.from_xml_string(xml)


def multi_vehicle_xml(
    path: Path, n: int, *, spacing: float = 3.0, sensors: bool = False, visuals: bool = True,
    body: str | None = None,
) -> str:
    """The MJCF text of n copies of the vehicle body (names prefixed ``v{i}/``).

    Text replication compiles in well under a second for n = 1024, where attaching n MjSpec copies took
    minutes and gigabytes.
    """
    root = ET.parse(path).getroot()
    world = root.find("worldbody")
    name = BODY_NAME if body is None else body
    found = world.find(f"body[@name='{name}']") if world is not None else None
    if world is None or found is None:
        raise ValueError(f"{path}: no <body name={name!r}> in <worldbody>")
    body_el = found
    world.remove(body_el)
    if not visuals:
        for tag in ("geom", "camera") if sensors else ("geom", "site", "camera"):
            for el in body_el.findall(tag):
                body_el.remove(el)
        option = root.find("option")
        if option is None:
            option = ET.SubElement(root, "option")
        ET.SubElement(option, "flag", {"contact": "disable"})
    sensor_block = root.find("sensor")
    templates = list(sensor_block) if sensor_block is not None else []
    if sensor_block is not None:
        for s in templates:
            sensor_block.remove(s)
        if not sensors:
            root.remove(sensor_block)
    pos0 = [float(x) for x in body_el.get("pos", "0 0 0").split()]
    for i in range(n):
        prefix = f"v{i}/"
        b = copy.deepcopy(body_el)
        for el in b.iter():
            if "name" in el.attrib:
                el.set("name", prefix + el.attrib["name"])
        b.set("pos", f"{pos0[0]} {pos0[1] + spacing * i} {pos0[2]}")
        world.append(b)
        if sensors and sensor_block is not None:
            for s in templates:
                s2 = copy.deepcopy(s)
                for attr in ("name", "site", "objname", "body", "joint", "refname"):
                    if attr in s2.attrib:
                        s2.set(attr, prefix + s2.attrib[attr])
                sensor_block.append(s2)
    return ET.tostring(root, encoding="unicode")


def vehicle_bodies(model: mujoco.MjModel, body: str | None = None) -> list[int]:
    """Body ids of the vehicles (bodies named ``body``, default :data:`BODY_NAME`, or ``v{i}/body``), in order."""
    name = BODY_NAME if body is None else body
    ids = [i for i in range(model.nbody) if model.body(i).name.split("/")[-1] == name]
    if not ids:
        raise ValueError(f"model has no body named {name!r}")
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


def thruster_sites(model: mujoco.MjModel, body_id: int, names: Sequence[str] | None = None) -> list[int]:
    """Site ids of the thrusters ``names`` (a vehicle's ``thruster_names``; default the default vehicle's) of a
    vehicle body: sites ``thruster_<name>``."""
    name = model.body(body_id).name
    prefix = name[: name.rfind("/") + 1]  # "v{i}/" in a multi-vehicle model
    sites = THRUSTER_SITES if names is None else tuple(f"thruster_{n}" for n in names)
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + s) for s in sites]
