"""Pure logic of the table-cleaning demo: trial plans, scoring, failure classes, reports.

No rclpy here: the ROS client (crog_ros/demo/client.py) only gathers messages and hands plain
numpy arrays and strings to these functions, so every rule is unit-tested without DDS
(tests/test_demo_scoring.py).

Protocol (CROG, CoRL 2023, §5.3 and the Gazebo table): per setup (isolated, cluttered) N trials,
5-12 objects with distractors of the target's category; a trial is *grounded* when the predicted
mask's best-IoU object is the target with IoU >= 0.5, and *succeeded* when the target, and only
it, ends in the container of the arm that picked it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

SETUPS = ("isolated", "cluttered")
FAMILIES = ("name", "attribute", "relation", "location", "mixed")
GROUND_IOU = 0.5
# m of table a trial's scene keeps clear around the objects of the target's category (and
# nothing rests on them): room for the fingers and the palm to come down beside the target.
# Without it a third of the cluttered targets are hemmed in or buried, and the executor
# rightly refuses them (docs/demo_oracle_s16); the paper's trials likewise ask for objects a
# gripper can reach. 0 gives the dataset's scenes.
TARGET_ROOM = 0.04

# The paper's seven object columns, mapped onto the catalog categories of sim/catalog.yaml, and
# its trial counts per column out of 50 (Gazebo table).
PAPER_GROUPS = {
    "Fruit": ("apple", "banana", "lemon", "lime", "orange", "peach", "pear"),
    "Food Box": ("food_box",),
    "Food Can": ("food_can",),
    "Mug": ("coffee_mug",),
    "Marker": ("marker",),
    "Cereal": ("cereal_box",),
    "Flashlight": ("flashlight",),
}
PAPER_TRIALS = {"Fruit": 10, "Food Box": 10, "Food Can": 8, "Mug": 4, "Marker": 6, "Cereal": 10,
                "Flashlight": 2}
PAPER_RESULTS = {"isolated": {"ground_acc": 76.0, "succ_rate": 62.0},
                 "cluttered": {"ground_acc": 60.0, "succ_rate": 42.0}}

# Failure classes (report keys) and their printed names, in table order.
FAILURES = {"grounding": "grounding", "no_valid_grasp": "no valid grasp", "ik": "IK",
            "grasp_slip": "grasp slip", "timeout": "timeout", "other": "other"}
# Executor reasons start with a category word ("ik: no solution for ...").
EXECUTOR_PREFIXES = {"grasp": "no_valid_grasp", "depth": "no_valid_grasp",
                     "mask": "no_valid_grasp", "ik": "ik", "slip": "grasp_slip",
                     "dropped": "grasp_slip", "plan": "other", "busy": "other", "arm": "other"}


# ---------------------------------------------------------------------------------- planning
def category_schedule(n: int, counts: dict[str, int] | None = None) -> list[str]:
    """`n` paper columns in a smooth weighted round-robin of `counts` (default: the paper's).

    For n = sum(counts) (50) the columns appear exactly as often as in the paper; shorter runs
    take a prefix, longer ones repeat the cycle.
    """
    counts = dict(PAPER_TRIALS if counts is None else counts)
    counts = {k: v for k, v in counts.items() if v > 0}
    if n <= 0 or not counts:
        return []
    total = sum(counts.values())
    current = dict.fromkeys(counts, 0)
    cycle = []
    for _ in range(total):
        for k in counts:
            current[k] += counts[k]
        best = max(counts, key=lambda k: (current[k], -list(counts).index(k)))
        current[best] -= total
        cycle.append(best)
    return [cycle[i % total] for i in range(n)]


def family_order(index: int) -> list[str]:
    """Families to try for the `index`-th trial of a run: its cycled family first, then the rest.

    The run-wide index (not the per-setup one) is used, so 6 + 6 trials still cover all five
    families in each setup.
    """
    first = index % len(FAMILIES)
    return [FAMILIES[(first + k) % len(FAMILIES)] for k in range(len(FAMILIES))]


def paper_group(category: str) -> str:
    """Paper column of a catalog category (categories outside the paper's set keep their name)."""
    for group, cats in PAPER_GROUPS.items():
        if category in cats:
            return group
    return category


def available_groups(catalog_categories) -> dict[str, tuple[str, ...]]:
    """PAPER_GROUPS restricted to the categories the catalog has (empty groups dropped)."""
    have = set(catalog_categories)
    out = {g: tuple(c for c in cats if c in have) for g, cats in PAPER_GROUPS.items()}
    return {g: cats for g, cats in out.items() if cats}


@dataclass(frozen=True)
class TrialPlan:
    setup: str
    index: int  # within the setup
    run_index: int  # setup position in SETUPS x trials + index (drives the family cycle)
    seed: int  # scene seed
    group: str  # paper column
    category: str  # catalog category of the target
    num_objects: int
    distractors: int
    families: tuple[str, ...]

    def scene_attempts(self, tries: int = 5):
        """(scene seed, number of objects) for each try at setting the trial's scene up, in
        order: when one cannot be built (no free place on the table, no expression for the
        target) the next seed is tried with fewer objects. The demo and tools/pick_sweep.py
        both follow it, so they see the same scenes."""
        for attempt in range(tries):
            yield (self.seed + 104729 * attempt,
                   max(self.distractors + 1, 5, self.num_objects - 2 * attempt))


def plan_trials(setups, trials: int, seed: int, catalog_categories,
                counts: dict[str, int] | None = None, num_objects=(5, 12),
                max_distractors: int = 2) -> list[TrialPlan]:
    """Deterministic trial plans for a run: same seed, same scenes, targets and families. A
    setup's plans do not depend on which other setups run: ``--setups cluttered`` replays the
    cluttered half of the 50 + 50 of the same seed."""
    groups = available_groups(catalog_categories)
    if not groups:
        raise ValueError("the catalog has none of the paper's target categories")
    counts = {g: n for g, n in (counts or PAPER_TRIALS).items() if g in groups}
    plans = []
    for setup in setups:
        if setup not in SETUPS:
            raise ValueError(f"unknown setup {setup!r} (use {', '.join(SETUPS)})")
        s = SETUPS.index(setup)
        run_index = s * trials
        for i, group in enumerate(category_schedule(trials, counts)):
            rng = np.random.default_rng([seed, s, i])
            cats = groups[group]
            n = int(rng.integers(num_objects[0], num_objects[1] + 1))
            plans.append(TrialPlan(
                setup=setup, index=i, run_index=run_index,
                seed=int(rng.integers(0, 2**31 - 1)), group=group,
                category=str(cats[int(rng.integers(len(cats)))]), num_objects=n,
                distractors=int(rng.integers(1, min(max_distractors, n - 1) + 1)),
                families=tuple(family_order(run_index))))
            run_index += 1
    return plans


# ---------------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class ContainerBox:
    """Inner volume of an open container: footprint [xmin, xmax] x [ymin, ymax], floor to rim."""

    arm: str
    xmin: float
    xmax: float
    ymin: float
    ymax: float
    floor: float
    rim: float

    def contains(self, center, bottom_z: float | None = None) -> bool:
        """Centre inside the inner footprint, lowest point below the rim, not under the floor."""
        x, y, z = (float(v) for v in center[:3])
        bottom = z if bottom_z is None else float(bottom_z)
        return (self.xmin <= x <= self.xmax and self.ymin <= y <= self.ymax
                and bottom < self.rim and z > self.floor - 0.02)


def container_boxes(world_cfg: dict) -> dict[str, ContainerBox]:
    """The per-arm containers of sim/world.yaml (`arms.<arm>.container_xyz`, `container`)."""
    c = world_cfg["container"]
    ix, iy, h = (float(v) for v in c["inner_size"])
    wall = float(c.get("wall", 0.0))
    out = {}
    for arm, a in world_cfg["arms"].items():
        x, y, z = (float(v) for v in a["container_xyz"])
        out[arm] = ContainerBox(arm, x - ix / 2, x + ix / 2, y - iy / 2, y + iy / 2, z + wall,
                                z + h)
    return out


def quat_matrix(q) -> np.ndarray:
    """3x3 rotation of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def world_aabb(position, quat, size, shape: str = "box") -> tuple[np.ndarray, np.ndarray]:
    """World AABB (min, max) of a primitive with object-frame full extents `size` at a pose.

    Spheres do not grow when rotated; cylinders and capsules (axis = object z) are bounded
    exactly by their axis and radius; boxes by |R| @ half extents.
    """
    p = np.asarray(position, dtype=float)[:3]
    size = np.asarray(size, dtype=float)
    R = quat_matrix(quat)
    if shape == "sphere":
        half = np.full(3, size[0] / 2)
    elif shape in ("cylinder", "capsule"):
        r, half_len = size[0] / 2, size[2] / 2
        axis = np.abs(R[:, 2])
        if shape == "capsule":
            half = axis * (half_len - r) + r
        else:
            half = axis * half_len + r * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
    else:
        half = np.abs(R) @ (size / 2)
    return p - half, p + half


# ---------------------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class Grounding:
    grounded: bool
    best_uid: int  # 0 = the mask overlaps no object
    best_iou: float
    target_iou: float


def grounding(pred_mask, seg: np.ndarray, target_uid: int, thresh: float = GROUND_IOU
              ) -> Grounding:
    """Best-IoU object of a predicted mask against the uid segmentation (0 = background).

    Grounded = the best object is the target and its IoU >= thresh. A missing or empty mask is
    not grounded.
    """
    seg = np.asarray(seg)
    if pred_mask is None:
        return Grounding(False, 0, 0.0, 0.0)
    mask = np.asarray(pred_mask).astype(bool)
    if mask.shape != seg.shape:
        raise ValueError(f"mask {mask.shape} and segmentation {seg.shape} differ in size")
    if not mask.any():
        return Grounding(False, 0, 0.0, 0.0)
    ids = np.clip(seg.astype(np.int64), 0, None).ravel()
    size = int(ids.max()) + 1
    inter = np.bincount(ids[mask.ravel()], minlength=size).astype(float)
    area = np.bincount(ids, minlength=size).astype(float)
    union = mask.sum() + area - inter
    iou = np.where(union > 0, inter / np.maximum(union, 1e-9), 0.0)
    iou[0] = -1.0  # background is never an object
    best = int(np.argmax(iou)) if size > 1 else 0
    best_iou = float(max(iou[best], 0.0)) if best else 0.0
    if best and inter[best] == 0:
        best, best_iou = 0, 0.0
    target_iou = float(iou[target_uid]) if 0 < target_uid < size else 0.0
    return Grounding(best == target_uid and best_iou >= thresh, best, best_iou,
                     max(target_iou, 0.0))


@dataclass(frozen=True)
class PlacedObject:
    uid: int
    label: str
    center: tuple[float, float, float]
    bottom_z: float


def placement(objects, target_uid: int, boxes: dict[str, ContainerBox], arm: str = ""
              ) -> tuple[bool, bool, list[str]]:
    """(target inside the arm's container, succeeded, labels of other objects in that container).

    Succeeded = the target and only it is in the container of `arm`. With no arm known (the
    executor never said), both containers count.
    """
    chosen = [boxes[arm]] if arm in boxes else list(boxes.values())
    target_in, others = False, []
    for obj in objects:
        inside = any(b.contains(obj.center, obj.bottom_z) for b in chosen)
        if obj.uid == target_uid:
            target_in = inside
        elif inside:
            others.append(obj.label)
    return target_in, target_in and not others, others


def classify_failure(*, succeeded: bool, grounded: bool, timed_out: bool = False,
                     crash: str = "", perception_failed: str | None = None,
                     executor_phase: str = "", executor_reason: str = "",
                     target_in_container: bool = False,
                     others_in_container=()) -> tuple[str | None, str]:
    """(failure class or None, detail) of one trial; classes are the keys of FAILURES.

    Order: a crash or hang first (the system, not the model, failed), then grounding (perception
    gave up or the mask is on another object, as in the paper), then the executor's own reason,
    then a success claim the ground truth contradicts.
    """
    if succeeded:
        return None, ""
    if crash:
        return "other", f"crash: {crash}"
    if timed_out:
        return "timeout", "no terminal status before the trial timeout"
    if perception_failed is not None:
        reason = perception_failed
        low = reason.lower()
        if "not found" in low:
            return "grounding", reason
        if "no grasp" in low:
            return "no_valid_grasp", reason
        return "other", f"perception: {reason}"
    if not grounded:
        return "grounding", "mask is not on the target" + (f" ({executor_reason})"
                                                            if executor_reason else "")
    if executor_phase == "failed":
        word = executor_reason.split(":", 1)[0].strip().lower()
        return EXECUTOR_PREFIXES.get(word, "other"), executor_reason
    if others_in_container:
        return "other", "other objects in the container: " + ", ".join(others_in_container)
    if not target_in_container:
        return "other", ("executor reported success but the target is not in the container"
                         if executor_phase == "succeeded" else "target not in the container")
    return "other", executor_reason or "unknown"


# ---------------------------------------------------------------------------------- records
@dataclass
class TrialRecord:
    setup: str
    index: int
    seed: int
    group: str
    category: str
    target_uid: int = 0
    target_label: str = ""
    family: str = ""
    instruction: str = ""
    program: str = ""
    num_objects: int = 0
    request_id: str = ""
    outcome: str = "error"  # succeeded | failed | error (the trial could not be set up)
    grounded: bool = False
    best_uid: int = 0
    best_iou: float = 0.0
    target_iou: float = 0.0
    succeeded: bool = False
    failure: str | None = None
    detail: str = ""
    arm: str = ""
    phases: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    sim_s: float = 0.0
    overlay: str = ""
    target_final: list[float] = field(default_factory=list)  # x, y, z, bottom z at the end

    def to_dict(self) -> dict:
        return asdict(self)


def _pct(k: int, n: int) -> float | None:
    return round(100.0 * k / n, 1) if n else None


def _counts(records) -> dict:
    n = len(records)
    g = sum(r.grounded for r in records)
    s = sum(r.succeeded for r in records)
    # execution alone (the paper's Table 4): success among the trials whose mask was right
    gs = sum(r.succeeded and r.grounded for r in records)
    return {"trials": n, "grounded": g, "succeeded": s, "ground_acc": _pct(g, n),
            "succ_rate": _pct(s, n), "grounded_succeeded": gs, "exec_rate": _pct(gs, g)}


def summarize(records, setups=SETUPS) -> dict:
    """Per setup: trials, grounded, succeeded, ground_acc and succ_rate (percent),
    per_category (paper columns) and failures (counts per FAILURES key)."""
    out = {}
    order = list(PAPER_GROUPS)
    for setup in setups:
        rs = [r for r in records if r.setup == setup]
        entry = _counts(rs)
        groups = sorted({r.group for r in rs},
                        key=lambda g: (order.index(g) if g in order else len(order), g))
        entry["per_category"] = {g: _counts([r for r in rs if r.group == g]) for g in groups}
        entry["failures"] = {k: sum(r.failure == k for r in rs) for k in FAILURES}
        out[setup] = entry
    return out


def build_report(records, config: dict, setups=SETUPS, extra: dict | None = None) -> dict:
    report = summarize(records, setups)
    report["overall"] = _counts(records)
    report["paper"] = {s: PAPER_RESULTS[s] for s in setups if s in PAPER_RESULTS}
    report["config"] = config
    report["trial_log"] = [r.to_dict() for r in records]
    if extra:
        report.update(extra)
    return report


def _cell(k: int, n: int) -> str:
    return f"{k} ({100.0 * k / n:.0f}%)" if n else "-"


def table_rows(report: dict, setups=SETUPS) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the paper-style table (setup x {#Trials, Ground.Acc, Succ.Rate})."""
    order = list(PAPER_GROUPS)
    groups = []
    for s in setups:
        for g in report.get(s, {}).get("per_category", {}):
            if g not in groups:
                groups.append(g)
    groups.sort(key=lambda g: (order.index(g) if g in order else len(order), g))
    header = ["Setup", *groups, "Overall"]
    rows = []
    for s in setups:
        if s not in report:
            continue
        e, name = report[s], s.capitalize()
        cats = [e["per_category"].get(g, {"trials": 0, "grounded": 0, "succeeded": 0})
                for g in groups]
        rows.append([f"{name} (#Trials)", *[str(c["trials"]) for c in cats], str(e["trials"])])
        rows.append([f"{name} - Ground.Acc.", *[_cell(c["grounded"], c["trials"]) for c in cats],
                     _cell(e["grounded"], e["trials"])])
        rows.append([f"{name} - Succ.Rate", *[_cell(c["succeeded"], c["trials"]) for c in cats],
                     _cell(e["succeeded"], e["trials"])])
    return header, rows


def render_table(report: dict, setups=SETUPS) -> str:
    """Fixed-width text table like the paper's Gazebo table, then the failure breakdown."""
    header, rows = table_rows(report, setups)
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells):
        return " | ".join(c.ljust(w) if i == 0 else c.rjust(w)
                          for i, (c, w) in enumerate(zip(cells, widths, strict=True)))

    out = [line(header), "-+-".join("-" * w for w in widths)]
    out += [line(r) for r in rows]
    out.append("")
    out.append("Failures: " + "; ".join(
        f"{s}: " + (", ".join(f"{FAILURES[k]} {v}" for k, v in report[s]["failures"].items()
                              if v) or "none")
        for s in setups if s in report))
    paper = report.get("paper", {})
    if paper:
        out.append("Paper (Gazebo): " + "; ".join(
            f"{s} Ground.Acc {p['ground_acc']:.0f}%, Succ.Rate {p['succ_rate']:.0f}%"
            for s, p in paper.items()))
    return "\n".join(out)


def render_markdown(report: dict, setups=SETUPS, images: dict | None = None) -> str:
    """report.md: the table, failure breakdown, comparison with the paper, per-trial log."""
    header, rows = table_rows(report, setups)
    md = ["# Table-cleaning demo report", ""]
    cfg = report.get("config", {})
    if cfg:
        md.append("Run: " + ", ".join(f"`{k}={v}`" for k, v in cfg.items()
                                       if k in ("trials", "seed", "real_time_factor", "lockstep",
                                                "clean", "target_room", "timeout", "checkpoint",
                                                "oracle_mask",
                                                "duration_s", "domain_id")))
        md.append("")
    md.append("| " + " | ".join(header) + " |")
    md.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", "## Execution apart from grounding", "",
           "Success among the trials whose mask was on the target (what the robot did with a "
           "right mask)" + (": the ground-truth mask was given (`--oracle-mask`), so this is "
                            "execution alone." if cfg.get("oracle_mask") else "."), "",
           "| setup | grounded trials | succeeded | execution rate |", "|---|---:|---:|---:|"]
    for s in [*setups, "overall"]:
        e = report.get(s)
        if e and "grounded_succeeded" in e:
            md.append(f"| {s} | {e['grounded']} | {e['grounded_succeeded']} | "
                      f"{_fmt(e['exec_rate'])} |")
    md += ["", "## Failures", "", "| setup | " + " | ".join(FAILURES.values()) + " |",
           "|---|" + "---:|" * len(FAILURES)]
    for s in setups:
        if s in report:
            md.append(f"| {s} | " + " | ".join(str(report[s]["failures"][k]) for k in FAILURES)
                      + " |")
    paper = report.get("paper", {})
    if paper:
        md += ["", "## Against the paper (Gazebo, 50 + 50 trials)", "",
               "| setup | Ground.Acc (ours / paper) | Succ.Rate (ours / paper) |", "|---|---|---|"]
        for s, p in paper.items():
            e = report.get(s, {})
            ga, sr = e.get("ground_acc"), e.get("succ_rate")
            md.append(f"| {s} | {_fmt(ga)} / {p['ground_acc']:.0f}% | {_fmt(sr)} / "
                      f"{p['succ_rate']:.0f}% |")
    if images:
        md += ["", "## Images", ""]
        md += [f"- {name}: ![]({path})" for name, path in images.items()]
    log = report.get("trial_log", [])
    if log:
        md += ["", "## Trials", "",
               "| setup | # | category | family | instruction | grounded (IoU) | outcome | "
               "failure | s |", "|---|---:|---|---|---|---|---|---|---:|"]
        for t in log:
            fail = f"{FAILURES.get(t['failure'], t['failure'])}: {t['detail']}" \
                if t["failure"] else ""
            fail = fail.replace("|", "/")
            md.append(f"| {t['setup']} | {t['index']} | {t['category']} | {t['family']} | "
                      f"{t['instruction'].replace('|', '/')} | "
                      f"{'yes' if t['grounded'] else 'no'} ({t['best_iou']:.2f}) | "
                      f"{t['outcome']} | {fail} | {t['wall_s']:.0f} |")
    return "\n".join(md) + "\n"


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.0f}%"


