"""Pure logic of the table-cleaning demo (crog_ros.demo.scoring / system / images): no DDS."""
import json
import math
from collections import Counter

import numpy as np
import pytest

from crog_ros.demo import scoring as S
from crog_ros.demo.params import node_parameters, parse_param
from crog_ros.demo.system import domain_ports, ros_args

WORLD = {
    "container": {"inner_size": [0.20, 0.16, 0.08], "wall": 0.01},
    "arms": {"left": {"container_xyz": [-0.50, 0.34, 0.0]},
             "right": {"container_xyz": [0.50, 0.34, 0.0]}},
}


# ------------------------------------------------------------------ plans
def test_schedule_reproduces_the_paper_counts_over_50():
    sched = S.category_schedule(50)
    assert Counter(sched) == Counter(S.PAPER_TRIALS)
    # smooth: the most frequent columns are spread, not in blocks
    assert sched[:3] != ["Fruit"] * 3


def test_schedule_prefix_and_repeat():
    assert S.category_schedule(0) == []
    assert S.category_schedule(6) == S.category_schedule(50)[:6]
    assert S.category_schedule(53)[50:] == S.category_schedule(3)


def test_family_cycle_covers_all_families_in_6_plus_6():
    cats = [c for cats in S.PAPER_GROUPS.values() for c in cats]
    plans = S.plan_trials(["isolated", "cluttered"], 6, seed=3, catalog_categories=cats)
    assert len(plans) == 12
    for setup in ("isolated", "cluttered"):
        firsts = {p.families[0] for p in plans if p.setup == setup}
        assert firsts == set(S.FAMILIES)
    for p in plans:
        assert sorted(p.families) == sorted(S.FAMILIES)
        assert 5 <= p.num_objects <= 12
        assert 1 <= p.distractors <= p.num_objects - 1
        assert p.category in S.PAPER_GROUPS[p.group]


def test_plans_are_deterministic_and_seeded():
    cats = ["apple", "banana", "food_box", "marker"]
    a = S.plan_trials(["isolated"], 5, seed=1, catalog_categories=cats)
    b = S.plan_trials(["isolated"], 5, seed=1, catalog_categories=cats)
    c = S.plan_trials(["isolated"], 5, seed=2, catalog_categories=cats)
    assert a == b
    assert [p.seed for p in a] != [p.seed for p in c]
    # only groups the catalog has
    assert {p.group for p in a} <= {"Fruit", "Food Box", "Marker"}
    # a setup run alone gets the plans it has in the full run
    both = S.plan_trials(["isolated", "cluttered"], 5, seed=1, catalog_categories=cats)
    assert S.plan_trials(["cluttered"], 5, seed=1, catalog_categories=cats) == both[5:]
    assert S.plan_trials(["cluttered", "isolated"], 5, seed=1, catalog_categories=cats) == \
        both[5:] + both[:5]


def test_scene_attempts_start_at_the_plan_and_thin_out_the_table():
    """The demo's reset and tools/pick_sweep.py walk the same fallback scenes."""
    plan = S.TrialPlan(setup="isolated", index=0, run_index=0, seed=11, group="Fruit",
                       category="apple", num_objects=10, distractors=2, families=("name",))
    tries = list(plan.scene_attempts())
    assert tries[0] == (11, 10) and len(tries) == 5
    assert [n for _, n in tries] == [10, 8, 6, 5, 5]  # never fewer than 5, nor than 1 + distractors
    assert len({s for s, _ in tries}) == 5


def test_plan_rejects_unknown_setup_and_empty_catalog():
    with pytest.raises(ValueError, match="setup"):
        S.plan_trials(["messy"], 1, 0, ["apple"])
    with pytest.raises(ValueError, match="catalog"):
        S.plan_trials(["isolated"], 1, 0, ["stapler"])


def test_paper_group_mapping():
    assert S.paper_group("lemon") == "Fruit"
    assert S.paper_group("cereal_box") == "Cereal"
    assert S.paper_group("stapler") == "stapler"


# ------------------------------------------------------------------ containers
def test_container_boxes_from_world_yaml_numbers():
    boxes = S.container_boxes(WORLD)
    left = boxes["left"]
    assert (left.xmin, left.xmax) == pytest.approx((-0.60, -0.40))
    assert (left.ymin, left.ymax) == pytest.approx((0.26, 0.42))
    assert left.floor == pytest.approx(0.01) and left.rim == pytest.approx(0.08)


