"""UR5e facts (official default_kinematics / joint_limits values) and base-frame helpers.

Sources are in shared/reference/ros_ur_reference.md §1. The URDF generator, the kinematics, the
trajectory limits and the simulated arm all read these constants, so there is one place to change.
"""
import math
from pathlib import Path

import numpy as np
import yaml

from crog_ros import sim_dir

ARMS = ("left", "right")

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
FINGER_JOINT_NAMES = ("finger_left_joint", "finger_right_joint")

# Standard DH (UR convention): (a, d, alpha) per joint, theta = q.
DH_A = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
DH_D = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

# default_kinematics.yaml joint origins (xyz, rpy); the yaml's rounded pi/2 written exactly.
HALF_PI = math.pi / 2
JOINT_ORIGINS = {
    "shoulder_pan_joint": ((0.0, 0.0, 0.1625), (0.0, 0.0, 0.0)),
    "shoulder_lift_joint": ((0.0, 0.0, 0.0), (HALF_PI, 0.0, 0.0)),
    "elbow_joint": ((-0.425, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "wrist_1_joint": ((-0.3922, 0.0, 0.1333), (0.0, 0.0, 0.0)),
    "wrist_2_joint": ((0.0, -0.0997, 0.0), (HALF_PI, 0.0, 0.0)),
    "wrist_3_joint": ((0.0, 0.0996, 0.0), (HALF_PI, math.pi, math.pi)),
}
LINK_MASSES = {  # physical_parameters.yaml
    "base_link_inertia": 4.0,
    "shoulder_link": 3.761,
    "upper_arm_link": 8.058,
    "forearm_link": 2.846,
    "wrist_1_link": 1.37,
    "wrist_2_link": 1.3,
    "wrist_3_link": 0.365,
}

POSITION_LOW = np.array([-2.0, -2.0, -1.0, -2.0, -2.0, -2.0]) * math.pi  # elbow +-pi
POSITION_HIGH = -POSITION_LOW
MAX_VELOCITY = math.pi  # rad/s, every joint (joint_limits.yaml)
MAX_EFFORT = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)  # N m
DEFAULT_ACCELERATION = 5.0  # rad/s^2, ur_moveit_config "chosen conservatively"
DEFAULT_JERK = 80.0  # rad/s^3; UR publishes none, MoveIt's Ruckig default is 100
CONTROL_RATE_HZ = 125.0

# Tool pointing straight down, elbow up, wrist over the table side of the base: tool0 at
# (0.30, 0.13, 0.33) m in base_link (tcp 0.17 m above the table), outside the object workspace.
HOME = np.array([0.0, -2.0, 2.3, -1.8708, -1.5708, 0.0])


def joint_names(prefix: str) -> list[str]:
    """Arm joint names in controller order with the tf prefix, e.g. `left_shoulder_pan_joint`."""
    return [prefix + name for name in JOINT_NAMES]


def finger_joint_names(prefix: str) -> list[str]:
    return [prefix + name for name in FINGER_JOINT_NAMES]


def arm_prefix(arm: str) -> str:
    """`left` -> `left_`; unknown arm names are an error, not a silent default."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}; expected one of {ARMS}")
    return arm + "_"


def urdf_path(arm: str) -> Path:
    return sim_dir() / "urdf" / f"{arm}_ur5e.urdf"


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose_to_matrix(xyz, yaw: float = 0.0) -> np.ndarray:
    """4x4 transform from a position and a rotation about z (arm bases, top-down grasps)."""
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def load_cell(world_yaml: str | Path | None = None) -> dict:
    """sim/world.yaml, the one source of the cell layout (arm bases, containers, camera)."""
    path = Path(world_yaml) if world_yaml else sim_dir() / "world.yaml"
    return yaml.safe_load(path.read_text())


def load_base_poses(cell: dict | None = None) -> dict[str, np.ndarray]:
    """T_world_base per arm (from the cell dict, default sim/world.yaml)."""
    cell = cell or load_cell()
    return {arm: pose_to_matrix(c["base_xyz"], float(c["base_yaw"]))
            for arm, c in cell["arms"].items()}


def load_container_positions(cell: dict | None = None) -> dict[str, np.ndarray]:
    """Container bottom-centre (world) per arm."""
    cell = cell or load_cell()
    return {arm: np.asarray(c["container_xyz"], float) for arm, c in cell["arms"].items()}


def dh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0, sa, ca, d], [0, 0, 0, 1]])


def dh_fk(q) -> np.ndarray:
    """base_link -> tool0 from the DH table: Rz(pi) . T_DH_06(q) (reference §1.2, measured)."""
    T = pose_to_matrix((0.0, 0.0, 0.0), math.pi)
    for a, d, alpha, theta in zip(DH_A, DH_D, DH_ALPHA, q, strict=True):
        T = T @ dh_transform(a, d, alpha, theta)
    return T
