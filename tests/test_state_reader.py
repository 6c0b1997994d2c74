"""The compiled kernel's state reader (``kernel.Runner.state``, the C conversion of MuJoCo's free-joint state to
SNAME eta / nu) against computations that do not use it:

1. hand-written states whose SNAME values follow from the frame definitions alone (one rotation axis each);
2. ``frames.mujoco_to_sname`` (the numpy conversion) of random states;
3. MuJoCo's own kinematics of the same random states: body position ``xpos``, orientation ``xmat`` and
   ``mj_objectVelocity`` in the body frame, turned into SNAME by the fixed flip F = diag(1, -1, -1) and the
   ZYX Euler angles written out below.

Replacing the reader with constants, or flipping one sign in it, fails every one of them (checked by hand).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from autolycus_mj import Simulator, frames, kernel
from autolycus_mj.model import vehicle_bodies

pytestmark = pytest.mark.skipif(
    not kernel.available(), reason=f"compiled fluid kernel unavailable: {kernel.unavailable_reason}"
)

N = 7


def c_reader(sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
    runner = sim._runner
    assert runner is not None and runner.data is sim.data, "the simulator did not take the C backend"
    return runner.state()


def set_raw_state(sim: Simulator, qpos: np.ndarray, qvel: np.ndarray) -> None:
    sim.data.qpos[:] = np.asarray(qpos, float).ravel()
    sim.data.qvel[:] = np.asarray(qvel, float).ravel()
    mujoco.mj_forward(sim.model, sim.data)


def random_raw_state(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    qpos = np.column_stack([rng.normal(size=(n, 2)), -rng.uniform(0.2, 4.0, n), q])
    qvel = np.column_stack([rng.normal(scale=0.4, size=(n, 3)), rng.normal(scale=0.5, size=(n, 3))])
    return qpos, qvel


def test_reader_on_hand_written_states() -> None:
    """One rotation axis per vehicle: MuJoCo (z up, y west/port) angle a about x, y, z is SNAME roll a, pitch -a,
    yaw -a; positions and velocities flip y and z."""
    sim = Simulator(n=3, backend="c")
    a = 0.4
    c, s = math.cos(a / 2), math.sin(a / 2)
    qpos = np.array([
        [1.0, 2.0, -3.0, c, s, 0.0, 0.0],  # about MuJoCo x: roll +a
        [-0.5, 0.25, -1.5, c, 0.0, s, 0.0],  # about MuJoCo y: pitch -a
        [0.0, -4.0, -0.5, c, 0.0, 0.0, s],  # about MuJoCo z: yaw -a
    ])
    # world linear velocity (0.5, 0.1, 0.2) MuJoCo = (0.5, -0.1, -0.2) SNAME earth; body angular (0.1, 0.2, 0.3)
    qvel = np.tile([0.5, 0.1, 0.2, 0.1, 0.2, 0.3], (3, 1))
    set_raw_state(sim, qpos, qvel)
    eta, nu = c_reader(sim)
    np.testing.assert_allclose(eta[:, :3], [[1.0, -2.0, 3.0], [-0.5, -0.25, 1.5], [0.0, 4.0, 0.5]], atol=1e-12)
    np.testing.assert_allclose(eta[:, 3:], [[a, 0, 0], [0, -a, 0], [0, 0, -a]], atol=1e-12)
    np.testing.assert_allclose(nu[:, 3:], np.tile([0.1, -0.2, -0.3], (3, 1)), atol=1e-12)
    v_earth = np.array([0.5, -0.1, -0.2])
    ca, sa = math.cos(a), math.sin(a)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])  # body-to-earth, roll a
    ry = np.array([[math.cos(-a), 0, math.sin(-a)], [0, 1, 0], [-math.sin(-a), 0, math.cos(-a)]])  # pitch -a
    rz = np.array([[math.cos(-a), -math.sin(-a), 0], [math.sin(-a), math.cos(-a), 0], [0, 0, 1]])  # yaw -a
    np.testing.assert_allclose(nu[:, :3], [r.T @ v_earth for r in (rx, ry, rz)], atol=1e-12)


def test_reader_matches_frames_conversion() -> None:
    sim = Simulator(n=N, backend="c")
    qpos, qvel = random_raw_state(np.random.default_rng(4), N)
    set_raw_state(sim, qpos, qvel)
    eta, nu = c_reader(sim)
    eta_ref, nu_ref, _ = frames.mujoco_to_sname(qpos, qvel)
    assert np.ptp(eta_ref, axis=0).min() > 0.05 and np.ptp(nu_ref, axis=0).min() > 0.05  # states differ
    np.testing.assert_allclose(eta, eta_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nu, nu_ref, rtol=0, atol=1e-12)


def test_reader_matches_mujoco_kinematics() -> None:
    """Against MuJoCo's xpos / xmat / mj_objectVelocity, not the frames module."""
    sim = Simulator(n=N, backend="c")
    qpos, qvel = random_raw_state(np.random.default_rng(5), N)
    set_raw_state(sim, qpos, qvel)
    eta, nu = c_reader(sim)
    flip = np.array([1.0, -1.0, -1.0])
    for i, body in enumerate(vehicle_bodies(sim.model)):
        np.testing.assert_allclose(eta[i, :3], flip * sim.data.xpos[body], atol=1e-12)
        r_mj = sim.data.xmat[body].reshape(3, 3)
        r = flip[:, None] * r_mj * flip[None, :]  # SNAME body-to-earth
        phi, theta, psi = math.atan2(r[2, 1], r[2, 2]), -math.asin(r[2, 0]), math.atan2(r[1, 0], r[0, 0])
        np.testing.assert_allclose(eta[i, 3:], [phi, theta, psi], atol=1e-9)
        vel = np.zeros(6)  # (angular, linear) at the body frame origin, in the body frame (XBODY: xpos, xmat)
        mujoco.mj_objectVelocity(sim.model, sim.data, mujoco.mjtObj.mjOBJ_XBODY, body, vel, 1)
        np.testing.assert_allclose(nu[i], np.r_[flip * vel[3:], flip * vel[:3]], atol=1e-9)


def test_reader_follows_the_state_it_reads() -> None:
    """Stepping changes what it reads, exactly as the frames conversion of the new MuJoCo state."""
    sim = Simulator(n=2, backend="c")
    sim.set_command([[1.5, 1.5, 0.5, -0.5], [-1.0, 1.0, 0.0, 0.0]])
    before = c_reader(sim)
    sim.step(50)
    after = c_reader(sim)
    assert not np.allclose(before[1], after[1])
    eta_ref, nu_ref, _ = frames.mujoco_to_sname(sim.data.qpos.reshape(2, 7), sim.data.qvel.reshape(2, 6))
    np.testing.assert_allclose(after[0], eta_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(after[1], nu_ref, rtol=0, atol=1e-12)
