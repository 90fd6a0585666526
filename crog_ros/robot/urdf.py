"""Generate the prefixed UR5e + parallel-gripper URDFs in sim/urdf/ from one template.

Both arms come from the same function, so left and right cannot diverge; the base pose in the
world is not in the file (the sim and the executor read it from sim/world.yaml).
Run `python -m crog_ros.robot.urdf` after changing anything here.
"""
import math
from dataclasses import dataclass
from pathlib import Path

from crog_ros import sim_dir
from crog_ros.robot import ur5e


@dataclass(frozen=True)
class GripperSpec:
    """Robotiq 2F-85-like gripper: fingers slide along tool0 x, positive joint = closing."""

    stroke: float = 0.085  # max opening between the pads [m]
    palm_length: float = 0.10  # tool0 -> finger base along tool0 z [m]
    finger_length: float = 0.06  # finger base -> fingertip [m]
    pad_thickness: float = 0.012
    pad_width: float = 0.022
    palm_depth: float = 0.045  # the palm box across the closing axis [m]
    mount_length: float = 0.05  # tool0 -> palm box: the coupling cylinder's length [m]
    mount_radius: float = 0.04
    palm_mass: float = 0.8
    finger_mass: float = 0.05
    finger_effort: float = 100.0  # N, per finger
    finger_velocity: float = 0.15  # m/s

    @property
    def tcp_offset(self) -> float:
        """tool0 -> tcp (fingertip centre) along tool0 z."""
        return self.palm_length + self.finger_length

    @property
    def palm_span(self) -> float:
        """The palm box along the closing axis: both open fingers and 5 mm on each side."""
        return self.stroke + 2 * self.pad_thickness + 0.01


DEFAULT_GRIPPER = GripperSpec()

# Simple collision/visual shapes per link: (kind, size, xyz, rpy) in the link frame;
# cylinder size = (radius, length) along the shape's z, box size = (x, y, z).
_Y = (math.pi / 2, 0.0, 0.0)  # cylinder axis along the link's y
_X = (0.0, math.pi / 2, 0.0)  # cylinder axis along the link's x
ARM_SHAPES = {
    "base_link_inertia": [("cylinder", (0.075, 0.09), (0, 0, 0.045), (0, 0, 0))],
    "shoulder_link": [("cylinder", (0.06, 0.13), (0, 0, -0.02), (0, 0, 0))],
    "upper_arm_link": [
        ("cylinder", (0.06, 0.14), (0, 0, 0.07), (0, 0, 0)),
        ("cylinder", (0.05, 0.425), (-0.2125, 0, 0.138), _X),
        ("cylinder", (0.05, 0.13), (-0.425, 0, 0.075), (0, 0, 0)),
    ],
    "forearm_link": [
        ("cylinder", (0.038, 0.3922), (-0.1961, 0, 0.007), _X),
        ("cylinder", (0.04, 0.12), (-0.3922, 0, 0.07), (0, 0, 0)),
    ],
    "wrist_1_link": [("cylinder", (0.04, 0.11), (0, -0.02, 0), _Y)],
    "wrist_2_link": [("cylinder", (0.04, 0.11), (0, 0.02, 0), _Y)],
    "wrist_3_link": [("cylinder", (0.04, 0.04), (0, 0, -0.02), (0, 0, 0))],
}
COLORS = {"arm": "0.7 0.72 0.75 1", "joint": "0.15 0.3 0.55 1", "gripper": "0.15 0.15 0.15 1"}


def _f(values) -> str:
    return " ".join(f"{v:.12g}" for v in values)


def _shape_xml(kind, size, xyz, rpy, color_name) -> str:
    geom = (
        f'<cylinder radius="{size[0]:.6g}" length="{size[1]:.6g}"/>'
        if kind == "cylinder"
        else f'<box size="{_f(size)}"/>'
    )
    origin = f'<origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>'
    return (
        f"    <visual>{origin}<geometry>{geom}</geometry>"
        f'<material name="{color_name}"/></visual>\n'
        f"    <collision>{origin}<geometry>{geom}</geometry></collision>\n"
    )


def _inertia(mass, shapes) -> tuple[tuple, tuple]:
    """CoM at the mass-weighted shape centres; inertia of a solid cylinder/box about the CoM,
    diagonal approximation (as physical_parameters.yaml approximates links by cylinders)."""
    if not shapes:
        return (0.0, 0.0, 0.0), (1e-5, 1e-5, 1e-5)
    vols, centres = [], []
    for kind, size, xyz, _ in shapes:
        vols.append(math.pi * size[0] ** 2 * size[1] if kind == "cylinder" else math.prod(size))
        centres.append(xyz)
    total = sum(vols)
    com = tuple(sum(v * c[i] for v, c in zip(vols, centres, strict=True)) / total for i in range(3))
    ixx = iyy = izz = 0.0
    for (kind, size, xyz, rpy), v in zip(shapes, vols, strict=True):
        m = mass * v / total
        if kind == "cylinder":
            r, h = size
            axial, radial = 0.5 * m * r * r, m * (3 * r * r + h * h) / 12
            along = "x" if rpy == _X else "y" if rpy == _Y else "z"
            ix, iy, iz = (
                (axial, radial, radial)
                if along == "x"
                else (radial, axial, radial)
                if along == "y"
                else (radial, radial, axial)
            )
        else:
            sx, sy, sz = size
            ix, iy, iz = (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12,
                          m * (sx**2 + sy**2) / 12)
        d = [xyz[i] - com[i] for i in range(3)]
        ixx += ix + m * (d[1] ** 2 + d[2] ** 2)
        iyy += iy + m * (d[0] ** 2 + d[2] ** 2)
        izz += iz + m * (d[0] ** 2 + d[1] ** 2)
    return com, (ixx, iyy, izz)


