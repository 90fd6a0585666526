"""End to end over DDS, no network: a ground-truth grasp on a box ends with the box in a container.

arm (PyBullet) and grasp_executor run as separate processes on simulated time; the test plays
perception with the dataset annotator's ground-truth grasp (tests/gt_pick.py). Once with the
default 125 Hz setpoint stream at twice real time, and once at 500 Hz (both nodes'
`control_rate`) in real time: 1,000 setpoints per wall second is more than the Python arm node
takes on 2 loaded cores while it also renders the camera (the stream then falls seconds behind).
Both run the arm node's default, less tidy world (sensor depth with noise and holes, a new light
and table per scene); at 125 Hz its camera is also mounted off the nominal pose
(`camera_pose_seed`) and the executor gets that true pose as its camera_extrinsics, as the demo
passes it.
"""
import sys

import pytest
from gt_pick import ground_truth_pick, in_container
from ros_harness import RosClient, RosProcesses

from crog_msgs.msg import TaskStatus
from crog_ros.demo.params import node_parameters
from crog_ros.sim.world import load_world_config


@pytest.fixture(scope="module", params=[(125.0, 2.0, 4), (500.0, 1.0, -1)],
                ids=["125Hz", "500Hz"])
def system(request):
    procs = RosProcesses()
    hz, rtf, camera_seed = request.param
    rate = f"control_rate:={hz}"
    extrinsics = node_parameters(camera_pose_seed=camera_seed)["grasp_executor"].get(
        "camera_extrinsics")
    mount = [] if extrinsics is None else [
        "-p", "camera_extrinsics:=[" + ",".join(f"{v:.12f}" for v in extrinsics) + "]"]
    procs.start([f"{sys.prefix}/bin/arm", "--ros-args", "-p", f"real_time_factor:={rtf}",
                 "-p", "initial_scene_seed:=-1", "-p", rate,
                 "-p", f"camera_pose_seed:={camera_seed}"])
    procs.start([f"{sys.prefix}/bin/grasp_executor", "--ros-args", "-p", "use_sim_time:=true",
                 "-p", rate, *mount])
    client = RosClient(procs.domain_id)
    client.logs = lambda: "\n".join(procs.log(p)[-3000:] for p in procs.procs)
    client.control_rate = hz
    try:
        yield client
    finally:
        client.close()
        procs.close()


def test_ground_truth_grasp_puts_the_box_in_a_container(system):
    final, statuses, target, objects = ground_truth_pick(system, 5, "food_box", "gt-1")
    phases = [s.phase for s in statuses]
    assert phases[:2] == [TaskStatus.PLANNING, TaskStatus.EXECUTING], (phases, final.reason)
    assert final.phase == TaskStatus.SUCCEEDED, f"{final.reason}\n{system.logs()}"
    assert "seen there (" in final.reason, final.reason  # the place camera saw it land
    cell = load_world_config()
    moved = {o.uid: o for o in objects}
    assert in_container(moved[target], final.arm, cell), moved[target].pose.position
    others = [o for o in objects if o.uid != target]
    assert not any(in_container(o, a, cell) for o in others for a in ("left", "right"))


def test_a_grasp_on_bare_table_is_rejected_before_motion_and_the_next_one_is_used(system):
    """The decoy ranked first lies beside the box: the 3D check turns it down (the reason in
    the status), and the pick goes on with a ground-truth grasp in one attempt. The retry after
    a grasp that missed anyway is tested in the domain (test_task.py)."""
    if system.control_rate != 125.0:  # the check runs before any setpoint: one rate is enough
        pytest.skip("the 3D check is independent of the control rate: run at 125 Hz only")
    final, statuses, target, objects = ground_truth_pick(system, 6, "food_box", "gt-decoy",
                                                         decoy=True)
    executing = [s.reason for s in statuses if s.phase == TaskStatus.EXECUTING]
    assert len(executing) == 1 and "attempt 1" in executing[0], (executing, final.reason)
    assert "rejected (network #0: closing line misses the target" in executing[0], executing
    assert final.phase == TaskStatus.SUCCEEDED, f"{final.reason}\n{system.logs()}"
    moved = {o.uid: o for o in objects}
    assert in_container(moved[target], final.arm, load_world_config())
