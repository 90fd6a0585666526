"""The arm node in lockstep (`lockstep:=true`, nodes/lockstep.py) over real DDS: the simulation
stands still until asked, steps exactly as asked, applies the requester's commands before it
steps, and the sensor noise of a still scene does not change from frame to frame."""
import sys
import threading
import time

import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data
from ros_harness import RosClient, RosProcesses
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray

from crog_ros.nodes.common import COMMAND_QOS
from crog_ros.nodes.lockstep import DEMO, StepClient
from crog_ros.robot import ur5e
from crog_ros.sim.world import TIME_STEP

LEFT = ur5e.joint_names(ur5e.arm_prefix("left"))


@pytest.fixture(scope="module")
def lockstep():
    procs = RosProcesses()
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", "lockstep:=true",
                 "-p", "initial_scene_seed:=3", "-p", "initial_scene_objects:=5"])
    client = RosClient(procs.domain_id)
    stepper = StepClient(client.node, DEMO)
    joints = client.collect(JointState, "/joint_states", qos_profile_sensor_data)
    depth = client.collect(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
    cmd = client.node.create_publisher(Float64MultiArray,
                                       "/left/forward_position_controller/commands", COMMAND_QOS)
    client.spin_until(lambda: joints and stepper.ready() and cmd.get_subscription_count() > 0,
                      90, "the lockstep arm node")
    spin = threading.Thread(target=client.executor.spin, daemon=True)
    spin.start()
    try:
        yield stepper, cmd, depth
    finally:
        client.executor.shutdown()
        client.close()
        procs.close()


def test_the_simulation_moves_only_as_asked_and_after_the_commands_sent(lockstep):
    stepper, cmd, depth = lockstep
    start = stepper.step(0)
    time.sleep(1.0)
    assert stepper.step(0).time == start.time  # paused while nobody asks
    moved = stepper.step(24)
    assert moved.time == pytest.approx(start.time + 24 * TIME_STEP, abs=1e-9)
    # two frames of the still scene (5 Hz camera: one per 48 steps): the same noise, so the
    # same image but where the settled objects still creep by a fraction of a millimetre
    first = stepper.step(48).last_frame
    second = stepper.step(48).last_frame
    assert second > first > start.time
    deadline = time.monotonic() + 20
    while {first, second} - {m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                             for m in list(depth)} and time.monotonic() < deadline:
        time.sleep(0.05)
    frames = {round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 6): bytes(m.data)
              for m in list(depth)}
    a, b = (np.frombuffer(frames[round(t, 6)], np.float32) for t in (first, second))
    assert np.mean(a == b) > 0.999
    # ten setpoints 0.01 rad apart, then a step request: all ten are applied before it steps
    q0 = stepper.step(0).joints(LEFT)
    for k in range(1, 11):
        cmd.publish(Float64MultiArray(data=list(q0 + np.r_[0.01 * k, np.zeros(5)])))
    stepper.sent[("left", "setpoints")] += 10
    after = stepper.step(60).joints(LEFT)
    np.testing.assert_allclose(after, q0 + np.r_[0.1, np.zeros(5)], atol=2e-3)