def outcome_banner(record: TrialRecord) -> str:
    """One-line text drawn on the per-trial overlay image."""
    head = f"{record.setup} #{record.index} {record.category}: "
    if record.succeeded:
        return head + "SUCCEEDED" + (f" ({record.arm} arm)" if record.arm else "")
    ground = "grounded" if record.grounded else "not grounded"
    return head + f"FAILED [{FAILURES.get(record.failure or 'other', 'other')}], {ground}"


# ---------------------------------------------------------------------------------- soak
def rss_growth(samples: list[float], warmup: int, window: int = 5) -> dict:
    """Growth of one node's RSS (kB samples in time order) after `warmup` samples.

    baseline = mean of the `window` samples right after warm-up, final = mean of the last
    `window` samples; growth_pct = 100 * (final - baseline) / baseline. With too few samples
    after warm-up, growth is None.
    """
    after = [float(v) for v in samples[warmup:] if v is not None and v > 0]
    if len(after) < 2:
        return {"samples": len(samples), "baseline_kb": None, "final_kb": None,
                "peak_kb": max(samples) if samples else None, "growth_pct": None}
    w = max(1, min(window, len(after) // 2))
    base = float(np.mean(after[:w]))
    final = float(np.mean(after[-w:]))
    return {"samples": len(samples), "baseline_kb": round(base, 1), "final_kb": round(final, 1),
            "peak_kb": float(max(after)), "growth_pct": round(100.0 * (final - base) / base, 2)}


def soak_summary(rss: dict[str, list[float]], statuses: list[str], warmup: int,
                 max_growth_pct: float = 10.0) -> dict:
    """soak.json body: per node RSS growth, lost instructions, pass/fail against the bars."""
    nodes = {name: rss_growth(s, warmup) for name, s in rss.items()}
    lost = sum(1 for s in statuses if s == "lost")
    growths = [v["growth_pct"] for v in nodes.values() if v["growth_pct"] is not None]
    worst = max(growths) if growths else None
    return {"instructions": len(statuses), "lost": lost, "warmup": warmup,
            "max_growth_pct": worst, "bar_growth_pct": max_growth_pct, "nodes": nodes,
            "outcomes": {k: statuses.count(k) for k in sorted(set(statuses))},
            "passed": lost == 0 and worst is not None and worst <= max_growth_pct}


def read_rss_kb(pid: int) -> float | None:
    """VmRSS of a process in kB from /proc/<pid>/status; None if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return float(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError, IndexError, ValueError):
        return None
    return None