def test_container_contains_inside_footprint_below_rim():
    box = S.container_boxes(WORLD)["right"]
    assert box.contains((0.50, 0.34, 0.04), bottom_z=0.011)
    # tall object standing in the box: centre above the rim, bottom below it
    assert box.contains((0.50, 0.34, 0.095), bottom_z=0.01)
    assert not box.contains((0.50, 0.34, 0.30), bottom_z=0.25)  # above, still falling
    assert not box.contains((0.61, 0.34, 0.04), bottom_z=0.01)  # outside the footprint
    assert not box.contains((0.50, 0.34, -0.2), bottom_z=-0.25)  # under the table
    assert not box.contains((0.0, 0.0, 0.03), bottom_z=0.0)  # still on the table


def test_world_aabb_of_shapes():
    q_id = (0, 0, 0, 1)
    lo, hi = S.world_aabb((0, 0, 0.05), q_id, (0.1, 0.04, 0.1))
    assert lo == pytest.approx([-0.05, -0.02, 0.0]) and hi == pytest.approx([0.05, 0.02, 0.1])
    # box yawed by 90 degrees swaps x and y
    q_yaw = (0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    lo, hi = S.world_aabb((0, 0, 0), q_yaw, (0.1, 0.04, 0.1))
    assert hi == pytest.approx([0.02, 0.05, 0.05])
    # a cylinder lying along x: length in x, diameter in y and z
    q_roll = (0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4))
    lo, hi = S.world_aabb((0, 0, 0.02), q_roll, (0.04, 0.04, 0.15), "cylinder")
    assert hi - lo == pytest.approx([0.15, 0.04, 0.04])
    # spheres do not grow when rotated
    lo, hi = S.world_aabb((0, 0, 0), q_yaw, (0.07, 0.07, 0.07), "sphere")
    assert hi - lo == pytest.approx([0.07] * 3)


def test_placement_target_only_in_arm_container():
    boxes = S.container_boxes(WORLD)
    inside = S.PlacedObject(3, "apple_1", (0.5, 0.34, 0.045), 0.01)
    table = S.PlacedObject(4, "apple_2", (0.0, 0.0, 0.035), 0.0)
    assert S.placement([inside, table], 3, boxes, "right") == (True, True, [])
    # wrong arm's container
    assert S.placement([inside, table], 3, boxes, "left")[:2] == (False, False)
    # unknown arm: either container counts
    assert S.placement([inside, table], 3, boxes, "")[:2] == (True, True)
    # another object also ended in the container
    extra = S.PlacedObject(5, "lemon_1", (0.46, 0.30, 0.03), 0.01)
    assert S.placement([inside, table, extra], 3, boxes, "right") == (True, False, ["lemon_1"])
    # target missing from the ground truth
    assert S.placement([table], 3, boxes, "right")[:2] == (False, False)


# ------------------------------------------------------------------ grounding
def _seg():
    seg = np.zeros((20, 20), np.int32)
    seg[2:8, 2:8] = 1  # 36 px
    seg[10:18, 10:18] = 2  # 64 px
    return seg


def test_grounding_best_iou_object_is_the_target():
    seg = _seg()
    g = S.grounding(seg == 2, seg, 2)
    assert g.grounded and g.best_uid == 2 and g.best_iou == pytest.approx(1.0, abs=1e-6)
    g = S.grounding(seg == 2, seg, 1)
    assert not g.grounded and g.best_uid == 2 and g.target_iou == 0.0


def test_grounding_needs_iou_half():
    seg = _seg()
    mask = np.zeros_like(seg, bool)
    mask[10:18, 10:13] = True  # 24 of 64 px -> IoU 0.375
    g = S.grounding(mask, seg, 2)
    assert g.best_uid == 2 and g.best_iou == pytest.approx(24 / 64)
    assert not g.grounded
    mask[10:18, 10:15] = True  # 40 of 64 -> 0.625
    assert S.grounding(mask, seg, 2).grounded


def test_grounding_of_missing_empty_or_background_masks():
    seg = _seg()
    assert S.grounding(None, seg, 1) == S.Grounding(False, 0, 0.0, 0.0)
    assert not S.grounding(np.zeros_like(seg, bool), seg, 1).grounded
    bg = np.zeros_like(seg, bool)
    bg[0, 15:] = True  # only background pixels
    g = S.grounding(bg, seg, 1)
    assert g.best_uid == 0 and not g.grounded
    with pytest.raises(ValueError, match="size"):
        S.grounding(np.zeros((5, 5), bool), seg, 1)


