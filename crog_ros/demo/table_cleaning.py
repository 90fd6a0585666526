"""`ros2 run crog_ros table_cleaning`: the table-cleaning demo, scored like CROG's robot trials.

Starts the arm, perception and grasp_executor nodes as separate processes over DDS on loopback
(private domain), on simulated time, then per trial: a seeded scene (isolated or cluttered,
5-12 objects with distractors of the target's category), an instruction from the expression
engine, the nodes' answer, and scoring from the simulator's ground truth. Prints the paper-style
table and writes report.json, report.md, per-trial overlays and a GIF of one successful pick.

    table_cleaning                       # default run (10 + 10 trials, ~5-10 min on 2 cores)
    table_cleaning --trials 50           # the paper's protocol (50 isolated + 50 cluttered)
    table_cleaning --interactive         # type instructions at a running scene
    table_cleaning --soak 200            # 200 instructions on one system: RSS + lost statuses
    table_cleaning --attach              # use nodes that are already running (launch file)
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from crog_ros.data import phrasing
from crog_ros.dds import loopback_env
from crog_ros.demo import scoring as S
from crog_ros.demo.params import DEFAULT_REAL_TIME_FACTOR, node_parameters, parse_param
from crog_ros.demo.system import NODES, System, choose_domain, domain_in_use

DEFAULT_TRIALS = 10
DEFAULT_TIMEOUT = 90.0
SETTLE_SIM_S = 1.0  # simulated seconds for objects to come to rest after the release


class StartupFailure(RuntimeError):
    pass


# how the demo's instructions are said (crog_ros.data.phrasing)
PHRASINGS = {"everyday": phrasing.TRAINING, "plain": phrasing.IMPERATIVE}


def _room(text: str) -> float:
    from crog_ros.sim.scene import check_target_room

    try:
        return check_target_room(float(text))
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="table_cleaning", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 2)[2])
    ap.add_argument("--trials", type=int, default=DEFAULT_TRIALS,
                    help=f"trials per setup (default {DEFAULT_TRIALS}; 50 = paper protocol)")
    ap.add_argument("--setups", default="isolated,cluttered",
                    help="comma-separated setups (isolated, cluttered)")
    ap.add_argument("--seed", type=int, default=0, help="run seed (scenes, targets, wording)")
    ap.add_argument("--report", default="docs/demo", help="output folder (default docs/demo)")
    ap.add_argument("--real-time-factor", type=float, default=DEFAULT_REAL_TIME_FACTOR,
                    help="simulated seconds per wall second; 0 = as fast as possible "
                         f"(default {DEFAULT_REAL_TIME_FACTOR})")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                    help=f"wall seconds per trial before it counts as a timeout "
                         f"(default {DEFAULT_TIMEOUT:.0f})")
    ap.add_argument("--startup-timeout", type=float, default=240.0,
                    help="wall seconds for the nodes to come up (default 240)")
    ap.add_argument("--checkpoint", default="", help="CROG checkpoint (default: shipped model)")
    ap.add_argument("--interactive", action="store_true",
                    help="type instructions at a running scene instead of the benchmark")
    ap.add_argument("--soak", type=int, nargs="?", const=200, default=None, metavar="N",
                    help="soak mode: N consecutive instructions (default 200) on one system "
                         "without restarts; writes soak.json")
    ap.add_argument("--domain-id", type=int, default=None,
                    help="ROS_DOMAIN_ID (default: a free one chosen for this run)")
    ap.add_argument("--attach", action="store_true",
                    help="do not start nodes: use the ones running in ROS_DOMAIN_ID (e.g. from "
                         "`ros2 launch crog_ros table_cleaning.launch.py`)")
    ap.add_argument("--param", action="append", default=[], metavar="NODE.NAME=VALUE",
                    help="extra node parameter, e.g. perception.num_threads=1 (repeatable)")
    ap.add_argument("--node-exe", action="append", default=[], metavar="NODE=PATH",
                    help="run another executable for a node, e.g. your own perception "
                         "(same topics and services; repeatable)")
    ap.add_argument("--no-images", action="store_true", help="skip overlay PNGs and the GIF")
    ap.add_argument("--catalog", default="", help="user object catalog merged on top of the "
                    "shipped one, for the arm node and the instructions (docs/your_objects.md)")
    ap.add_argument("--oracle-mask", action="store_true",
                    help="give the executor the target's ground-truth mask (grasps decoded on "
                         "it from the network's maps): execution measured apart from grounding")
    ap.add_argument("--phrasing", choices=sorted(PHRASINGS), default="everyday",
                    help="how instructions are said: everyday = requests, questions, 'please', "
                         "everyday names (the generator's training phrasing); plain = commands "
                         "with catalog names (as the shipped model was trained)")
    ap.add_argument("--lockstep", action="store_true",
                    help="the simulation steps only when the executor or the demo asks "
                         "(nodes/lockstep.py): a rerun of a seed is the same run, decision for "
                         "decision; sensor noise is frozen per scene. With --attach, set the "
                         "arm and grasp_executor nodes' `lockstep` instead")
    ap.add_argument("--target-room", type=_room, default=S.TARGET_ROOM, metavar="M",
                    help="m of table each scene keeps clear around the objects of the "
                         "target's category, with nothing dropped on them (default "
                         f"{S.TARGET_ROOM}): room for the fingers and palm beside the target. "
                         "0: packed like the dataset's scenes, where a third of the cluttered "
                         "targets are hemmed in or buried")
    ap.add_argument("--clean", action="store_true",
                    help="a tidy world: nominal camera and light, ideal colour and depth. "
                         "Default: sim/world.yaml variation and sensor noise, the camera "
                         "mounted off its nominal pose by --seed (the executor is given the "
                         "true pose). With --attach, set the arm node's `clean` instead")
    return ap


class Demo:
    def __init__(self, args):
        from crog_ros.sim.catalog import Catalog
        from crog_ros.sim.world import load_world_config

        self.args = args
        self.setups = [s.strip() for s in args.setups.split(",") if s.strip()]
        for s in self.setups:
            if s not in S.SETUPS:
                raise SystemExit(f"table_cleaning: unknown setup {s!r} (use isolated, cluttered)")
        self.report_dir = Path(args.report)
        self.report_dir.mkdir(parents=True, exist_ok=True)
        catalog = str(Path(args.catalog).resolve()) if args.catalog else ""
        self.catalog = Catalog.load(user=catalog or None)
        self.boxes = S.container_boxes(load_world_config())
        extra = {}
        for spec in args.param:
            node, name, value = parse_param(spec)
            extra.setdefault(node, {})[name] = value
        if catalog:
            extra.setdefault("arm", {}).setdefault("catalog", catalog)
        if args.lockstep:
            for node in ("arm", "grasp_executor"):
                extra.setdefault(node, {}).setdefault("lockstep", True)
        checkpoint = str(Path(args.checkpoint).resolve()) if args.checkpoint else ""
        if checkpoint and not Path(checkpoint).is_file():
            raise SystemExit(f"table_cleaning: checkpoint not found: {checkpoint}")
        self.node_params = node_parameters(args.real_time_factor, checkpoint, extra,
                                           clean=args.clean, camera_pose_seed=args.seed)
        if args.attach:
            self.domain = int(args.domain_id if args.domain_id is not None
                              else os.environ.get("ROS_DOMAIN_ID", 0))
            self.system = None
        else:
            self.domain = args.domain_id if args.domain_id is not None else choose_domain()
            exes = {}
            for spec in args.node_exe:
                node, sep, path = spec.partition("=")
                if not sep or node not in NODES or not path:
                    raise SystemExit(f"table_cleaning: --node-exe expects one of {NODES}=PATH, "
                                     f"got {spec!r}")
                exes[node] = path
            self.system = System(self.node_params, self.domain, self.report_dir / "logs",
                                 executables=exes)
        # This process's own participant: same domain, loopback, same Fast DDS profile.
        os.environ.update(loopback_env(self.domain))
        self.runner = None
        self.client = None
        self.stepper = None  # lockstep: the demo's StepClient
        self.oracle = None
        self.gif_path: Path | None = None
        self._attempt = None
        self.crashes: list[dict] = []
        self.records: list[S.TrialRecord] = []
        self.started = time.time()

    # -- system ---------------------------------------------------------------------------
    def log(self, text: str) -> None:
        print(f"[table_cleaning] {text}", flush=True)

    def start(self) -> None:
        from crog_ros.demo.client import ClientRunner

        if self.system is not None:
            self.log(f"starting {', '.join(NODES)} in ROS domain {self.domain} "
                     f"(logs in {self.report_dir / 'logs'})")
            self.system.start_all()
        self.runner = ClientRunner(self.domain)
        self.client = self.runner.node
        if self.args.lockstep:
            from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

            from crog_ros.nodes.lockstep import DEMO, StepClient

            self.stepper = StepClient(self.client, DEMO, MutuallyExclusiveCallbackGroup())
        if self.args.oracle_mask:
            from crog_ros.demo.oracle import OraclePerception

            self.log("oracle mask: loading the model in the demo to decode grasps on the "
                     "ground-truth masks")
            self.oracle = OraclePerception(self.client, self.args.checkpoint)
        self.wait_ready(list(NODES), self.args.startup_timeout)

    # what each node must have subscribed to before a trial starts: the executor reads the
    # depth frame of the grasp's own stamp, so a trial sent before its depth subscription is
    # up fails on a frame it never received
    READY_TOPICS = {"perception": ("/instruction",),
                    "grasp_executor": ("/crog/grasps", "/camera/depth/image_raw")}

    def _endpoints(self) -> dict[str, set]:
        return {n: set().union(*(self.client.subscriber_gids(t, n) for t in topics))
                for n, topics in self.READY_TOPICS.items()}

    def _ready(self, name: str, since: float, stale: dict) -> bool:
        """Up = the arm serves and renders frames after `since`; the others have subscribed
        with endpoints that are not among `stale` (those of a killed predecessor)."""
        c = self.client
        if name == "arm":
            return c.services_ready() and c.frames_since(since) > 0
        if name in self.READY_TOPICS:
            old = stale.get(name, set())
            fresh = all(c.subscriber_gids(t, name) - old for t in self.READY_TOPICS[name])
            return fresh and (name != "perception" or c.perception_listening())
        return True

    def wait_ready(self, names: list[str], timeout: float, since: float = 0.0,
                   stale: dict | None = None) -> None:
        t0 = time.monotonic()
        pending = list(names)
        while pending:
            if self.system is not None:
                dead = [n for n in self.system.crashed() if n in pending]
                if dead:
                    n = dead[0]
                    raise StartupFailure(f"{self.system.describe_exit(n)} during start-up:\n"
                                         f"{self.system.tail(n)}")
            pending = [n for n in pending if not self._ready(n, since, stale or {})]
            if not pending:
                break
            if time.monotonic() - t0 > timeout:
                raise StartupFailure(f"nodes not ready after {timeout:.0f} s: {pending}")
            time.sleep(0.25)
        self.log(f"ready: {', '.join(names)} ({time.monotonic() - t0:.1f} s)")

    def sim_now(self) -> float | None:
        """Simulated time: the lockstep simulation's own answer, else the newest frame's."""
        return self.stepper.step(0).time if self.stepper is not None else self.client.sim_time()

    def advance(self, seconds: float = 0.0, frames: int = 0, timeout: float = 30.0) -> bool:
        """Let simulated time pass: `seconds`, then until `frames` camera frames newer than
        the start were rendered, and wait until the newest arrived. In lockstep the demo steps
        the simulation itself (the number of steps depends on the simulation alone)."""
        c = self.client
        if self.stepper is None:
            t = (c.sim_time() or 0.0) + seconds - (1e-3 if seconds else 0.0)
            return c.wait_frames_after(t, max(1, frames), timeout=timeout)
        from crog_ros.nodes.lockstep import HEARTBEAT
        from crog_ros.sim.world import TIME_STEP

        start = self.stepper.step(0)
        state = self.stepper.step(round(seconds / TIME_STEP)) if seconds else start
        rendered = {state.last_frame} if state.last_frame > start.time + 1e-9 else set()
        while len(rendered) < frames:
            state = self.stepper.step(12)
            if state.last_frame > start.time + 1e-9:
                rendered.add(state.last_frame)
        arrived = c.wait_frames_after(state.last_frame - 1e-6, 1, timeout=timeout)
        # the paused arm node sends its newest frame again every 0.5 s: after this the other
        # nodes have it too, so perception answers on it and not on the one before
        time.sleep(HEARTBEAT + 0.2)
        return arrived

    def crash_check(self) -> str:
        if self.system is None:
            return ""
        dead = self.system.crashed()
        return "; ".join(self.system.describe_exit(n) for n in dead)

    def recover(self, names: list[str], why: str) -> None:
        """Restart nodes; the arm owns the clock, so its restart restarts everything."""
        if self.system is None:
            return
        if "arm" in names:
            names = list(NODES)
        self.log(f"restarting {', '.join(names)} ({why})")
        self.crashes.append({"time": time.time(), "nodes": names, "why": why})
        stale = self._endpoints()
        since = time.monotonic()
        for n in names:
            self.system.restart(n)
        try:
            self.wait_ready(names, self.args.startup_timeout, since, stale)
        except StartupFailure as err:
            self.log(f"restart failed: {err}")
            raise

    def close(self) -> dict:
        if self.runner is not None:
            self.runner.close()
            self.runner = None
        shutdown = {"domain_id": self.domain}
        if self.system is not None:
            self.system.stop_all()
            left = self.system.leftover_pids()
            shutdown["leftover_pids"] = left
            shutdown["processes"] = self.system.summary()
            time.sleep(0.5)
            shutdown["domain_free"] = not domain_in_use(self.domain)
            if left:
                self.log(f"WARNING: processes still running: {left}")
        return shutdown

    # -- one trial ------------------------------------------------------------------------
    def prepare(self, plan: S.TrialPlan, rec: S.TrialRecord):
        """Scene + instruction; returns (objects, seg, choice, start stamp) or raises."""
        from crog_ros.camera import touches_border
        from crog_ros.demo.instructions import choose_instruction, scene_graph

        c = self.client
        rng = np.random.default_rng([self.args.seed, plan.run_index, 7])
        last = "no attempt"
        for seed, n in plan.scene_attempts():
            ok, msg, _ = c.reset_scene(seed, n, plan.setup, [plan.category], plan.distractors,
                                       self.args.target_room)
            if not ok:
                last = f"reset refused: {msg}"
                continue
            if not self.advance(frames=2):
                raise RuntimeError("no camera frame after the scene reset")
            objects, seg = c.object_poses(with_segmentation=True)
            graph = scene_graph(objects, seg, self.catalog)
            # the target lies wholly in view: one cut by the image border is refused by the
            # executor (its size is unknown), which tests the check, not the pick
            in_view = [o for o in objects if not touches_border(seg == o.uid)]
            choice = choose_instruction(graph, in_view, plan.category, plan.families, rng,
                                        PHRASINGS[self.args.phrasing])
            if choice is None:
                last = f"no referring expression for a {plan.category} (seed {seed})"
                continue
            rec.seed, rec.num_objects = seed, len(objects)
            return objects, seg, choice, self.sim_now()
        raise RuntimeError(f"scene set-up failed after 5 attempts: {last}")

    def run_trial(self, plan: S.TrialPlan, allow_restart: bool = True, images: bool = True
                  ) -> S.TrialRecord:
        """One trial, always recorded: an unexpected error becomes an 'error' record."""
        t0 = time.monotonic()
        try:
            return self._trial(plan, allow_restart, images)
        except (StartupFailure, KeyboardInterrupt):
            raise
        except Exception as err:  # noqa: BLE001 - the run goes on; the log keeps the traceback
            import traceback

            traceback.print_exc()
            self.client.recorder = None
            return S.TrialRecord(setup=plan.setup, index=plan.index, seed=plan.seed,
                                 group=plan.group, category=plan.category,
                                 num_objects=plan.num_objects, outcome="error", failure="other",
                                 detail=f"demo error: {err!r}",
                                 wall_s=round(time.monotonic() - t0, 1))

    def _trial(self, plan: S.TrialPlan, allow_restart: bool, images: bool) -> S.TrialRecord:
        from crog_ros.demo.client import FrameRecorder, ServiceTimeout
        from crog_ros.demo.instructions import placed_objects

        c = self.client
        if allow_restart and self.system is not None:
            dead = self.system.crashed()
            if dead:  # died between trials: bring it back before this trial starts
                self.recover(dead, "; ".join(self.system.describe_exit(n) for n in dead))
        rec = S.TrialRecord(setup=plan.setup, index=plan.index, seed=plan.seed, group=plan.group,
                            category=plan.category, num_objects=plan.num_objects)
        t0 = time.monotonic()
        try:
            objects, seg, choice, sim0 = self.prepare(plan, rec)
        except (RuntimeError, ServiceTimeout, ValueError) as err:
            rec.outcome, rec.failure, rec.detail = "error", "other", f"set-up: {err}"
            rec.wall_s = time.monotonic() - t0
            crash = self.crash_check()
            if crash:
                rec.detail += f" ({crash})"
                if allow_restart:
                    self.recover(self.system.crashed() or list(NODES), crash)
            return rec
        rec.target_uid, rec.target_label = choice.target_uid, choice.label
        rec.instruction, rec.family, rec.program = choice.text, choice.family, choice.program

        record_gif = images and self.gif_path is None
        c.recorder = FrameRecorder() if record_gif else None
        if self.oracle is not None:
            rid = f"oracle-{plan.setup}-{plan.index:02d}"
            sent = self.oracle.send(choice.text, seg == choice.target_uid, rid)
            out = c.wait_outcome(choice.text, sent, self.args.timeout, check=self.crash_check,
                                 request_id=rid)
        else:
            sent = c.send(choice.text)
            out = c.wait_outcome(choice.text, sent, self.args.timeout, check=self.crash_check)
        recorder, c.recorder = c.recorder, None
        rec.request_id, rec.phases, rec.arm = out.request_id, out.phases, out.arm

        # Let the released object come to rest before reading the ground truth.
        if out.terminal is not None:
            self.advance(SETTLE_SIM_S, 1, timeout=10.0)

        restart: list[str] = []
        if out.crash:
            restart = self.system.crashed() if self.system else []
        elif out.timed_out and allow_restart and self.system is not None:
            late = c.wait_late_terminal(choice.text, sent, out.request_id, timeout=30.0)
            if late is None:
                seen = {(s.node, s.phase) for s in out.statuses}
                answered = ("perception", "perceived") in seen
                restart = ["grasp_executor"] if answered else ["perception"]

        final = None
        if not out.crash or "arm" not in restart:
            try:
                final, _ = c.object_poses(with_segmentation=False)
            except ServiceTimeout as err:
                rec.detail = f"ground truth unavailable: {err}"

        mask, overlay = c.answer_images(out.request_id) if out.request_id else (None, None)
        try:
            g = S.grounding(mask, seg, choice.target_uid)
        except ValueError as err:
            g = S.Grounding(False, 0, 0.0, 0.0)
            rec.detail = f"mask unusable: {err}"
        rec.grounded, rec.best_uid = g.grounded, g.best_uid
        rec.best_iou, rec.target_iou = round(g.best_iou, 3), round(g.target_iou, 3)

        target_in, others = False, []
        if final is not None:
            placed = placed_objects(final, self.catalog)
            target_in, rec.succeeded, others = S.placement(placed, choice.target_uid,
                                                           self.boxes, out.arm)
            for p in placed:
                if p.uid == choice.target_uid:
                    rec.target_final = [round(v, 3) for v in (*p.center, p.bottom_z)]
        term = out.terminal
        perception_failed = (term.reason if term is not None and term.node == "perception"
                             else None)
        exec_phase = term.phase if term is not None and term.node == "grasp_executor" else ""
        exec_reason = term.reason if exec_phase else ""
        rec.failure, detail = S.classify_failure(
            succeeded=rec.succeeded, grounded=rec.grounded, timed_out=out.timed_out,
            crash=out.crash, perception_failed=perception_failed, executor_phase=exec_phase,
            executor_reason=exec_reason, target_in_container=target_in,
            others_in_container=others)
        rec.detail = "; ".join(x for x in (detail, rec.detail) if x)
        rec.outcome = "succeeded" if rec.succeeded else "failed"
        rec.wall_s = round(time.monotonic() - t0, 1)
        sim1 = self.sim_now()
        rec.sim_s = round((sim1 - sim0), 1) if sim1 is not None and sim0 is not None else 0.0

        if images:
            self.save_images(rec, overlay, recorder)
        if restart and allow_restart:
            self.recover(restart, rec.detail or "hung request")
        return rec

    def save_images(self, rec: S.TrialRecord, overlay, recorder) -> None:
        from crog_ros.demo.images import annotate, write_gif, write_png

        base = overlay if overlay is not None else self.client.last_color()
        if base is not None:
            lines = [S.outcome_banner(rec), f"'{rec.instruction}'"]
            if rec.failure:
                lines.append(rec.detail[:100])
            name = f"overlays/{rec.setup}_{rec.index:02d}.png"
            write_png(self.report_dir / name, annotate(base, lines, rec.succeeded))
            rec.overlay = name
        if recorder is None or len(recorder.frames) < 3:
            return
        frames = recorder.frames
        if overlay is not None:  # open on what the robot was asked and what it saw
            import cv2

            h, w = frames[0].shape[:2]
            frames = [cv2.resize(overlay, (w, h), interpolation=cv2.INTER_AREA), *frames]
        if rec.succeeded:
            self.gif_path = write_gif(self.report_dir / "pick.gif", frames)
            self.log(f"GIF of a full pick: {self.gif_path}")
        elif "grasp_executor:executing" in rec.phases:
            self._attempt = (rec, frames)  # the GIF of last resort: a pick that was tried

    def write_attempt_gif(self) -> None:
        """No trial succeeded: keep the last executed attempt as attempt.gif."""
        if self.gif_path is None and self._attempt is not None:
            from crog_ros.demo.images import write_gif

            rec, frames = self._attempt
            self.gif_path = write_gif(self.report_dir / "attempt.gif", frames)
            self.log(f"no successful pick; GIF of a failed attempt ({rec.setup} #{rec.index}): "
                     f"{self.gif_path}")

    # -- modes ----------------------------------------------------------------------------
    def config(self) -> dict:
        a = self.args
        return {"trials": a.trials, "setups": self.setups, "seed": a.seed, "clean": a.clean,
                "real_time_factor": a.real_time_factor, "lockstep": bool(a.lockstep),
                "target_room": a.target_room, "timeout": a.timeout,
                "checkpoint": a.checkpoint or "default", "oracle_mask": bool(a.oracle_mask),
                "domain_id": self.domain,
                "node_parameters": self.node_params,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(self.started)),
                "duration_s": round(time.time() - self.started, 1)}

    def write_report(self, extra: dict | None = None) -> dict:
        images = {}
        if self.gif_path is not None:
            images[self.gif_path.stem] = self.gif_path.name
        for r in self.records[:4]:
            if r.overlay:
                images[f"{r.setup} #{r.index}"] = r.overlay
        report = S.build_report(self.records, self.config(), self.setups,
                                extra={"crashes": self.crashes,
                                       "gif": self.gif_path.name if self.gif_path else None,
                                       **(extra or {})})
        (self.report_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        (self.report_dir / "report.md").write_text(S.render_markdown(report, self.setups, images))
        return report

    def clear_images(self) -> None:
        """Images of an earlier run in the same folder would mix with this run's."""
        for old in [*self.report_dir.glob("overlays/*.png"), self.report_dir / "pick.gif",
                    self.report_dir / "attempt.gif"]:
            old.unlink(missing_ok=True)

    def run_benchmark(self) -> dict:
        if not self.args.no_images:
            self.clear_images()
        plans = S.plan_trials(self.setups, self.args.trials, self.args.seed,
                              self.catalog.categories)
        total = len(plans)
        for k, plan in enumerate(plans, 1):
            rec = self.run_trial(plan, images=not self.args.no_images)
            self.records.append(rec)
            status = "SUCCEEDED" if rec.succeeded else \
                f"failed [{S.FAILURES.get(rec.failure, rec.failure)}] {rec.detail[:80]}"
            ground = "yes" if rec.grounded else "no"
            self.log(f"{k}/{total} {plan.setup} #{plan.index} {plan.group}/{plan.category} "
                     f"[{rec.family}] '{rec.instruction}' -> grounded={ground}"
                     f" (IoU {rec.best_iou:.2f}) {status} ({rec.wall_s:.0f} s)")
            self.write_report()
        self.write_attempt_gif()
        return self.write_report()

    def run_soak(self, n: int) -> dict:
        per_setup = math.ceil(n / len(self.setups))
        plans = S.plan_trials(self.setups, per_setup, self.args.seed, self.catalog.categories)
        by_setup = [[p for p in plans if p.setup == s] for s in self.setups]
        order = [p for group in zip(*by_setup, strict=False) for p in group][:n]
        rss: dict[str, list] = {name: [] for name in NODES}
        outcomes: list[str] = []
        t0 = time.monotonic()
        warmup = max(5, n // 10)
        for k, plan in enumerate(order, 1):
            rec = self.run_trial(plan, allow_restart=False, images=False)
            if rec.failure == "timeout":
                outcomes.append("lost")
            elif rec.detail.startswith("crash"):
                outcomes.append("crash")
            else:
                outcomes.append(rec.outcome)
            self.records.append(rec)
            sample = self.system.rss_kb() if self.system else {}
            for name in NODES:
                rss[name].append(sample.get(name))
            if k % 10 == 0 or k == len(order):
                mb = ", ".join(f"{nm} {v / 1024:.0f} MB" for nm, v in sample.items() if v)
                self.log(f"soak {k}/{len(order)}: {outcomes.count('lost')} lost, "
                         f"{outcomes.count('succeeded')} succeeded; RSS {mb}")
            if outcomes[-1] == "crash":
                self.log(f"soak stopped: {rec.detail}")
                break
        summary = S.soak_summary({k: [v for v in vals if v is not None] for k, vals in rss.items()},
                                 outcomes, warmup)
        summary.update({"rss_kb": rss, "wall_s": round(time.monotonic() - t0, 1),
                        "config": self.config(),
                        "crashed": outcomes.count("crash") > 0})
        summary["passed"] = summary["passed"] and not summary["crashed"]
        (self.report_dir / "soak.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def run_interactive(self) -> None:
        from crog_ros.demo.instructions import placed_objects, scene_graph

        c = self.client
        setup, seed = self.setups[0], self.args.seed
        seg = None

        def reset(mode, sd):
            rng = np.random.default_rng(sd)
            n = int(rng.integers(5, 13))
            ok, msg, _ = c.reset_scene(sd, n, mode, [], 0)
            if not ok:
                print(f"reset refused: {msg}")
                return None
            self.advance(frames=2)
            objects, s = c.object_poses(with_segmentation=True)
            graph = scene_graph(objects, s, self.catalog)
            print(f"scene ({mode}, seed {sd}):")
            for o in objects:
                node = graph.node(o.uid)
                print(f"  uid {o.uid:2d}  {o.label:18s} {o.category:16s} {node.instance}"
                      f"{'' if node.pixels >= 250 else '  (hardly visible)'}")
            try:
                from crog_ros.data.expressions import generate_expression

                ex = generate_expression(graph, rng=rng)
                if ex is not None:
                    print(f"e.g.: {ex.text}")
            except ImportError:
                pass
            return s

        print("commands: reset [isolated|cluttered] [seed], objects, quit; anything else is an "
              "instruction")
        seg = reset(setup, seed)
        while True:
            try:
                line = input("instruction> ").strip()
            except EOFError:
                break
            if not line:
                continue
            words = line.split()
            if words[0] in ("quit", "exit", "q"):
                break
            if words[0] == "reset":
                setup = words[1] if len(words) > 1 and words[1] in S.SETUPS else setup
                seed = int(words[-1]) if words[-1].lstrip("-").isdigit() else seed + 1
                new = reset(setup, seed)
                seg = new if new is not None else seg
                continue
            if words[0] == "objects":
                objects, _ = c.object_poses(False)
                for o in objects:
                    print(f"  uid {o.uid:2d} {o.label:18s} at ({o.position[0]:+.2f}, "
                          f"{o.position[1]:+.2f}, {o.position[2]:+.2f})")
                continue
            sent = c.send(line)
            out = c.wait_outcome(line, sent, self.args.timeout, check=self.crash_check,
                                 on_status=_print_status)
            if out.timed_out:
                print("  (no answer before the timeout)")
            mask, _ = c.answer_images(out.request_id)
            if mask is not None and seg is not None:
                g = S.grounding(mask, seg, -1)
                objects, _ = c.object_poses(False)
                label = next((o.label for o in objects if o.uid == g.best_uid), "nothing")
                print(f"  mask is on {label} (IoU {g.best_iou:.2f})")
            if out.terminal is not None and out.terminal.node == "grasp_executor":
                self.advance(SETTLE_SIM_S, 1, timeout=10.0)
                objects, _ = c.object_poses(False)
                placed = placed_objects(objects, self.catalog)
                for arm, box in self.boxes.items():
                    inside = [p.label for p in placed if box.contains(p.center, p.bottom_z)]
                    if inside:
                        print(f"  {arm} container holds: {', '.join(inside)}")
            if out.crash:
                print(f"  {out.crash}")
                self.recover(self.system.crashed(), out.crash)


def _print_status(s) -> None:
    arm = f" {s.arm}" if s.arm else ""
    reason = f" - {s.reason}" if s.reason else ""
    print(f"  {s.node}: {s.phase}{arm}{reason}", flush=True)


def _on_sigterm(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1:
        raise SystemExit("table_cleaning: --trials must be >= 1")
    # Ctrl-C / SIGTERM end the run through the finally below, which reaps every node (a shell
    # may have started us with SIGINT ignored, so set the handler explicitly).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _on_sigterm)
    demo = Demo(args)
    rc = 0
    shutdown = {}
    try:
        demo.start()
        if args.interactive:
            demo.run_interactive()
        elif args.soak is not None:
            summary = demo.run_soak(args.soak)
            worst = summary["max_growth_pct"]
            demo.log(f"soak: {summary['instructions']} instructions, {summary['lost']} lost, "
                     f"max RSS growth after warm-up "
                     f"{'n/a' if worst is None else f'{worst:.1f}%'} -> "
                     f"{'PASS' if summary['passed'] else 'FAIL'} "
                     f"({demo.report_dir / 'soak.json'})")
        else:
            report = demo.run_benchmark()
            print()
            print(S.render_table(report, demo.setups))
            print()
            demo.log(f"report: {demo.report_dir / 'report.json'}, "
                     f"{demo.report_dir / 'report.md'}")
    except StartupFailure as err:
        demo.log(f"cannot run: {err}")
        rc = 1
    except KeyboardInterrupt:
        demo.log("interrupted: stopping the nodes")
        rc = 130
    finally:
        shutdown = demo.close()
        if demo.records and not args.interactive and args.soak is None:
            demo.write_report({"shutdown": shutdown})
        elif args.soak is not None and (demo.report_dir / "soak.json").exists():
            soak = json.loads((demo.report_dir / "soak.json").read_text())
            soak["shutdown"] = shutdown
            (demo.report_dir / "soak.json").write_text(json.dumps(soak, indent=2) + "\n")
        if shutdown.get("leftover_pids"):
            rc = rc or 1
    return rc


if __name__ == "__main__":
    sys.exit(main())

