"""The whole pick-and-place of one arm, planned up front: every waypoint's IK, every Ruckig
segment and the limit checks of the final stream. The robot never starts a plan that could
fail halfway; a failure is a PlanningError with the reason.
"""
import math
import time
from dataclasses import dataclass, field

import numpy as np

from crog_ros.camera import invert_transform
from crog_ros.robot import ur5e
from crog_ros.robot.grasp_check import GraspCheckConfig
from crog_ros.robot.grasp_pose import GraspPose3D, GripperGeometry, fold_yaw, top_down_pose
from crog_ros.robot.kinematics import ArmKinematics
from crog_ros.robot.target_mask import MaskCompletionConfig
from crog_ros.robot.trajectory import (
    JointLimits,
    Segment,
    TrajectoryError,
    check_stream,
    plan_segment,
)

__all__ = ["GripperGeometry", "PickPlaceConfig", "PickPlacePlan", "PlanStep", "PlanningError",
           "arm_body_points", "choose_arm", "plan_pick_place", "plan_retreat"]


class PlanningError(RuntimeError):
    """No valid plan; the message is the reason (reported as the task's failure)."""


def _container_height() -> float:
    return float(ur5e.load_cell()["container"]["inner_size"][2])


def _container_inner() -> tuple[float, float]:
    x, y, _ = ur5e.load_cell()["container"]["inner_size"]
    return float(x), float(y)


def _container_wall() -> float:
    return float(ur5e.load_cell()["container"].get("wall", 0.0))


@dataclass
class PickPlaceConfig:
    approach_height: float = 0.10  # pre-grasp tcp above the grasp [m]
    lift_height: float = 0.20  # lift tcp above the grasp [m]
    place_clearance: float = 0.05  # held object's bottom above the container rim [m]
    container_height: float = field(default_factory=_container_height)
    container_inner: tuple = field(default_factory=_container_inner)  # inner x, y [m]
    container_wall: float = field(default_factory=_container_wall)  # floor thickness [m]
    home: np.ndarray = field(default_factory=lambda: ur5e.HOME.copy())
    limits: JointLimits = field(default_factory=JointLimits)
    dt: float = 1.0 / ur5e.CONTROL_RATE_HZ
    speed_scaling: float = 1.0
    cartesian_speed_scaling: float = 0.3  # descend and lift, relative to speed_scaling
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    close_time: float = 0.8  # s to wait after the close command
    open_time: float = 0.5  # s to wait after the release command
    max_deviation: float = 0.005  # m, tool off the straight descent/lift line
    max_subdivisions: int = 3  # halvings of a descent/lift that is not straight enough
    min_link_height: float = 0.05  # forearm and wrist origins above the table [m]
    table_z: float = 0.0
    branch_jump: float = 1.0  # rad; a farther answer for a Cartesian step is re-seeded
    base_poses: dict = field(default_factory=ur5e.load_base_poses)  # arm -> T_world_base
    containers: dict = field(default_factory=ur5e.load_container_positions)  # arm -> xyz
    check: GraspCheckConfig = field(default_factory=GraspCheckConfig)  # 3D grasp check
    # a mask that gives no feasible grasp: completed from the depth image, checked again
    mask_completion: MaskCompletionConfig = field(default_factory=MaskCompletionConfig)
    scene_clearance: float = 0.03  # gripper / held object above anything on the table [m]
    gripper_radius: float = 0.07  # what the gripper (and its load) sweeps around the tcp [m]
    arm_clearance: float = 0.15  # link origins of two arms this far apart (2 link radii + 3 cm) [m]


@dataclass
class PlanStep:
    name: str
    segment: Segment | None = None  # joint motion, streamed at segment.dt
    gripper_opening: float | None = None  # gripper command [m] (0 = close with force limit)
    dwell: float = 0.0  # s to hold after the gripper command
    verify_holding: bool = False  # check the fingers stopped on the object after this step