# ------------------------------------------------------------------ failure classes
@pytest.mark.parametrize("reason, expected", [
    ("grasp: no grasp with valid depth", "no_valid_grasp"),
    ("depth: no depth frame within 0.05 s", "no_valid_grasp"),
    ("ik: no solution for the pre-grasp", "ik"),
    ("slip: fingers closed on nothing (0.4 mm)", "grasp_slip"),
    ("plan: trajectory exceeds limits", "other"),
    ("arm: left arm in protective stop", "other"),
    ("busy: task queue is full", "other"),
    ("internal: KeyError('x')", "other"),
])
def test_executor_reasons_map_to_failure_classes(reason, expected):
    cls, detail = S.classify_failure(succeeded=False, grounded=True, executor_phase="failed",
                                     executor_reason=reason)
    assert cls == expected and detail == reason


def test_failure_precedence():
    assert S.classify_failure(succeeded=True, grounded=False) == (None, "")
    assert S.classify_failure(succeeded=False, grounded=True, crash="arm exited")[0] == "other"
    assert S.classify_failure(succeeded=False, grounded=True, timed_out=True)[0] == "timeout"
    assert S.classify_failure(
        succeeded=False, grounded=False,
        perception_failed="referred object not found (grounding score 0.1 < 0.3)")[0] \
        == "grounding"
    assert S.classify_failure(
        succeeded=False, grounded=False,
        perception_failed="no grasp above the quality threshold on the referred object")[0] \
        == "no_valid_grasp"
    assert S.classify_failure(succeeded=False, grounded=False,
                              perception_failed="no camera_info received yet")[0] == "other"
    # wrong object picked: a grounding failure even if the executor succeeded
    assert S.classify_failure(succeeded=False, grounded=False,
                              executor_phase="succeeded")[0] == "grounding"
    cls, detail = S.classify_failure(succeeded=False, grounded=True, executor_phase="succeeded")
    assert cls == "other" and "not in the container" in detail
    cls, detail = S.classify_failure(succeeded=False, grounded=True, executor_phase="succeeded",
                                     target_in_container=True, others_in_container=["x_1"])
    assert cls == "other" and "x_1" in detail


# ------------------------------------------------------------------ reports
def _records():
    recs = []
    spec = [("isolated", "Fruit", True, True, None), ("isolated", "Fruit", True, False, "ik"),
            ("isolated", "Mug", False, False, "grounding"),
            ("cluttered", "Cereal", True, True, None),
            ("cluttered", "Fruit", False, False, "timeout")]
    for i, (setup, group, g, s, f) in enumerate(spec):
        recs.append(S.TrialRecord(setup=setup, index=i, seed=i, group=group, category="x",
                                  grounded=g, succeeded=s, failure=f,
                                  outcome="succeeded" if s else "failed",
                                  instruction="pick the | thing"))
    return recs


def test_summary_percentages_and_breakdown():
    rep = S.summarize(_records())
    iso, clu = rep["isolated"], rep["cluttered"]
    assert (iso["trials"], iso["grounded"], iso["succeeded"]) == (3, 2, 1)
    assert iso["ground_acc"] == pytest.approx(66.7) and iso["succ_rate"] == pytest.approx(33.3)
    assert list(iso["per_category"]) == ["Fruit", "Mug"]  # paper order
    assert iso["per_category"]["Fruit"] == {"trials": 2, "grounded": 2, "succeeded": 1,
                                            "ground_acc": 100.0, "succ_rate": 50.0,
                                            "grounded_succeeded": 1, "exec_rate": 50.0}
    assert iso["exec_rate"] == pytest.approx(50.0)  # execution alone: 1 of the 2 grounded
    assert iso["failures"] == {"grounding": 1, "no_valid_grasp": 0, "ik": 1, "grasp_slip": 0,
                               "timeout": 0, "other": 0}
    assert clu["failures"]["timeout"] == 1 and clu["succ_rate"] == 50.0
    empty = S.summarize([], ["isolated"])["isolated"]
    assert empty["trials"] == 0 and empty["ground_acc"] is None


def test_report_has_the_contract_keys_and_is_json():
    rep = S.build_report(_records(), {"seed": 0, "trials": 3})
    for setup in S.SETUPS:
        assert {"trials", "ground_acc", "succ_rate", "per_category", "failures"} <= set(rep[setup])
    assert len(rep["trial_log"]) == 5 and rep["overall"]["trials"] == 5
    assert rep["paper"]["isolated"] == {"ground_acc": 76.0, "succ_rate": 62.0}
    json.loads(json.dumps(rep))


