"""Execution alone, in one process and faster than real time: the oracle's trial plans.

The trials of `table_cleaning --oracle-mask --seed S` (demo/scoring.plan_trials: the same scene
seeds, setups, target categories and distractor counts) are picked with the target's
ground-truth mask by the executor's domain code on the simulated cell (demo/sim_trial.py: the
3D check, the geometric top-up, planning, the plan executor, the retry policy), without DDS.
Each scene is seen as the lockstep arm node sees it for `table_cleaning --lockstep --seed S`
(the camera on the seed's mount, the scene's look and still-frame noise). It exists to compare
grasp-check and ranking settings on the same trials before a real-time oracle run; it is not
the protocol: the instruction given to the network is the target's category name (the demo
words one from the scene, and may name another instance), and scenes are built once (the demo
re-rolls a scene it cannot refer to).

    .venv/bin/python tools/pick_sweep.py --trials 20 --grasps network \\
        --set check.min_candidates=20 --out runs/pick_sweep/always_geometric

Writes sweep.json (every trial's record) and sweep.md (success per setup, failures by kind).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

from tqdm import tqdm

from crog_ros.demo import scoring
from crog_ros.demo.sim_trial import pick_trial
from crog_ros.model.config import parse_value
from crog_ros.robot import ur5e
from crog_ros.robot.pick_place import PickPlaceConfig
from crog_ros.sim.catalog import Catalog
from crog_ros.sim.scene import SceneRequest


def configured(settings) -> PickPlaceConfig:
    """PickPlaceConfig with ``["check.min_candidates=20", "gripper.finger_depth=0.04",
    "lift_height=0.25"]`` applied (text parsed by the field's type)."""
    cfg = PickPlaceConfig()
    for setting in settings or []:
        key, eq, text = setting.partition("=")
        if not eq:
            raise ValueError(f"--set {setting!r}: use FIELD=VALUE or SECTION.FIELD=VALUE")
        section, dot, name = key.strip().rpartition(".")
        owner = getattr(cfg, section) if dot else cfg
        if not dataclasses.is_dataclass(owner) or name not in {
                f.name for f in dataclasses.fields(owner)}:
            raise ValueError(f"--set {setting!r}: no such field")
        setattr(owner, name, parse_value(type(owner), name, text))
    return cfg


def network_grasps(checkpoint: str | None, top_k: int):
    """grasp_source for pick_trial: the network's grasps for the category name, decoded on
    the ground-truth mask (as `table_cleaning --oracle-mask` does)."""
    from crog_ros.model.predictor import Predictor

    predictor = Predictor.load(checkpoint, use_selector=False, name_prior="off")

    def source(rgb, depth, mask, obj):
        return predictor.grasps_on_mask(rgb, f"pick the {obj.category.replace('_', ' ')}",
                                        mask, top_k)
    return source


def failure_kind(record: dict) -> str:
    """The demo report's failure class of the executor's reason (scoring.EXECUTOR_PREFIXES),
    so a sweep reads like the oracle report it stands in for."""
    if record["outcome"] == "succeeded":
        return ""
    word = record["reason"].split(":", 1)[0].strip().lower()
    return scoring.FAILURES[scoring.EXECUTOR_PREFIXES.get(word, "other")]


def summary(records: list[dict]) -> dict:
    out = {}
    for setup in dict.fromkeys(r["mode"] for r in records):
        rows = [r for r in records if r["mode"] == setup]
        ok = sum(r["outcome"] == "succeeded" for r in rows)
        out[setup] = {"trials": len(rows), "succeeded": ok,
                      "rate": round(100.0 * ok / max(len(rows), 1), 1),
                      "failures": dict(Counter(failure_kind(r) for r in rows
                                               if r["outcome"] != "succeeded"))}
    return out


def markdown(args, result: dict) -> str:
    lines = [f"# Pick sweep: {args.grasps} grasps on the ground-truth mask", "",
             f"The request carries the {args.grasps} grasps; the executor's top-up adds "
             "geometric ones when fewer than `check.min_candidates` pass the 3D check.", "",
             f"`tools/pick_sweep.py --trials {args.trials} --seed {args.seed} --grasps "
             f"{args.grasps}" + "".join(f" --set {s}" for s in args.set) + "`", "",
             "| setup | succeeded | failures |", "|---|---|---|"]
    for setup, s in result["summary"].items():
        fails = ", ".join(f"{k} {v}" for k, v in sorted(s["failures"].items())) or "-"
        lines.append(f"| {setup} | {s['succeeded']} / {s['trials']} ({s['rate']} %) | "
                     f"{fails} |")
    lines += ["", "| setup | # | target | outcome | first grasp | reason |",
              "|---|---|---|---|---|---|"]
    for r in result["trials"]:
        # plan_task names the request's own rows "network" and its top-up "geometric"
        first = {"network": "request", "geometric": "top-up"}.get(
            r["attempts"][0]["source"], "-") if r["attempts"] else "-"
        lines.append(f"| {r['mode']} | {r['index']} | {r['target']} | {r['outcome']} | "
                     f"{first} | {r['reason'][:160]} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20, help="per setup")
    ap.add_argument("--setups", nargs="+", default=list(scoring.SETUPS))
    ap.add_argument("--seed", type=int, default=0, help="the demo's --seed")
    ap.add_argument("--grasps", choices=("network", "geometric"), default="network")
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--target-room", type=float, default=scoring.TARGET_ROOM,
                    help="m of table kept clear around the target category's objects "
                         "(the demo's --target-room)")
    ap.add_argument("--top-k", type=int, default=5, help="network grasps sent (perception's top_k)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a PickPlaceConfig field, e.g. check.quality_weight=0.2 (repeatable)")
    ap.add_argument("--out", default="runs/pick_sweep/default")
    args = ap.parse_args(argv)
    try:
        cfg = configured(args.set)
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    from crog_ros.robot.kinematics import ArmKinematics

    kins = {a: ArmKinematics(ur5e.urdf_path(a), ur5e.arm_prefix(a)) for a in ur5e.ARMS}
    source = network_grasps(args.checkpoint, args.top_k) if args.grasps == "network" else None
    plans = scoring.plan_trials(args.setups, args.trials, args.seed, Catalog.load().categories)
    records, t0 = [], time.monotonic()
    bar = tqdm(plans, desc="pick sweep", unit="trial")
    for plan in bar:
        # the demo's scene: like its reset, the next fallback when this one has no free place
        # or no visible target (the demo then finds no expression for it)
        for seed, n in plan.scene_attempts():
            request = SceneRequest(seed=seed, num_objects=n, mode=plan.setup,
                                   categories=[plan.category], distractors=plan.distractors,
                                   target_room=args.target_room)
            try:
                rec = pick_trial(seed, kins=kins, config=cfg, request=request,
                                 target=plan.category, grasp_source=source,
                                 camera_pose_seed=args.seed)
                break
            except ValueError as err:
                rec = {"seed": seed, "mode": plan.setup, "target": plan.category,
                       "attempts": [], "outcome": "skipped", "reason": str(err)}
        rec = {"index": plan.index, **{k: rec[k] for k in
                                       ("seed", "mode", "target", "attempts", "outcome", "reason")}}
        records.append(rec)
        done = [r for r in records if r["outcome"] != "skipped"]
        bar.set_postfix(ok=f"{sum(r['outcome'] == 'succeeded' for r in done)}/{len(done)}")
    kept = [r for r in records if r["outcome"] != "skipped"]
    result = {"args": vars(args), "wall_s": round(time.monotonic() - t0, 1),
              "skipped": len(records) - len(kept), "summary": summary(kept), "trials": records}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(result, indent=1))
    (out / "sweep.md").write_text(markdown(args, result))
    print(json.dumps({"summary": result["summary"], "skipped": result["skipped"],
                      "wall_s": result["wall_s"], "out": str(out)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