@dataclass
class PickPlacePlan:
    arm: str
    steps: list[PlanStep]
    waypoints: dict  # name -> joints (6,)
    poses: dict  # name -> world tcp pose (4x4)
    yaw: float  # world yaw of the finger axis used
    planning_time: float  # s
    approach_height: float = PickPlaceConfig.approach_height  # pre-grasp above the grasp [m]

    @property
    def segments(self) -> list[Segment]:
        return [s.segment for s in self.steps if s.segment is not None]

    @property
    def duration(self) -> float:
        return sum(s.segment.times[-1] if s.segment else s.dwell for s in self.steps)

    @property
    def joint_motion(self) -> float:
        """Summed absolute joint travel [rad], the cost used to pick an arm."""
        return float(sum(np.abs(np.diff(s.positions, axis=0)).sum() for s in self.segments))

    def stream(self) -> np.ndarray:
        """All setpoints in order at the control period, dwells held in place (for checks)."""
        out = []
        for step in self.steps:
            if step.segment is not None:
                out.append(step.segment.positions[1:])
            elif out and step.dwell > 0:
                out.append(np.repeat(out[-1][-1:], math.ceil(step.dwell / self._dt()), axis=0))
        return np.vstack(out)

    def _dt(self) -> float:
        return self.segments[0].dt


def _reversed(seg: Segment, name: str) -> Segment:
    return Segment(seg.times.copy(), seg.positions[::-1].copy(), -seg.velocities[::-1],
                   seg.accelerations[::-1].copy(), seg.duration, seg.dt, name)