def test_table_and_markdown_rendering():
    rep = S.build_report(_records(), {"seed": 0})
    table = S.render_table(rep)
    lines = table.splitlines()
    assert lines[0].split("|")[0].strip() == "Setup"
    assert "Overall" in lines[0] and "Fruit" in lines[0] and "Cereal" in lines[0]
    assert any(line.startswith("Isolated - Ground.Acc.") and "2 (67%)" in line for line in lines)
    assert any(line.startswith("Cluttered - Succ.Rate") and "1 (50%)" in line for line in lines)
    assert "IK 1" in table and "timeout 1" in table and "Paper" in table
    md = S.render_markdown(rep, images={"pick": "pick.gif"})
    assert "| Isolated (#Trials) |" in md and "![](pick.gif)" in md
    assert "pick the / thing" in md  # pipes in instructions cannot break the table
    header = next(line for line in md.splitlines() if line.startswith("| Setup"))
    assert all(line.count("|") == header.count("|") for line in md.splitlines()
               if line.startswith("| Isolated") or line.startswith("| Cluttered"))


def test_outcome_banner():
    r = S.TrialRecord(setup="isolated", index=2, seed=0, group="Fruit", category="apple",
                      succeeded=True, arm="left")
    assert "SUCCEEDED" in S.outcome_banner(r) and "left" in S.outcome_banner(r)
    r = S.TrialRecord(setup="isolated", index=2, seed=0, group="Fruit", category="apple",
                      failure="ik", grounded=True)
    assert "IK" in S.outcome_banner(r) and "grounded" in S.outcome_banner(r)


# ------------------------------------------------------------------ soak
def test_rss_growth_after_warmup():
    samples = [100.0] * 3 + [200.0] * 5 + [210.0] * 5
    g = S.rss_growth(samples, warmup=3)
    assert g["baseline_kb"] == 200.0 and g["final_kb"] == 210.0
    assert g["growth_pct"] == pytest.approx(5.0)
    assert S.rss_growth([100.0, 120.0], warmup=5)["growth_pct"] is None


def test_soak_summary_pass_and_fail():
    flat = {"arm": [100.0] * 20, "perception": [500.0] * 20}
    ok = S.soak_summary(flat, ["succeeded"] * 15 + ["failed"] * 5, warmup=5)
    assert ok["passed"] and ok["lost"] == 0 and ok["max_growth_pct"] == 0.0
    lost = S.soak_summary(flat, ["succeeded"] * 19 + ["lost"], warmup=5)
    assert not lost["passed"] and lost["lost"] == 1
    leak = {"arm": [100.0] * 5 + list(np.linspace(100, 130, 15))}
    bad = S.soak_summary(leak, ["succeeded"] * 20, warmup=5)
    assert not bad["passed"] and bad["max_growth_pct"] > 10


def test_read_rss_of_this_process_and_a_missing_one():
    import os

    assert S.read_rss_kb(os.getpid()) > 1000
    assert S.read_rss_kb(2**22 + 12345) is None


# ------------------------------------------------------------------ params / processes
def test_node_parameters_and_ros_args():
    p = node_parameters(0.0, "", {"perception": {"num_threads": 1}})
    assert p["arm"]["use_sim_time"] is False and p["arm"]["publish_clock"] is True
    assert p["perception"]["use_sim_time"] is True and "checkpoint" not in p["perception"]
    assert p["grasp_executor"]["use_sim_time"] is True
    args = ros_args(p["arm"])
    assert args[0] == "--ros-args"
    assert "real_time_factor:=0.0" in args and "use_sim_time:=false" in args
    assert ros_args({"checkpoint": ""}) == ["--ros-args"]
    assert node_parameters(1.0, "/tmp/x.pt")["perception"]["checkpoint"] == "/tmp/x.pt"


def test_parse_param():
    assert parse_param("perception.num_threads=1") == ("perception", "num_threads", 1)
    assert parse_param("arm.camera_rate=5.0") == ("arm", "camera_rate", 5.0)
    assert parse_param("perception.checkpoint=") == ("perception", "checkpoint", "")
    with pytest.raises(ValueError, match="NODE.NAME"):
        parse_param("num_threads=1")


