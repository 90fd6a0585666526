"""The one plan executor: a PickPlacePlan's steps against a small arm interface (no rclpy).

`execute` streams every segment's setpoints on the interface's clock, waits until the arm has
settled on the segment's goal before the gripper acts, watches the finger gap from the close
through the transport (an object lost on the way is `dropped:` with the place), and turns a
descent that cannot reach its goal into a blocked grasp. After a failure mid-pick it opens and
retreats home before reporting it. After the retreat it looks into the container
(`ArmIO.container_view`, robot/place_check.py): an object not seen there is `place:`, so a
returned plan means the object is in the container. The executor node runs it over DDS
(nodes/grasp_executor.py), the pure-sim tests and benches over `sim.robot.SimArmIO` in one
process.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from crog_ros.robot.errors import TaskError
from crog_ros.robot.pick_place import PickPlaceConfig, PickPlacePlan, PlanningError, plan_retreat
from crog_ros.robot.place_check import ContainerView, PlaceCheckConfig, seen_in_container


class ArmIO(Protocol):
    """What the executor needs of one robot cell, for the arm it drives."""

    def now(self) -> float:
        """Seconds on the clock setpoints are timed by (sim time in the demo)."""

    def wait(self, seconds: float) -> None:
        """Let `seconds` pass on that clock (sleep, or step the simulation)."""

    def start_segment(self, arm: str) -> None:
        """A new segment's stream begins (for send-side timing records)."""

    def send_setpoint(self, arm: str, q: np.ndarray, due: float) -> None:
        """One joint setpoint (6,) to the arm's position stream, scheduled for clock time
        `due`; TaskError when refused."""

    def command_gripper(self, arm: str, opening: float) -> None:
        """Gripper opening [m]; 0 closes with the force limit."""

    def joint_positions(self, arm: str) -> np.ndarray:
        """The arm's measured joints (6,); TaskError when no (fresh) state is known."""

    def finger_opening(self, arm: str) -> float:
        """Measured distance between the pads [m]."""

    def stopped(self, arm: str) -> bool:
        """True while the arm is in protective stop."""

    def halted(self) -> bool:
        """True when the executor is shutting down."""

    def canceled(self) -> bool:
        """True when the running request was canceled: the arm stops where it is, opens only
        when nothing is lifted, and retreats home."""

    def container_view(self, arm: str, since: float | None, timeout: float
                       ) -> ContainerView | None:
        """A depth view into the arm's container stamped after clock time `since` (None: the
        newest one there is), waiting up to `timeout` s on the clock; None when there is none
        (no container camera, or no fresh frame in time)."""


@dataclass
class ExecutionConfig:
    goal_tolerance: float = 0.01  # rad; a segment is done when every joint is this close
    settle_timeout: float = 3.0  # s (interface clock) to reach a segment's goal
    poll_period: float = 0.002  # s between state reads while waiting
    holding_check_period: float = 0.05  # s between finger-gap checks while carrying
    place: PlaceCheckConfig = field(default_factory=PlaceCheckConfig)  # seen in the container


@dataclass
class ExecutionRecord:
    """What happened, for logs and reports."""

    setpoints: int = 0
    last_setpoint: np.ndarray | None = None
    step: str = ""  # the step being executed (the failing one after a failure)
    recovering: bool = False  # retreating home after a failure or a cancel
    lifted: bool = False  # an object may hang in the closed gripper (lifted, not released)
    recovery: str = ""  # why the retreat after a failure did not complete ("" = it did)
    placed: str = ""  # what the container view showed after the release


def _where(kin, T_world_base, q, tcp_offset: float) -> str:
    if kin is None or q is None:
        return ""
    T = np.asarray(T_world_base, float) @ kin.fk(np.asarray(q, float))
    tcp = T[:3, 3] + tcp_offset * T[:3, 2]
    return f" at ({tcp[0]:+.3f}, {tcp[1]:+.3f}, {tcp[2]:.3f}) m"