def _link(name, mass=0.0, shapes=(), color_name="arm") -> str:
    body = "".join(_shape_xml(*s, color_name) for s in shapes)
    # Frames get a tiny explicit inertial: PyBullet gives links without one a mass of 1 kg.
    com, (ixx, iyy, izz) = _inertia(mass, shapes) if mass > 0 else ((0, 0, 0), (1e-8,) * 3)
    mass = max(mass, 1e-4)
    body += (
        f'    <inertial><origin xyz="{_f(com)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>\n"
    )
    return f'  <link name="{name}">\n{body}  </link>\n'


def _joint(name, kind, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0), axis=None, limit=None) -> str:
    out = f'  <joint name="{name}" type="{kind}">\n'
    out += f'    <parent link="{parent}"/><child link="{child}"/>\n'
    out += f'    <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>\n'
    if axis is not None:
        out += f'    <axis xyz="{_f(axis)}"/>\n'
    if limit is not None:
        lo, hi, effort, vel = limit
        out += (f'    <limit lower="{lo:.12g}" upper="{hi:.12g}" effort="{effort:.6g}" '
                f'velocity="{vel:.6g}"/>\n')
        out += '    <dynamics damping="0.0" friction="0.0"/>\n'
    return out + "  </joint>\n"


def ur5e_urdf(prefix: str, gripper: GripperSpec = DEFAULT_GRIPPER) -> str:
    """URDF text of one UR5e with the gripper, every link and joint name prefixed."""
    p = prefix
    parts = [f'<?xml version="1.0"?>\n<!-- generated by crog_ros/robot/urdf.py: do not edit -->\n'
             f'<robot name="{p}ur5e">\n']
    parts += [f'  <material name="{n}"><color rgba="{c}"/></material>\n' for n, c in COLORS.items()]
    # Shapeless root: its inertial frame is its link frame, so PyBullet's basePosition = base_link.
    parts.append(_link(p + "base_link"))
    parts.append(_joint(f"{p}base_link-base_link_inertia", "fixed", p + "base_link",
                        p + "base_link_inertia", rpy=(0, 0, math.pi)))
    parts.append(_link(p + "base_link_inertia", ur5e.LINK_MASSES["base_link_inertia"],
                       ARM_SHAPES["base_link_inertia"]))
    links = ["base_link_inertia", "shoulder_link", "upper_arm_link", "forearm_link",
             "wrist_1_link", "wrist_2_link", "wrist_3_link"]
    for i, jname in enumerate(ur5e.JOINT_NAMES):
        xyz, rpy = ur5e.JOINT_ORIGINS[jname]
        limit = (ur5e.POSITION_LOW[i], ur5e.POSITION_HIGH[i], ur5e.MAX_EFFORT[i], ur5e.MAX_VELOCITY)
        parts.append(_joint(p + jname, "revolute", p + links[i], p + links[i + 1], xyz, rpy,
                            (0, 0, 1), limit))
        parts.append(_link(p + links[i + 1], ur5e.LINK_MASSES[links[i + 1]],
                           ARM_SHAPES[links[i + 1]], "joint" if i % 2 else "arm"))
    parts.append(_joint(p + "base_link-base_fixed_joint", "fixed", p + "base_link", p + "base",
                        rpy=(0, 0, math.pi)))
    parts.append(_link(p + "base"))
    parts.append(_joint(p + "wrist_3-flange", "fixed", p + "wrist_3_link", p + "flange",
                        rpy=(0, -math.pi / 2, -math.pi / 2)))
    parts.append(_link(p + "flange"))
    parts.append(_joint(p + "flange-tool0", "fixed", p + "flange", p + "tool0",
                        rpy=(math.pi / 2, 0, math.pi / 2)))
    parts.append(_link(p + "tool0"))
    parts.append(_gripper(p, gripper))
    parts.append("</robot>\n")
    return "".join(parts)


def _gripper(p: str, g: GripperSpec) -> str:
    palm = [
        ("cylinder", (g.mount_radius, g.mount_length), (0, 0, g.mount_length / 2), (0, 0, 0)),
        ("box", (g.palm_span, g.palm_depth, g.palm_length - g.mount_length),
         (0, 0, g.mount_length + (g.palm_length - g.mount_length) / 2), (0, 0, 0)),
    ]
    out = _joint(p + "gripper_mount_joint", "fixed", p + "tool0", p + "gripper_base_link")
    out += _link(p + "gripper_base_link", g.palm_mass, palm, "gripper")
    limit = (0.0, g.stroke / 2, g.finger_effort, g.finger_velocity)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pad = [("box", (g.pad_thickness, g.pad_width, g.finger_length),
                (sign * g.pad_thickness / 2, 0, g.finger_length / 2), (0, 0, 0))]
        out += _joint(f"{p}finger_{side}_joint", "prismatic", p + "gripper_base_link",
                      f"{p}finger_{side}_link", (sign * g.stroke / 2, 0, g.palm_length),
                      axis=(-sign, 0, 0), limit=limit)
        out += _link(f"{p}finger_{side}_link", g.finger_mass, pad, "gripper")
    out += _joint(p + "tcp_joint", "fixed", p + "gripper_base_link", p + "tcp",
                  (0, 0, g.tcp_offset))
    out += _link(p + "tcp")
    return out


def write_urdfs(out_dir: Path | None = None, gripper: GripperSpec = DEFAULT_GRIPPER) -> list[Path]:
    out_dir = Path(out_dir) if out_dir else sim_dir() / "urdf"
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for arm in ur5e.ARMS:
        path = out_dir / f"{arm}_ur5e.urdf"
        path.write_text(ur5e_urdf(ur5e.arm_prefix(arm), gripper))
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_urdfs():
        print(written)
