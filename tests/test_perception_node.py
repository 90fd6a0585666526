"""The perception node as a separate process over real DDS, on a generated scene.

The test process plays the camera (RGB-D + camera_info rendered from a seeded scene) and the
user (an instruction from the expression engine); it checks the mask against the scene's ground
truth and that the best grasp lies on the target, and that every bad input gets a FAILED status
with a reason.
"""
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import qos_profile_sensor_data
from ros_harness import RosClient, RosProcesses
from scenes import render_scenes
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header, String

from crog_msgs.msg import ReferringGrasp, TaskStatus
from crog_ros import models_dir
from crog_ros.data.expressions import generate_expression
from crog_ros.data.phrasing import TRAINING  # as the shipped model was trained
from crog_ros.metrics import mask_iou
from crog_ros.model.backends import DEFAULT_BACKEND
from crog_ros.nodes.common import EVENT_QOS, RELIABLE_QOS
from crog_ros.nodes.convert import camera_info_msg, image_msg

CHECKPOINT = models_dir() / "crog_cpu_default.pt"
pytestmark = pytest.mark.skipif(not CHECKPOINT.exists(), reason="default model not trained yet")


class Camera:
    """Publishes one frame (colour, depth, info with one stamp) from the test process."""

    def __init__(self, client):
        self.c = client
        self.rgb = client.node.create_publisher(Image, "/camera/color/image_raw",
                                                qos_profile_sensor_data)
        self.depth = client.node.create_publisher(Image, "/camera/depth/image_raw",
                                                  qos_profile_sensor_data)
        self.info = client.node.create_publisher(CameraInfo, "/camera/color/camera_info",
                                                 qos_profile_sensor_data)

    def publish(self, rgb=None, depth=None, camera=None, stamp=None, rgb_encoding="rgb8",
                repeat=3):
        header = Header(frame_id="camera_color_optical_frame",
                        stamp=stamp or self.c.node.get_clock().now().to_msg())
        for _ in range(repeat):
            if rgb is not None:
                self.rgb.publish(image_msg(rgb, rgb_encoding, header))
            if depth is not None:
                self.depth.publish(image_msg(depth.astype(np.float32), "32FC1", header))
            if camera is not None:
                self.info.publish(camera_info_msg(camera, header))
            self.c.spin_for(0.05)
        # the instruction topic is reliable and may overtake best-effort frames in flight
        self.c.spin_for(0.4)
        return header


@pytest.fixture(scope="module")
def perception():
    procs = RosProcesses()
    # frames published here can wait behind this process's own rendering and predictions on a
    # 2-core machine; the stale-frame case below uses a stamp decades old
    node = procs.start([f"{sys.prefix}/bin/perception", "--ros-args", "-p",
                        "max_frame_age:=10.0"])
    c = RosClient(procs.domain_id)
    c.status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
    c.grasps = c.collect(ReferringGrasp, "/crog/grasps", EVENT_QOS)
    c.masks = c.collect(Image, "/crog/mask", RELIABLE_QOS)
    c.overlays = c.collect(Image, "/crog/overlay", RELIABLE_QOS)
    c.timing = c.collect(DiagnosticStatus, "/crog/perception_timing", EVENT_QOS)
    c.instr = c.node.create_publisher(String, "/instruction", RELIABLE_QOS)
    c.camera = Camera(c)
    pubs = [c.instr, c.camera.rgb, c.camera.depth, c.camera.info]
    c.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), 120,
                 "perception subscribed to every input")
    c.spin_for(1.0)  # discovery is not symmetric: let the node's readers match us too
    c.log = lambda: procs.log(node)
    yield c
    c.close()
    procs.close()


def ask(c, text, timeout=60):
    """Send an instruction; return (status list of that request, terminal status)."""
    n_before = len(c.status)
    c.instr.publish(String(data=text))

    def terminal():
        mine = [s for s in c.status[n_before:] if s.instruction == text]
        if mine and mine[-1].phase in (TaskStatus.PERCEIVED, TaskStatus.FAILED):
            return mine
        return None
    mine = c.spin_until(terminal, timeout, f"an answer to '{text[:40]}'")
    return mine, mine[-1]