class _Run:
    def __init__(self, io: ArmIO, arm: str, config: PickPlaceConfig, exe: ExecutionConfig,
                 kin=None, T_world_base=None, record: ExecutionRecord | None = None):
        self.io, self.arm, self.cfg, self.exe = io, arm, config, exe
        self.kin, self.T_world_base = kin, T_world_base
        self.rec = record or ExecutionRecord()
        self.up: float | None = None  # how far a retreat goes straight up (the plan's approach)

    def check_holding(self, what: str) -> None:
        opening = self.io.finger_opening(self.arm)
        if opening >= self.cfg.gripper.min_holding_opening:
            return
        if what == "close":
            raise TaskError("slip", f"fingers closed on nothing ({opening * 1e3:.1f} mm)")
        if what == "lift":  # it fell back where it was: another grasp may still take it
            raise TaskError("slip", f"object slipped out during the lift ({opening * 1e3:.1f} "
                            "mm)")
        where = _where(self.kin, self.T_world_base, self.rec.last_setpoint,
                       self.cfg.gripper.tcp_offset)
        raise TaskError("dropped", f"object lost during '{what}'{where} (fingers at "
                        f"{opening * 1e3:.1f} mm)")

    def stream(self, step, carrying: bool, checked: bool) -> None:
        seg = step.segment
        t0 = self.io.now()
        next_check = t0
        self.io.start_segment(self.arm)
        for t, q in zip(seg.times, seg.positions, strict=True):
            while self.io.now() - t0 < t:
                if self.io.halted():
                    raise TaskError("arm", "executor shutting down")
                if checked and self.io.canceled():  # the last setpoint holds the arm there
                    raise TaskError("canceled", f"stopped during '{step.name}'")
                self.io.wait(min(self.exe.poll_period, t - (self.io.now() - t0)))
            self.io.send_setpoint(self.arm, q, t0 + float(t))
            self.rec.setpoints += 1
            self.rec.last_setpoint = np.asarray(q, float)
            if carrying and self.io.now() >= next_check:
                self.check_holding(step.name)
                next_check = self.io.now() + self.exe.holding_check_period

    def settle(self, q_goal, what: str) -> None:
        """Wait until the arm is at the segment's goal: streamed setpoints can arrive late (a
        loaded machine, a fast simulation), and the gripper must not act mid-motion."""
        t0 = self.io.now()
        while True:
            err = float(np.max(np.abs(self.io.joint_positions(self.arm) - q_goal)))
            if err <= self.exe.goal_tolerance:
                return
            if self.io.now() - t0 > self.exe.settle_timeout or self.io.halted():
                if what == "descend":  # the fingers landed on something: not a usable grasp
                    raise TaskError("grasp", f"descent blocked {err:.3f} rad short of the grasp "
                                    "(fingers on an object or the table)")
                raise TaskError("arm", f"{self.arm} arm did not reach the end of '{what}' "
                                f"({err:.3f} rad off after {self.exe.settle_timeout:.1f} s)")
            self.io.wait(self.exe.poll_period)

    def dwell(self, seconds: float) -> None:
        t0 = self.io.now()
        while self.io.now() - t0 < seconds and not self.io.halted():
            self.io.wait(min(self.exe.poll_period * 5, seconds))

    def steps(self, steps, checked: bool) -> None:
        closed = False  # fingers closed on the object: from here on it must stay held
        for step in steps:
            self.rec.step = step.name
            if self.io.stopped(self.arm):
                raise TaskError("arm", f"{self.arm} arm entered protective stop during "
                                f"'{step.name}'")
            if checked and self.io.canceled():
                raise TaskError("canceled", f"stopped before '{step.name}'")
            if step.name == "lift":
                self.rec.lifted = True
            carrying = checked and closed and step.gripper_opening is None
            if step.segment is not None:
                self.stream(step, carrying, checked)
                self.settle(step.segment.positions[-1], step.name)
            if step.gripper_opening is not None:
                if step.gripper_opening > 0:
                    self.rec.lifted = False
                if checked and closed and step.gripper_opening > 0:
                    self.check_holding(step.name)  # still held over the container
                self.io.command_gripper(self.arm, float(step.gripper_opening))
                self.dwell(step.dwell)
                closed = step.gripper_opening == 0.0
            if checked and step.verify_holding:
                self.check_holding(step.name)
            elif carrying:
                self.check_holding(step.name)


def execute(plan: PickPlacePlan, io: ArmIO, config: PickPlaceConfig, kin=None,
            T_world_base=None, exe: ExecutionConfig | None = None,
            record: ExecutionRecord | None = None) -> ExecutionRecord:
    """Run `plan` on `io`; raise TaskError (grasp, slip, dropped, arm, canceled) after a
    failure, once the arm has opened and retreated home (needs `kin` and `T_world_base`: the
    retreat is planned from the last setpoint sent), and `place` when the object is not seen
    in the container after the plan's retreat."""
    run = _Run(io, plan.arm, config, exe or ExecutionConfig(), kin, T_world_base, record)
    run.up = plan.approach_height
    place = run.exe.place
    # the container as it was before the pick: what is in it already does not count
    reference = io.container_view(plan.arm, None, 0.0) if place.enabled else None
    try:
        run.steps(plan.steps, checked=True)
    except TaskError:
        if kin is not None and not io.stopped(plan.arm) and not io.halted():
            run.rec.recovery = recover(run)
        raise
    if place.enabled:
        check_placed(run, reference)
    return run.rec


def check_placed(run: _Run, reference: ContainerView | None) -> None:
    """After the release and the retreat: is the object seen in the container?"""
    arm, cfg, place = run.arm, run.cfg, run.exe.place
    run.rec.step = "place check"
    run.dwell(place.settle_time)  # let it come to rest
    view = run.io.container_view(arm, run.io.now(), place.timeout)
    if view is None:
        raise TaskError("place", f"no depth view of the {arm} container within "
                        f"{place.timeout:.1f} s after the release, so the placement cannot be "
                        "confirmed (container camera missing? the executor's place_check "
                        "parameter turns the check off)")
    c = np.asarray(cfg.containers[arm], float)
    res = seen_in_container(view, c, cfg.container_inner, c[2] + cfg.container_wall, reference,
                            place)
    run.rec.placed = res.reason
    if not res.seen:
        raise TaskError("place", f"object not seen in the {arm} container after the release "
                        f"({res.reason})")


def recover(run: _Run) -> str:
    """Open, straight up, home — planned from the last setpoint the arm was given. An object
    that was lifted stays in the closed gripper (opening would drop it anywhere). Returns ""
    or why the retreat did not complete (the original failure is what gets reported)."""
    q = run.rec.last_setpoint
    if q is None:
        return ""
    failed_step = run.rec.step
    run.rec.recovering = True
    try:
        steps = plan_retreat(run.kin, q, run.T_world_base, run.cfg, run.up)
        if run.rec.lifted:
            steps = [s for s in steps if s.gripper_opening is None]
        run.steps(steps, checked=False)
        return ""
    except (PlanningError, TaskError) as err:
        return f"retreat after the failure did not complete: {err}"
    finally:
        run.rec.step = failed_step
        run.rec.recovering = False