def test_domain_ports_follow_the_rtps_mapping():
    assert domain_ports(0, 2) == [7410, 7412]
    assert domain_ports(42, 1) == [7400 + 250 * 42 + 10]


def test_gif_and_annotation(tmp_path):
    from PIL import Image

    from crog_ros.demo.images import annotate, write_gif, write_png

    rgb = np.zeros((48, 64, 3), np.uint8)
    out = annotate(rgb, ["isolated #0 apple: SUCCEEDED", "'pick the apple'"], ok=True)
    assert out.shape == rgb.shape and out[-5:].mean() > 0 and rgb.max() == 0
    write_png(tmp_path / "o.png", out)
    assert (tmp_path / "o.png").stat().st_size > 0
    frames = [np.full((24, 32, 3), 20 * i, np.uint8) for i in range(5)]
    path = write_gif(tmp_path / "pick.gif", frames)
    with Image.open(path) as im:
        assert im.n_frames == 5
    with pytest.raises(ValueError):
        write_gif(tmp_path / "none.gif", [])


def test_frame_recorder_keeps_time_spread():
    from crog_ros.demo.client import FrameRecorder

    rec = FrameRecorder(max_frames=4, scale=0.5)
    for i in range(40):
        rec.add(np.full((8, 8, 3), i, np.uint8))
    assert 4 <= len(rec.frames) < 8
    values = [int(f[0, 0, 0]) for f in rec.frames]
    assert values == sorted(values) and values[0] == 0 and values[-1] >= 24
    assert rec.frames[0].shape == (4, 4, 3)


# ------------------------------------------------------------------ ground truth -> instruction
def test_scene_graph_from_ground_truth_matches_the_simulator():
    """The demo's adapter (uid segmentation + poses, as the arm node serves them) gives the same
    scene graph as build_scene_graph on the simulator's own Scene."""
    from crog_ros.data.scene_graph import build_scene_graph
    from crog_ros.demo.instructions import TruthObject, choose_instruction, scene_graph
    from crog_ros.sim.scene import SceneBuilder, SceneRequest
    from crog_ros.sim.world import World

    with World() as world:
        builder = SceneBuilder(world)
        scene = builder.build(SceneRequest(seed=3, num_objects=8, mode="cluttered",
                                           categories=["apple"], distractors=1))
        _, _, raw = world.render()
    seg = np.zeros(raw.shape, np.int32)
    for o in scene.objects:
        seg[raw == o.body_id] = o.uid
    truth = [TruthObject(o.uid, o.label, o.category, tuple(o.pose[:3]), tuple(o.pose[3:]),
                         tuple(o.size)) for o in scene.objects]
    ours = scene_graph(truth, seg, builder.catalog)
    ref = build_scene_graph(scene, raw, builder.catalog)
    assert [n.uid for n in ours.nodes] == [n.uid for n in ref.nodes]
    for a, b in zip(ours.nodes, ref.nodes, strict=True):
        assert a.pixels == b.pixels and a.box == b.box
        assert np.allclose(a.aabb_min, b.aabb_min, atol=0.012)  # pybullet adds a small margin
        assert np.allclose(a.aabb_max, b.aabb_max, atol=0.012)
    choice = choose_instruction(ours, truth, "apple", S.FAMILIES, np.random.default_rng(0))
    assert choice is not None and choice.text
    assert next(o for o in truth if o.uid == choice.target_uid).category == "apple"
    assert choice.family in S.FAMILIES
    assert choose_instruction(ours, truth, "no_such_category", S.FAMILIES,
                              np.random.default_rng(0)) is None


def test_trial_phases_are_in_causal_order_whatever_order_the_topics_delivered():
    """The executor's "planning" often arrives before perception's "perceived" (two
    publishers); the recorded phases put perception first, each node in its own order, so a
    lockstep rerun records the same list."""
    from crog_ros.demo.client import EXECUTOR, PERCEPTION, Outcome, Status

    def status(node, phase):
        return Status("r1", "the mug", phase, node, "left", "", 0.0)

    arrived = [status(PERCEPTION, "received"), status(EXECUTOR, "planning"),
               status(PERCEPTION, "perceived"), status(EXECUTOR, "executing"),
               status(EXECUTOR, "succeeded")]
    out = Outcome("r1", arrived, terminal=arrived[-1])
    assert out.phases == ["perception:received", "perception:perceived",
                          "grasp_executor:planning", "grasp_executor:executing",
                          "grasp_executor:succeeded"]
    assert out.last_phase == "succeeded"