def test_bad_inputs_each_fail_with_a_reason(perception):
    c = perception
    _, final = ask(c, "pick the red mug")  # nothing published yet
    assert final.phase == TaskStatus.FAILED and "camera_info" in final.reason
    rgb = np.zeros((480, 640, 3), np.uint8)
    cam = render_scenes([0])[0][2]
    c.camera.publish(camera=cam)
    _, final = ask(c, "pick the red mug")
    assert final.phase == TaskStatus.FAILED and "no colour frame" in final.reason, final.reason
    c.camera.publish(rgb=rgb[..., 0].copy(), rgb_encoding="mono8", camera=cam)
    _, final = ask(c, "pick the red mug")
    assert "unsupported colour encoding 'mono8'" in final.reason, final.reason
    old = Header().stamp
    old.sec = 1
    c.camera.publish(rgb=rgb, depth=np.ones((480, 640), np.float32), camera=cam, stamp=old)
    _, final = ask(c, "pick the red mug")
    assert final.phase == TaskStatus.FAILED and "old" in final.reason, final.reason
    c.camera.publish(rgb=rgb, depth=np.ones((240, 320), np.float32), camera=cam)
    _, final = ask(c, "pick the red mug")
    assert final.phase == TaskStatus.FAILED and "does not match" in final.reason, final.reason
    for text in ("", "   \t "):
        mine, final = ask(c, text)
        assert [s.phase for s in mine] == [TaskStatus.RECEIVED, TaskStatus.FAILED]
        assert "empty" in final.reason


def test_mask_and_grasp_on_the_target_of_a_generated_scene(perception):
    from crog_ros.model.predictor import Predictor

    c = perception
    offline = Predictor.load()  # the same model in this process: what the node must publish
    rng = np.random.default_rng(0)
    ious, on_target = [], []
    for rgb, depth, cam, seg, graph in render_scenes([101, 102, 103]):
        expr = generate_expression(graph, family="name", rng=rng, carriers=TRAINING)
        header = c.camera.publish(rgb=rgb, depth=depth, camera=cam)
        n_grasps, n_masks = len(c.grasps), len(c.masks)
        mine, final = ask(c, expr.text)
        assert final.phase == TaskStatus.PERCEIVED, final.reason
        c.spin_until(lambda n=n_grasps, m=n_masks: len(c.grasps) > n and len(c.masks) > m, 10,
                     "grasps and mask")
        answer, mask_msg = c.grasps[-1], c.masks[-1]
        assert answer.request_id == mine[0].request_id
        assert answer.header.stamp == header.stamp == mask_msg.header.stamp
        mask = np.frombuffer(bytes(mask_msg.data), np.uint8).reshape(480, 640) > 0
        expected = offline.predict(rgb, expr.text)
        assert mask_iou(mask, expected.mask) > 0.98  # the node transports the model's answer
        np.testing.assert_allclose([answer.grasps[0].x, answer.grasps[0].y],
                                   expected.grasps[0, :2], atol=2.0)
        target = seg == expr.target_uid
        ious.append(mask_iou(mask, target))
        g = answer.grasps[0]
        on_target.append(bool(target[int(round(g.y)), int(round(g.x))]))
        assert 0.0 <= answer.grounding_score <= 1.0 and answer.mask_area == int(mask.sum())
    # Bars of the shipped model (test-split mIoU 74, name expressions 80; models/README.md). On
    # these three scenes it reaches IoU 0.92 / 0.92 / 0.95 with every top grasp on the target;
    # the bars leave room for a retrained model, not for one that ignores the text.
    assert min(ious) > 0.3 and np.mean(ious) >= 0.6, ious
    assert sum(on_target) >= 2, on_target
    c.spin_until(lambda: len(c.overlays) >= 3, 10, "one overlay per answer")
    # every answer's stage timings, by request id; the answer-path stages add up to its
    # total (receipt -> /crog/grasps out) but for a few untimed statements between them
    answered = {g.request_id for g in c.grasps}
    c.spin_until(lambda: answered <= {t.message for t in c.timing}, 10, "timings")
    for t in c.timing:
        if t.message not in answered:
            continue
        v = {kv.key: kv.value for kv in t.values}
        stages = {k: float(x) for k, x in v.items() if k.endswith("_ms")
                  and not k.startswith("after_") and k != "total_ms"}
        assert set(stages) == {f"{s}_ms" for s in ("queue", "sync", "conversion", "names",
                                                     "preprocess", "forward", "selector",
                                                     "decode", "message_build", "publish")
                               }, stages
        total = float(v["total_ms"])
        assert min(stages.values()) >= 0 and stages["forward_ms"] > 0
        assert 0.5 * total <= sum(stages.values()) <= total + 0.01, (stages, total)
        assert float(v["answered_monotonic"]) - float(v["received_monotonic"]) == \
            pytest.approx(total / 1e3, abs=1e-5)
        assert {"after_mask_ms", "after_status_ms"} <= set(v) and v["backend"] == DEFAULT_BACKEND


