# SPDX-License-Identifier: GPL-3.0-or-later
"""Head rotation (Euler XYZ radians, the Motion convention) in any Blender rotation mode, and back.

Keys are written in the rotation mode the object or pose bone already has, so the artist's
``rotation_mode`` is never changed: quaternions are kept sign-continuous (each the nearer of
``q`` and ``-q`` to the previous one, so F-curves never interpolate the long way round),
axis-angle keys come from those continuous quaternions, and Euler orders other than XYZ are
re-expressed frame by frame compatibly with the previous frame (no 2 pi jumps).
"""

from __future__ import annotations

import numpy as np
from mathutils import Euler, Quaternion

QUATERNION = "QUATERNION"
AXIS_ANGLE = "AXIS_ANGLE"
MOTION_ORDER = "XYZ"
"""The Euler order of ``Motion.rotation``."""

EULER_PATH = "rotation_euler"
QUATERNION_PATH = "rotation_quaternion"
AXIS_ANGLE_PATH = "rotation_axis_angle"
ROTATION_PATHS = (EULER_PATH, QUATERNION_PATH, AXIS_ANGLE_PATH)
"""Every property that holds an object's or pose bone's rotation."""

AXIS_EPSILON = 1e-9
"""Below this vector-part length a quaternion is the identity and its axis is undefined."""
DEFAULT_AXIS = (0.0, 1.0, 0.0)
"""Blender's axis-angle default axis (Y), used until a rotation defines one."""


def data_path(mode: str) -> str:
    """The property that holds a rotation in ``mode`` ('QUATERNION', 'AXIS_ANGLE' or an Euler order)."""
    if mode == QUATERNION:
        return QUATERNION_PATH
    if mode == AXIS_ANGLE:
        return AXIS_ANGLE_PATH
    return EULER_PATH


def quaternions(euler_xyz: np.ndarray) -> np.ndarray:
    """(T, 4) sign-continuous unit quaternions (w, x, y, z) of (T, 3) Euler XYZ radians."""
    out = np.array([tuple(Euler(tuple(e), MOTION_ORDER).to_quaternion()) for e in euler_xyz], np.float64)
    return continuous(out.reshape(-1, 4))


def continuous(quats: np.ndarray) -> np.ndarray:
    """``quats`` (T, 4) with each sign flipped where needed to lie nearest the previous one."""
    out = np.array(quats, dtype=np.float64, copy=True)
    for t in range(1, len(out)):
        if np.dot(out[t], out[t - 1]) < 0.0:
            out[t] = -out[t]
    return out


def euler_from_quaternions(quats: np.ndarray, order: str = MOTION_ORDER) -> np.ndarray:
    """(T, 3) Euler radians of ``order`` from (T, 4) quaternions, each compatible with the previous."""
    out = np.zeros((len(quats), 3), np.float64)
    previous: Euler | None = None
    for t, q in enumerate(quats):
        quat = Quaternion(tuple(q)).normalized()
        euler = quat.to_euler(order, previous) if previous is not None else quat.to_euler(order)
        out[t] = tuple(euler)
        previous = euler
    return out


def axis_angles(quats: np.ndarray) -> np.ndarray:
    """(T, 4) Blender axis-angle (angle, x, y, z) of continuous (T, 4) quaternions.

    The angle runs past pi where the quaternions do (w < 0), so consecutive keys stay close; where
    a rotation is the identity the previous axis is kept."""
    out = np.zeros((len(quats), 4), np.float64)
    axis = np.array(DEFAULT_AXIS)
    for t, (w, *vector) in enumerate(quats):
        vec = np.asarray(vector, dtype=np.float64)
        length = float(np.linalg.norm(vec))
        if length > AXIS_EPSILON:
            axis = vec / length
        out[t, 0] = 2.0 * np.arctan2(length, w)
        out[t, 1:] = axis
    return out


def mode_values(euler_xyz: np.ndarray, mode: str) -> np.ndarray:
    """(T, C) values of ``data_path(mode)`` for (T, 3) Euler XYZ radians: 4 for quaternion and
    axis-angle, 3 for an Euler order (XYZ passes through unchanged)."""
    euler_xyz = np.asarray(euler_xyz, dtype=np.float64)
    if mode == MOTION_ORDER:
        return euler_xyz
    quats = quaternions(euler_xyz)
    if mode == QUATERNION:
        return quats
    if mode == AXIS_ANGLE:
        return axis_angles(quats)
    return euler_from_quaternions(quats, mode)


def euler_xyz_from_mode(values: np.ndarray, mode: str) -> np.ndarray:
    """(T, 3) Euler XYZ radians from (T, C) values of ``data_path(mode)`` (the inverse of :func:`mode_values`)."""
    values = np.asarray(values, dtype=np.float64)
    if mode == MOTION_ORDER:
        return values
    if mode == QUATERNION:
        quats = values
    elif mode == AXIS_ANGLE:
        quats = np.array([tuple(Quaternion(tuple(v[1:]), float(v[0]))) for v in values]).reshape(-1, 4)
    else:
        quats = np.array([tuple(Euler(tuple(v), mode).to_quaternion()) for v in values]).reshape(-1, 4)
    return euler_from_quaternions(quats)


def slerp_euler(times: np.ndarray, euler_xyz: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """(N, 3) Euler XYZ radians at ``new_times`` (s), interpolated along the shortest arc between
    the two neighbouring keys of ``euler_xyz`` (T, 3) at ``times`` (T,) s; held beyond the ends."""
    quats = quaternions(euler_xyz)
    if len(quats) == 1:
        return np.repeat(np.asarray(euler_xyz, np.float64), len(new_times), axis=0)
    position = np.interp(new_times, times, np.arange(len(times), dtype=np.float64))
    lower = np.clip(np.floor(position).astype(np.int64), 0, len(times) - 2)
    fraction = position - lower
    out = np.array(
        [
            tuple(Quaternion(tuple(quats[i])).slerp(Quaternion(tuple(quats[i + 1])), float(f)))
            for i, f in zip(lower, fraction, strict=True)
        ]
    ).reshape(-1, 4)
    return euler_from_quaternions(out)
