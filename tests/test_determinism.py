"""A rerun of the same trial gives the same trial, decision for decision.

Tested on the executor's domain code in one process (crog_ros/demo/sim_trial.py: seeded scene,
look and sensor noise, 3D checks, planning, retries, the plan executor with its holding and
place checks, on the simulated cell), where nothing but the seed can change the outcome. The
table-cleaning demo over DDS adds the timing of three processes (which camera frame a request
is answered on, when each setpoint reaches the simulation); that is not covered here.
"""
import pytest

from crog_ros.demo.sim_trial import pick_trial
from crog_ros.robot import ur5e
from crog_ros.robot.kinematics import ArmKinematics


@pytest.fixture(scope="module")
def kins():
    return {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}


def test_two_runs_of_a_cluttered_trial_give_identical_records(kins):
    first = pick_trial(4, "cluttered", 6, target=1, kins=kins)
    for kin in kins.values():  # unrelated solves in between must not matter
        kin.ik(kin.fk(ur5e.HOME + 0.3), ur5e.HOME - 0.5)
    second = pick_trial(4, "cluttered", 6, target=1, kins=kins)
    assert first["attempts"], first
    assert first == second  # exact: same grasps, same motion, same final pose
