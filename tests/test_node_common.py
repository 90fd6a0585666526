"""The pieces every node shares, without DDS: the request worker's queue, busy policy and
terminal outcomes; parameter descriptors; the message converters."""
import threading
import time

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterDescriptor

from crog_ros.nodes.common import Param, RequestWorker
from crog_ros.nodes.convert import (
    ImageError,
    grasp_msgs,
    grasps_from_msgs,
    image_msg,
    int32_from_msg,
    mask_from_msg,
    mask_msg,
    pose7_from_msg,
    pose7_msg,
    pose_stamped_msg,
)
from crog_ros.transforms import pose7_to_matrix


class Recorder:
    def __init__(self, gate: threading.Event | None = None, expected=(ValueError,), **kwargs):
        self.done, self.failed, self.gate = [], [], gate
        self.lock = threading.Lock()
        self.worker = RequestWorker("test", self.handle, self.fail, expected=expected, **kwargs)

    def handle(self, job):
        if self.gate is not None:
            self.gate.wait(5.0)
        if job == "bad":
            raise ValueError("bad input")
        if job == "bug":
            raise KeyError("oops")
        with self.lock:
            self.done.append(job)

    def fail(self, job, reason):
        with self.lock:
            self.failed.append((job, reason))

    def wait(self, n, timeout=5.0):
        deadline = time.monotonic() + timeout
        while len(self.done) + len(self.failed) < n and time.monotonic() < deadline:
            time.sleep(0.01)


def test_jobs_run_in_order_and_every_failure_has_a_reason():
    r = Recorder(queue_size=4)
    for job in ("a", "bad", "b", "bug", "c"):
        assert r.worker.submit(job)
        time.sleep(0.02)  # keep the queue below its size
    r.wait(5)
    r.worker.stop()
    assert r.done == ["a", "b", "c"]
    assert r.failed == [("bad", "bad input"), ("bug", "internal: KeyError('oops')")]


def test_busy_policy_queue_full_refuse_and_shutdown_each_end_the_request():
    gate = threading.Event()
    r = Recorder(gate=gate, queue_size=2)
    assert r.worker.submit("a")
    deadline = time.monotonic() + 5
    while not r.worker.busy and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # "a" is running, the queue is empty
    assert r.worker.submit("b") and r.worker.submit("c")
    assert not r.worker.submit("d")
    assert r.failed == [("d", "busy: queue full (2 waiting)")]
    assert r.worker.remove(lambda j: j == "c") == ["c"]
    r.worker.halt.set()
    gate.set()
    r.worker.stop()
    assert ("b", "shutting down") in r.failed and r.done == ["a"]
    assert not r.worker.submit("e") and r.failed[-1] == ("e", "shutting down")

    gate2 = threading.Event()
    refusing = Recorder(gate=gate2, queue_size=4, refuse_when_busy=True)
    refusing.worker.submit("a")
    time.sleep(0.1)
    assert not refusing.worker.submit("b")
    assert refusing.failed == [("b", "busy: another request is running")]
    gate2.set()
    refusing.worker.stop()


def test_main_thread_worker_runs_in_the_caller_and_fails_what_is_left_at_stop():
    """``in_main_thread``: no thread of its own; the loop runs where `run` is called (the
    perception node's main thread) until `stop` is set, and every job then still queued (or
    submitted after) ends with "shutting down"."""
    gate, stop = threading.Event(), threading.Event()
    seen = []
    r = Recorder(gate=gate, queue_size=4, in_main_thread=True)
    handle = r.worker._handle

    def on_caller_thread(job):
        seen.append(threading.current_thread().name)
        handle(job)
        if job == "a":  # stop while "b" and "c" wait
            stop.set()
    r.worker._handle = on_caller_thread
    assert r.worker.alive() and not r.worker.busy
    for job in ("a", "b", "c"):
        assert r.worker.submit(job)
    gate.set()
    r.worker.run(stop)  # returns once "a" is done and `stop` is seen
    assert seen == [threading.current_thread().name]
    assert r.done == ["a"]
    assert r.failed == [("b", "shutting down"), ("c", "shutting down")]
    r.worker.stop()
    assert not r.worker.alive()
    assert not r.worker.submit("d") and r.failed[-1] == ("d", "shutting down")


def test_param_descriptors_carry_description_and_range():
    d = Param(0.5, "s; older is stale", 0.0, 60.0).descriptor("timeout")
    assert isinstance(d, ParameterDescriptor) and d.description == "s; older is stale"
    (rng,) = d.floating_point_range
    assert (rng.from_value, rng.to_value) == (0.0, 60.0)
    d = Param(4, "waiting", 0, 10).descriptor("queue_size")
    assert d.integer_range[0].to_value == 10 and not d.floating_point_range
    assert not Param("auto", "which arm").descriptor("arm").integer_range
    with pytest.raises(TypeError):
        Param("x", "text", 0, 1).descriptor("bad")


def test_converters_round_trip():
    mask = np.zeros((4, 6), bool)
    mask[1:3, 2:5] = True
    msg = mask_msg(mask)
    assert msg.encoding == "mono8" and set(bytes(msg.data)) == {0, 255}
    np.testing.assert_array_equal(mask_from_msg(msg), mask)
    with pytest.raises(ImageError):
        mask_from_msg(image_msg(np.zeros((4, 6), np.float32), "32FC1"))
    seg = np.arange(24, dtype=np.int32).reshape(4, 6) - 3
    np.testing.assert_array_equal(int32_from_msg(image_msg(seg, "32SC1")), seg)
    rows = np.array([[320.5, 240.0, 40.0, 20.0, -0.5, 0.9], [10.0, 20.0, 30.0, 12.0, 1.0, 0.1]])
    np.testing.assert_allclose(grasps_from_msgs(grasp_msgs(rows)), rows)
    assert grasps_from_msgs([]).shape == (0, 6)
    T = pose7_to_matrix([0.1, -0.2, 0.3, 0.0, 0.0, 0.7071067811865476, 0.7071067811865476])
    pose = pose_stamped_msg(T, "world", msg.header.stamp)
    assert pose.header.frame_id == "world"
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (0.1, -0.2, 0.3)
    assert abs(pose.pose.orientation.z - 0.7071067811865476) < 1e-9
    p7 = (0.5, 0.25, -0.125, 0.0, 0.0, 0.6, 0.8)
    assert pose7_from_msg(pose7_msg(p7)) == p7