def test_over_long_or_objectless_instruction_is_refused_with_a_reason(perception):
    c = perception
    rgb, depth, cam, _, _ = render_scenes([104])[0]
    c.camera.publish(rgb=rgb, depth=depth, camera=cam)
    for text, reason in (("pick the red apple " + "that is close to the others " * 20,
                          "too long"), ("hello there, how are you", "no known object word")):
        mine, final = ask(c, text)
        assert final.phase == TaskStatus.FAILED and reason in final.reason, final.reason


def test_a_name_the_model_never_learned_is_read_as_its_own_and_logged(perception):
    """"torchlight" is no word of the training vocabulary; the node reads it as the catalog's
    "torch" (model/names.py), finds the flashlight and says so in its log."""
    c = perception
    rgb, depth, cam, seg, graph = render_scenes([310], instances=("flashlight_1",))[0]
    (torch_light,) = [n for n in graph.referable if n.category == "flashlight"]
    c.camera.publish(rgb=rgb, depth=depth, camera=cam)
    n_masks = len(c.masks)
    _, final = ask(c, "hand me the torchlight, please")
    assert final.phase == TaskStatus.PERCEIVED, final.reason
    c.spin_until(lambda: len(c.masks) > n_masks, 10, "the mask")
    mask = np.frombuffer(bytes(c.masks[-1].data), np.uint8).reshape(480, 640) > 0
    assert mask_iou(mask, seg == torch_light.uid) >= 0.5
    c.spin_until(lambda: "read 'torchlight' as 'torch'" in c.log(), 10, "the log line")


def test_a_file_that_is_not_a_checkpoint_stops_the_node_with_one_line(tmp_path, ros):
    bad = tmp_path / "model.pt"
    bad.write_text("this is not a checkpoint")
    proc = ros.start([f"{sys.prefix}/bin/perception", "--ros-args", "-p", f"checkpoint:={bad}"],
                     log=False)
    rc, out, err = ros.wait(proc, timeout=120)
    assert rc == 1
    assert "cannot start" in err and str(bad) in err
    assert "Traceback" not in err


def test_an_unknown_backend_is_a_startup_error_naming_the_choices():
    """In this process (no model is loaded: the name is checked first); run_node turns a
    StartupError into the one-line exit of the checkpoint test above."""
    import rclpy
    from rclpy.parameter import Parameter

    from crog_ros.nodes.common import StartupError
    from crog_ros.nodes.perception import PerceptionNode

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(StartupError, match="parameter backend: unknown backend 'tensorrt': "
                                               "choose one of torch, onnxruntime, openvino"):
            PerceptionNode(context=context,
                           parameter_overrides=[Parameter("backend", value="tensorrt")])
    finally:
        context.try_shutdown()


