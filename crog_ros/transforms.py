"""Pose <-> 4x4 conversions for parameters and messages ([x, y, z, qx, qy, qz, qw], ROS order)."""
from __future__ import annotations

import numpy as np


def quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    R = np.asarray(R, float)[:3, :3]
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q = np.asarray(q)
    return -q if q[3] < 0 else q


def pose7_to_matrix(pose) -> np.ndarray:
    pose = np.asarray(pose, float)
    if pose.shape != (7,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"pose must be 7 finite numbers [x, y, z, qx, qy, qz, qw], got {pose}")
    if np.linalg.norm(pose[3:]) < 1e-9:
        raise ValueError("pose quaternion is zero")
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(pose[3:])
    T[:3, 3] = pose[:3]
    return T


def matrix_to_pose7(T) -> list[float]:
    T = np.asarray(T, float)
    return [*map(float, T[:3, 3]), *map(float, matrix_to_quat(T))]