def _tz(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _natural_yaw(kin: ArmKinematics, home, T_world_base, target_xy) -> float:
    """World yaw the finger axis would have if the arm only panned from home to the target,
    so folding the grasp yaw near it keeps wrist_3 within a quarter turn."""
    T_h = kin.fk(home)
    R_wb = T_world_base[:3, :3]
    x_w = R_wb @ T_h[:3, 0]
    p_b = invert_transform(T_world_base) @ np.array([*target_xy, 0.0, 1.0])
    pan = math.atan2(p_b[1], p_b[0]) - math.atan2(T_h[1, 3], T_h[0, 3])
    return math.atan2(x_w[1], x_w[0]) + pan


class _Planner:
    """One planning run: shared state of a plan_pick_place call."""

    def __init__(self, kin: ArmKinematics, T_world_base, config: PickPlaceConfig):
        self.kin, self.cfg = kin, config
        self.T_wb = np.asarray(T_world_base, float)
        self.T_bw = invert_transform(self.T_wb)
        self.T_tcp_tool0 = _tz(-config.gripper.tcp_offset)
        self.height_links = [kin.prefix + n for n in ("forearm_link", "wrist_1_link",
                                                       "wrist_2_link", "wrist_3_link", "tool0")]
        self.base_z = np.asarray(T_world_base, float)[2, 3]

    def tool0_target(self, T_world_tcp) -> np.ndarray:
        return self.T_bw @ T_world_tcp @ self.T_tcp_tool0

    def check_heights(self, qs: np.ndarray, what: str) -> None:
        """Forearm, wrist and tool0 origins stay above the table (world z; bases are level)."""
        z = self.kin.frame_positions(qs, self.height_links)[..., 2] + self.base_z
        low = z.min()
        if low < self.cfg.table_z + self.cfg.min_link_height:
            raise PlanningError(f"{what}: the arm would come within {low - self.cfg.table_z:.3f} m "
                                f"of the table")

    def check_motion(self, steps, scene=None, hang: float = 0.0, others=None) -> None:
        """Every 8th setpoint of every segment, in one batched FK: on the free moves (approach,
        transfer, retreat) the links stay above the table and the tcp (with the held object
        hanging `hang` below it on the transfer) `scene_clearance` above whatever the height
        map shows within `gripper_radius` (the target itself is no obstacle); on every move the
        link origins stay `arm_clearance` from the other arms' (`others`, world points)."""
        parts = [(s.name, s.segment.positions[::8]) for s in steps if s.segment is not None]
        qs = np.vstack([q for _, q in parts])
        links = self.kin.frame_positions(qs, self.height_links)  # base frame
        T = self.T_wb @ self.kin.fk(qs)
        tcp = T[:, :3, 3] + self.cfg.gripper.tcp_offset * T[:, :3, 2]
        links_w = links @ self.T_wb[:3, :3].T + self.T_wb[:3, 3]
        k = 0
        for name, q in parts:
            sl = slice(k, k + len(q))
            k += len(q)
            if name in ("approach", "transfer", "retreat"):
                low = links_w[sl, :, 2].min()
                if low < self.cfg.table_z + self.cfg.min_link_height:
                    raise PlanningError(f"{name}: the arm would come within "
                                        f"{low - self.cfg.table_z:.3f} m of the table")
                if scene is not None:
                    self._clear_of_scene(tcp[sl], name, scene,
                                         hang if name == "transfer" else 0.0)
            if others is not None and len(others):
                d = np.linalg.norm(links_w[sl].reshape(-1, 1, 3) - others[None], axis=2).min()
                if d < self.cfg.arm_clearance:
                    raise PlanningError(f"{name}: the arm would come within {d:.2f} m of the "
                                        f"other arm")

    def _clear_of_scene(self, tcp: np.ndarray, what: str, scene, hang: float) -> None:
        r = self.cfg.gripper_radius
        g = np.arange(-r, r + 1e-9, scene.cell)
        disc = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        disc = disc[np.linalg.norm(disc, axis=1) <= r]
        over = tcp[scene.covers(tcp[:, :2])]
        if len(over) == 0:
            return
        pts = over[:, None, :2] + disc[None]
        h = scene.height_at(pts)
        h = np.where(np.isfinite(scene.target_at(pts)), scene.table_z, h).max(axis=1)
        gap = over[:, 2] - hang - h
        i = int(np.argmin(gap))
        if gap[i] < self.cfg.scene_clearance:
            load = "held object" if hang > 0 else "gripper"
            raise PlanningError(f"{what}: the {load} would pass {gap[i] * 1e3:.0f} mm above "
                                f"something {h[i] - self.cfg.table_z:.3f} m tall at "
                                f"({over[i, 0]:+.2f}, {over[i, 1]:+.2f})")

    def link_points(self, q) -> np.ndarray:
        """World origins of this arm's forearm, wrist and tool links at q (for other arms)."""
        pts = self.kin.frame_positions(np.asarray(q, float), self.height_links)[0]
        return pts @ self.T_wb[:3, :3].T + self.T_wb[:3, 3]

    def segment(self, qa, qb, name, scaling, phase=False) -> Segment:
        try:
            return plan_segment(qa, qb, self.cfg.limits, self.cfg.dt, scaling, name, phase)
        except TrajectoryError as err:
            raise PlanningError(f"{name}: {err}") from err

    def solve(self, cand, target, reference, name, jump_check) -> np.ndarray:
        r = self.kin.select(cand, reference, target)
        if not r.converged or (jump_check and np.abs(r.q - reference).max() > self.cfg.branch_jump):
            r2 = self.kin.ik(target, reference)  # re-seed from the previous waypoint
            if r2.converged and (not r.converged or np.linalg.norm(r2.q - reference)
                                 < np.linalg.norm(r.q - reference)):
                r = r2
        if not r.converged:
            raise PlanningError(f"{name}: {r.reason}")
        return r.q

    def straight(self, qa, qb, Ta, Tb, name, scaling, depth=0) -> list[Segment]:
        """Phase-synchronised segment(s) whose tool path stays within max_deviation of the
        straight line Ta -> Tb; halves it with an IK midpoint when it does not."""
        seg = self.segment(qa, qb, name, scaling, phase=True)
        pts = self.kin.fk(seg.positions[::4])[:, :3, 3]
        a, b = Ta[:3, 3], Tb[:3, 3]
        ab = b - a
        t = np.clip((pts - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
        dev = np.linalg.norm(pts - (a + t[:, None] * ab), axis=1).max()
        if dev <= self.cfg.max_deviation:
            return [seg]
        if depth >= self.cfg.max_subdivisions:
            raise PlanningError(f"{name}: tool leaves the straight line by {dev * 1000:.1f} mm")
        Tm = Ta.copy()
        Tm[:3, 3] = (a + b) / 2
        qm = self.solve(np.empty((0, 6)), Tm, qa, name, jump_check=True)
        return (self.straight(qa, qm, Ta, Tm, name, scaling, depth + 1)
                + self.straight(qm, qb, Tm, Tb, name, scaling, depth + 1))


def plan_pick_place(kin: ArmKinematics, q_current, grasp: GraspPose3D, container_xyz,
                    T_world_base, config: PickPlaceConfig | None = None, arm: str = "",
                    scene=None, others: np.ndarray | None = None) -> PickPlacePlan:
    """home/current -> pre-grasp -> straight down -> close -> straight up -> over the container
    -> open -> home, all IK solved and all segments checked before returning.

    ``scene`` (a grasp_check.HeightMap of the view): the lift goes high enough for the held
    object to clear every neighbour before the arm moves sideways, and approach, transfer and
    retreat are checked against it. ``others``: world points of the other arms' links, which
    no link of this one may come near."""
    t0 = time.perf_counter()
    cfg = config or PickPlaceConfig()
    q_current = np.asarray(q_current, float)
    if q_current.shape != (6,) or not np.all(np.isfinite(q_current)):
        raise PlanningError(f"current joint state is invalid: {q_current.tolist()}")
    if np.any(q_current < cfg.limits.position_low) or np.any(q_current > cfg.limits.position_high):
        raise PlanningError("current joint state is outside the joint limits")
    P = _Planner(kin, T_world_base, cfg)
    pos = np.asarray(grasp.position, float)
    yaw = fold_yaw(grasp.yaw, _natural_yaw(kin, cfg.home, np.asarray(T_world_base), pos[:2]))
    hang = pos[2] - cfg.table_z  # held object's bottom is this far below the tcp
    container = np.asarray(container_xyz, float)
    lift_z = pos[2] + cfg.lift_height
    if scene is not None:  # up clear of the tallest neighbour before moving sideways
        lift_z = max(lift_z, scene.obstacle_top() + cfg.scene_clearance + 0.01 + hang)
    place_z = max(lift_z, container[2] + cfg.container_height + cfg.place_clearance + hang)
    approach = cfg.approach_height
    if scene is not None:  # tall neighbours around the grasp: come down from above them
        near = scene.region_max(pos[:2], cfg.gripper_radius, exclude_target=True)
        approach = max(approach, near + cfg.scene_clearance + 0.01 - pos[2])
    poses = {
        "pregrasp": top_down_pose(pos + [0, 0, approach], yaw),
        "grasp": top_down_pose(pos, yaw),
        "lift": top_down_pose([pos[0], pos[1], lift_z], yaw),
        "place": top_down_pose([container[0], container[1], place_z], yaw),
    }
    targets = {k: P.tool0_target(T) for k, T in poses.items()}
    # All four waypoints in one IK batch from the current joints, each answer closest to the
    # previous waypoint. A place answer more than branch_jump from the lift's (another branch
    # of the arm) is solved again seeded from the lift.
    order = ("pregrasp", "grasp", "lift", "place")
    cands = dict(zip(order, kin.candidates(np.array([targets[k] for k in order]), q_current),
                     strict=True))
    q = {"current": q_current}
    ref = q_current
    for name in order:
        q[name] = ref = P.solve(cands[name], targets[name], ref, name,
                                jump_check=name != "pregrasp")
    q["home"] = np.asarray(cfg.home, float)
    P.check_heights(np.array([q[k] for k in ("pregrasp", "grasp", "lift", "place")]), "waypoints")

    s, sc = cfg.speed_scaling, cfg.speed_scaling * cfg.cartesian_speed_scaling
    op = (grasp.pregrasp_opening if math.isfinite(grasp.pregrasp_opening)
          else cfg.gripper.pregrasp_opening(grasp.opening_m))
    opening = [PlanStep("open", gripper_opening=op)]
    steps = [PlanStep("approach", P.segment(q_current, q["pregrasp"], "approach", s))]
    descend = P.straight(q["pregrasp"], q["grasp"], targets["pregrasp"], targets["grasp"],
                         "descend", sc)
    steps += [PlanStep("descend", seg) for seg in descend]
    steps.append(PlanStep("close", gripper_opening=0.0, dwell=cfg.close_time,
                          verify_holding=True))
    # Up the same checked line to the pre-grasp height (a rest-to-rest profile played backwards
    # keeps its limits), then on up to the lift height.
    steps += [PlanStep("lift", _reversed(seg, "lift")) for seg in reversed(descend)]
    up = P.straight(q["pregrasp"], q["lift"], targets["pregrasp"], targets["lift"], "lift", sc)
    steps += [PlanStep("lift", seg) for seg in up]
    steps.append(PlanStep("transfer", P.segment(q["lift"], q["place"], "transfer", s)))
    steps.append(PlanStep("release", gripper_opening=cfg.gripper.stroke, dwell=cfg.open_time))
    steps.append(PlanStep("retreat", P.segment(q["place"], q["home"], "retreat", s)))
    try:
        P.check_motion(opening + steps, scene, hang, others)
        steps = opening + steps
    except PlanningError as err:
        if scene is None or not str(err).startswith("approach:"):
            raise
        # the direct move passes low over the clutter: straight up to the lift height (above
        # everything in view) first, across to the lift pose above the grasp, then straight
        # down the lift's line
        T0 = kin.fk(q_current)
        T_w = P.T_wb @ T0
        rise = lift_z - (T_w[2, 3] + cfg.gripper.tcp_offset * T_w[2, 2])
        q_up, via = q_current, []
        if rise > 0:
            T_up = T0.copy()
            T_up[:3, 3] += P.T_bw[:3, :3] @ np.array([0.0, 0.0, rise])
            q_up = P.solve(np.empty((0, 6)), T_up, q_current, "approach", jump_check=True)
            via += [PlanStep("approach", seg)
                    for seg in P.straight(q_current, q_up, T0, T_up, "approach", sc)]
        via.append(PlanStep("approach", P.segment(q_up, q["lift"], "approach", s)))
        via += [PlanStep("approach", _reversed(seg, "approach")) for seg in reversed(up)]
        steps = opening + via + steps[1:]
        P.check_motion(steps, scene, hang, others)

    plan = PickPlacePlan(arm, steps, q, poses, yaw, 0.0, approach)
    violations = check_stream(plan.stream(), cfg.dt, cfg.limits, start=q_current)
    if violations:
        raise PlanningError(f"plan breaks a limit: {violations[0]}")
    plan.planning_time = time.perf_counter() - t0
    return plan


def plan_retreat(kin: ArmKinematics, q_current, T_world_base,
                 config: PickPlaceConfig | None = None, up: float | None = None
                 ) -> list[PlanStep]:
    """Recovery after a failed grasp: open, straight up by `up` (default the approach
    height: the plan's, which clears the neighbours it came down between), home."""
    cfg = config or PickPlaceConfig()
    P = _Planner(kin, T_world_base, cfg)
    q0 = np.asarray(q_current, float)
    T0 = kin.fk(q0)
    T_up = T0.copy()
    T_up[:3, 3] += P.T_bw[:3, :3] @ np.array([0.0, 0.0, cfg.approach_height if up is None
                                              else up])
    q_up = P.solve(np.empty((0, 6)), T_up, q0, "retreat", jump_check=True)
    sc = cfg.speed_scaling * cfg.cartesian_speed_scaling
    steps = [PlanStep("release", gripper_opening=cfg.gripper.stroke, dwell=cfg.open_time)]
    steps += [PlanStep("retreat", seg) for seg in P.straight(q0, q_up, T0, T_up, "retreat", sc)]
    steps.append(PlanStep("retreat", P.segment(q_up, cfg.home, "retreat", cfg.speed_scaling)))
    return steps


BODY_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
              "wrist_2_link", "wrist_3_link", "tool0")


def arm_body_points(kin: ArmKinematics, q, T_world_base, tcp_offset: float,
                    spacing: float = 0.03) -> np.ndarray:
    """World points every `spacing` along an arm's link chain at q, gripper (to the tcp)
    included: where the arm's own surface is, for leaving it out of the depth."""
    pts = kin.frame_positions(np.asarray(q, float), [kin.prefix + n for n in BODY_LINKS])[0]
    T = np.asarray(T_world_base, float)
    pts = pts @ T[:3, :3].T + T[:3, 3]
    z_tool = (T @ kin.fk(np.asarray(q, float)))[:3, 2]
    chain = np.vstack([pts, pts[-1] + tcp_offset * z_tool])
    out = [chain[:1]]
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def choose_arm(kins: dict, q_currents: dict, grasp: GraspPose3D,
               config: PickPlaceConfig | None = None, arms=None, scene=None) -> PickPlacePlan:
    """Auto mode: plan every candidate arm, keep the feasible plan with the least joint travel.
    Every arm in `kins` other than the planned one is an obstacle where it is now."""
    cfg = config or PickPlaceConfig()
    plans, reasons = [], []
    links = {a: _Planner(kins[a], cfg.base_poses[a], cfg).link_points(q_currents[a])
             for a in kins if a in q_currents and a in cfg.base_poses}
    for arm in arms or list(kins):
        others = [p for a, p in links.items() if a != arm]
        try:
            plans.append(plan_pick_place(kins[arm], q_currents[arm], grasp, cfg.containers[arm],
                                         cfg.base_poses[arm], cfg, arm, scene=scene,
                                         others=np.vstack(others) if others else None))
        except PlanningError as err:
            reasons.append(f"{arm}: {err}")
    if not plans:
        raise PlanningError("no arm can do it (" + "; ".join(reasons) + ")")
    return min(plans, key=lambda p: p.joint_motion)