def test_ground_service_answers_like_the_topic_and_publishes_nothing(perception):
    """/crog/ground: the same predict path as /instruction, the answer only in the response."""
    from crog_msgs.srv import Ground

    c = perception
    rgb, depth, cam, _, graph = render_scenes([105])[0]
    expr = generate_expression(graph, family="name", rng=np.random.default_rng(5),
                               carriers=TRAINING)
    header = c.camera.publish(rgb=rgb, depth=depth, camera=cam)
    n_grasps, n_masks, n_status = len(c.grasps), len(c.masks), len(c.status)
    res = c.call(Ground, "/crog/ground", Ground.Request(instruction=expr.text), timeout=60)
    assert res.success, res.reason
    assert res.grasp.header.stamp == header.stamp == res.mask.header.stamp
    assert res.mask.encoding == "mono8" and (res.mask.width, res.mask.height) == (640, 480)
    mask = np.frombuffer(bytes(res.mask.data), np.uint8).reshape(480, 640) > 0
    assert res.grasp.mask_area == int(mask.sum()) > 0 and res.grasp.grasps
    c.spin_for(0.5)
    assert (len(c.grasps), len(c.masks), len(c.status)) == (n_grasps, n_masks, n_status)
    _, final = ask(c, expr.text)  # the topic's answer on the same frame
    assert final.phase == TaskStatus.PERCEIVED, final.reason
    c.spin_until(lambda: len(c.grasps) > n_grasps and len(c.masks) > n_masks, 10, "the answer")
    topic_mask = np.frombuffer(bytes(c.masks[-1].data), np.uint8).reshape(480, 640) > 0
    assert mask_iou(mask, topic_mask) > 0.99
    assert abs(c.grasps[-1].grasps[0].x - res.grasp.grasps[0].x) < 1e-6
    empty = c.call(Ground, "/crog/ground", Ground.Request(instruction="  "), timeout=30)
    assert not empty.success and "empty instruction" in empty.reason


def test_torch_inference_in_the_main_thread_answers_and_stops_on_two_sigints(ros):
    """backend torch runs inference in the main thread and spins the executor in a thread
    beside it (`inference_thread` auto). The answer must be the model's in-process one, an
    unknown `inference_thread` must stop the node at start, and Ctrl-C twice during
    service must still end the process with code 0."""
    import os
    import signal

    from crog_ros.model.predictor import Predictor

    bad = ros.start([f"{sys.prefix}/bin/perception", "--ros-args", "-p",
                     "inference_thread:=gpu"], log=False)
    rc, _, err = ros.wait(bad, timeout=120)
    assert rc == 1 and "inference_thread: 'gpu' is not one of auto, main, worker" in err, err

    node = ros.start([f"{sys.prefix}/bin/perception", "--ros-args", "-p", "backend:=torch",
                      "-p", "max_frame_age:=10.0"])
    c = RosClient(ros.domain_id, "main_thread_client")
    try:
        c.status = c.collect(TaskStatus, "/crog/status", EVENT_QOS)
        c.grasps = c.collect(ReferringGrasp, "/crog/grasps", EVENT_QOS)
        c.timing = c.collect(DiagnosticStatus, "/crog/perception_timing", EVENT_QOS)
        c.instr = c.node.create_publisher(String, "/instruction", RELIABLE_QOS)
        c.camera = Camera(c)
        c.spin_until(lambda: c.instr.get_subscription_count() > 0, 120, "perception up")
        c.spin_for(1.0)
        rgb, depth, cam, _, graph = render_scenes([106])[0]
        text = generate_expression(graph, family="name", rng=np.random.default_rng(6),
                                   carriers=TRAINING).text
        c.camera.publish(rgb=rgb, depth=depth, camera=cam)
        _, final = ask(c, text)
        assert final.phase == TaskStatus.PERCEIVED, final.reason
        c.spin_until(lambda: len(c.grasps) and len(c.timing), 10, "grasps and timings")
        expected = Predictor.load(backend="torch").predict(rgb, text)
        np.testing.assert_allclose([c.grasps[-1].grasps[0].x, c.grasps[-1].grasps[0].y],
                                   expected.grasps[0, :2], atol=2.0)
        assert {kv.key: kv.value for kv in c.timing[-1].values}["backend"] == "torch"
        c.instr.publish(String(data=text))  # Ctrl-C twice while this one may be running
        c.spin_for(0.05)
    finally:
        c.close()
    os.killpg(node.pid, signal.SIGINT)
    time.sleep(0.2)
    os.killpg(node.pid, signal.SIGINT)
    node.wait(timeout=20)
    log = ros.log(node)
    assert node.returncode == 0 and "Traceback" not in log, log
