"""Listing kinematics of the sphere (paper section 2.1-2.2).

Conventions (the paper's): row vectors, rotations act on the right (``v = u @ R``),
primary position ``i = (1, 0, 0)``, ``z`` up. An admissible position is given by the
colatitude ``theta`` (tilt, rad) and circular angle ``phi`` (rad); its rotation axis is
``n = (0, -sin phi, cos phi)`` in the y-z (Listing) plane and the line of sight is
``v = (cos theta, sin theta cos phi, sin theta sin phi)``.
"""

from __future__ import annotations

import numpy as np

I_AXIS = np.array([1.0, 0.0, 0.0])


def rotation(angle: float, axis: np.ndarray) -> np.ndarray:
    """Row-vector matrix of the right-handed rotation by ``angle`` (rad) about unit ``axis``.

    ``u @ rotation(a, k)`` is ``u`` turned by ``a`` about ``k``; the matrix is the transpose
    of the usual column-vector (Rodrigues) matrix.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    c, s = np.cos(angle), np.sin(angle)
    cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    column = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(a, a)
    return column.T


def axis_n(phi: float) -> np.ndarray:
    """Rotation axis ``n = (0, -sin phi, cos phi)`` of the admissible position at ``phi``."""
    return np.array([0.0, -np.sin(phi), np.cos(phi)])


def axis_m(phi: float) -> np.ndarray:
    """The axis ``m = i x n`` completing (i, n, m), used for the off-axis torques."""
    return np.cross(I_AXIS, axis_n(phi))


def line_of_sight(theta: float, phi: float) -> np.ndarray:
    """Line of sight ``v`` (unit vector) of the admissible position (theta, phi)."""
    st = np.sin(theta)
    return np.array([np.cos(theta), st * np.cos(phi), st * np.sin(phi)])


def listing_rotation(theta: float, phi: float) -> np.ndarray:
    """Admissible rotation as the paper's Euler product R(phi, i) R(theta, n) R(-phi, v).

    The axes ``n`` and ``v`` are the fixed-space vectors of the final position; the
    product is applied left to right on row vectors. Tests check that it is a pure tilt
    (axis in the Listing plane, no torsion).
    """
    n = axis_n(phi)
    v = line_of_sight(theta, phi)
    return rotation(phi, I_AXIS) @ rotation(theta, n) @ rotation(-phi, v)


def rotations(angle: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """:func:`rotation` for arrays: ``angle`` (rad, shape S) about unit ``axis`` (shape
    S + (3,), or (3,) for one axis): row-vector matrices of shape S + (3, 3)."""
    angle = np.asarray(angle, dtype=float)
    a = np.broadcast_to(np.asarray(axis, dtype=float), angle.shape + (3,))
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    zero = np.zeros_like(x)
    # the transpose of the cross-product matrix, for row vectors
    cross_t = np.stack([np.stack([zero, z, -y], -1), np.stack([-z, zero, x], -1),
                        np.stack([y, -x, zero], -1)], -2)
    return c * np.eye(3) + s * cross_t + (1.0 - c) * a[..., :, None] * a[..., None, :]


def listing_rotations(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """:func:`listing_rotation` for arrays of (theta, phi) (rad, broadcast together):
    shape S + (3, 3)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    st = np.sin(theta)
    n = np.stack([np.zeros_like(phi), -np.sin(phi), np.cos(phi)], -1)
    v = np.stack([np.cos(theta), st * np.cos(phi), st * np.sin(phi)], -1)
    return rotations(phi, I_AXIS) @ rotations(theta, n) @ rotations(-phi, v)


def angular_velocity(theta: float, phi: float, theta_dot: float, phi_dot: float) -> np.ndarray:
    """Angular velocity ``omega = phi_dot (i - v) + theta_dot n`` (rad/s)."""
    return phi_dot * (I_AXIS - line_of_sight(theta, phi)) + theta_dot * axis_n(phi)


def kinetic_energy(
    inertia: float, theta: np.ndarray, theta_dot: np.ndarray, phi_dot: np.ndarray
) -> np.ndarray:
    """Kinetic energy ``I/2 (theta_dot^2 + 4 sin^2(theta/2) phi_dot^2)`` (J); arrays welcome."""
    s = np.sin(np.asarray(theta) / 2.0)
    return 0.5 * inertia * (np.asarray(theta_dot) ** 2 + 4.0 * s * s * np.asarray(phi_dot) ** 2)


def rotation_axis_angle(matrix: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit axis and angle (rad, in [0, pi]) of a row-vector rotation matrix."""
    column = np.asarray(matrix).T
    angle = float(np.arccos(np.clip((np.trace(column) - 1.0) / 2.0, -1.0, 1.0)))
    w = np.array(
        [column[2, 1] - column[1, 2], column[0, 2] - column[2, 0], column[1, 0] - column[0, 1]]
    )
    norm = np.linalg.norm(w)
    if norm == 0.0:
        return np.array([0.0, 0.0, 1.0]), angle
    return w / norm, angle
