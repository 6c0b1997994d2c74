"""The one module that converts between the thesis's SNAME frames and MuJoCo's z-up world.

SNAME (public API, recordings, reports): body x forward, y starboard, z down; earth x north, y east,
z down (z = depth); ZYX Euler angles (phi roll, theta pitch, psi yaw).

MuJoCo: the world and the vehicle body frame are the SNAME frames rotated by 180 deg about x, i.e.
``v_mujoco = F v_sname`` with ``F = diag(1, -1, -1)`` for positions, directions, velocities and angular
velocities (F is a proper rotation, so pseudo-vectors transform like vectors). MuJoCo world: x north,
y west, z up; body: x forward, y port, z up. Rotation matrices: ``R_mj = F R_sname F``; quaternions
(w, x, y, z): ``q_mj = (w, x, -y, -z)``.

A free joint's ``qvel`` is (linear velocity of the body origin in the world frame, angular velocity in the
body frame); its ``qfrc`` is (world-frame force at the body origin, body-frame torque).

All functions are vectorised over leading axes.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "F",
    "body_wrench_to_qfrc",
    "euler_to_matrix",
    "euler_to_quat",
    "matrix_to_euler",
    "matrix_to_quat",
    "mujoco_matrix_to_sname",
    "mujoco_quat_to_sname",
    "mujoco_to_sname",
    "mujoco_vector_to_sname",
    "quat_to_matrix",
    "sname_to_mujoco",
    "sname_vector_to_mujoco",
    "wrap_angle",
]

F = np.diag([1.0, -1.0, -1.0])
_FLIP = np.array([1.0, 1.0, -1.0, -1.0])  # quaternion conjugation by the 180-deg rotation about x
_F6 = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (w, x, y, z) -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def euler_to_matrix(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """ZYX Euler angles -> body-to-earth rotation R = Rz(psi) Ry(theta) Rx(phi) (Fossen eq. 2.18)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    shape = np.broadcast(cf, ct, cp).shape
    r = np.empty(shape + (3, 3))
    r[..., 0, 0] = cp * ct
    r[..., 0, 1] = cp * st * sf - sp * cf
    r[..., 0, 2] = sp * sf + cp * st * cf
    r[..., 1, 0] = sp * ct
    r[..., 1, 1] = sp * st * sf + cp * cf
    r[..., 1, 2] = -cp * sf + sp * st * cf
    r[..., 2, 0] = -st
    r[..., 2, 1] = ct * sf
    r[..., 2, 2] = ct * cf
    return r


def euler_to_quat(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """ZYX Euler angles -> unit quaternions (..., 4) as (w, x, y, z) of R = Rz(psi) Ry(theta) Rx(phi)."""
    cf, sf = np.cos(np.asarray(phi) / 2), np.sin(np.asarray(phi) / 2)
    ct, st = np.cos(np.asarray(theta) / 2), np.sin(np.asarray(theta) / 2)
    cp, sp = np.cos(np.asarray(psi) / 2), np.sin(np.asarray(psi) / 2)
    w = cf * ct * cp + sf * st * sp
    x = sf * ct * cp - cf * st * sp
    y = cf * st * cp + sf * ct * sp
    z = cf * ct * sp - sf * st * cp
    return np.stack(np.broadcast_arrays(w, x, y, z), axis=-1)


def matrix_to_euler(r: np.ndarray) -> np.ndarray:
    """Body-to-earth rotation (..., 3, 3) -> ZYX Euler angles (..., 3) = (phi, theta, psi)."""
    phi = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    theta = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), w >= 0."""
    r = np.asarray(r, dtype=float)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        t = np.trace(m)
        if t > 0:
            s = np.sqrt(t + 1.0) * 2
            q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        elif m[1, 1] > m[2, 2]:
            s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        else:
            s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        qa = np.asarray(q)
        out[i] = qa if qa[0] >= 0 else -qa
    return (out / np.linalg.norm(out, axis=-1, keepdims=True)).reshape(r.shape[:-2] + (4,))


def mujoco_to_sname(qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free-joint state (..., 7), (..., 6) -> (eta, nu, R).

    eta = (x, y, z, phi, theta, psi) earth-fixed SNAME; nu = (u, v, w, p, q, r) body-fixed SNAME;
    R = SNAME body-to-earth rotation (..., 3, 3).
    """
    qpos = np.asarray(qpos, dtype=float)
    qvel = np.asarray(qvel, dtype=float)
    r_s = quat_to_matrix(qpos[..., 3:7] * _FLIP)
    pos_s = qpos[..., 0:3] * _F6[:3]
    v_world_s = qvel[..., 0:3] * _F6[:3]
    v_body = np.einsum("...ji,...j->...i", r_s, v_world_s)
    w_body = qvel[..., 3:6] * _F6[3:]
    eta = np.concatenate([pos_s, matrix_to_euler(r_s)], axis=-1)
    nu = np.concatenate([v_body, w_body], axis=-1)
    return eta, nu, r_s


def sname_to_mujoco(eta: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eta, nu) SNAME -> free-joint (qpos, qvel)."""
    eta = np.asarray(eta, dtype=float)
    nu = np.asarray(nu, dtype=float)
    r_s = euler_to_matrix(eta[..., 3], eta[..., 4], eta[..., 5])
    q_s = matrix_to_quat(r_s)
    qpos = np.concatenate([eta[..., 0:3] * _F6[:3], q_s * _FLIP], axis=-1)
    v_world_s = np.einsum("...ij,...j->...i", r_s, nu[..., 0:3])
    qvel = np.concatenate([v_world_s * _F6[:3], nu[..., 3:6] * _F6[3:]], axis=-1)
    return qpos, qvel


def body_wrench_to_qfrc(r_s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """SNAME body wrench about the origin (..., 6) -> free-joint generalized force (..., 6)."""
    f_world_s = np.einsum("...ij,...j->...i", r_s, tau[..., 0:3])
    return np.concatenate([f_world_s * _F6[:3], tau[..., 3:6] * _F6[3:]], axis=-1)


def sname_vector_to_mujoco(v: np.ndarray) -> np.ndarray:
    """A position, direction or (angular) velocity: SNAME -> MuJoCo (either frame pair)."""
    return np.asarray(v, dtype=float) * _F6[:3]


def mujoco_vector_to_sname(v: np.ndarray) -> np.ndarray:
    """A position, direction or (angular) velocity (..., 3): MuJoCo -> SNAME (F is its own inverse)."""
    return sname_vector_to_mujoco(v)


def mujoco_quat_to_sname(q: np.ndarray) -> np.ndarray:
    """An orientation (..., 4) as (w, x, y, z) between MuJoCo-style frames (e.g. a geom in the vehicle body)
    -> the same orientation between the SNAME frames: F R F, i.e. (w, x, -y, -z). Its own inverse."""
    return np.asarray(q, dtype=float) * _FLIP


def mujoco_matrix_to_sname(r: np.ndarray) -> np.ndarray:
    """A rotation matrix (..., 3, 3) between MuJoCo-style frames -> between the SNAME frames: F R F."""
    r = np.asarray(r, dtype=float)
    return r * _F6[:3, None] * _F6[None, :3]
