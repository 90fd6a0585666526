"""The table-cleaning demo end to end (short run) plus its CLI and launch file.

The short run starts the real arm, perception and grasp_executor processes over DDS (private
domain, loopback) and checks the contract of the report, not success rates: report.json has the
paper-table keys per setup, every trial has an outcome, and every process was reaped with no DDS
participant left in the domain.
"""
import importlib.util
import json
import sys
import types
from pathlib import Path

import pytest

from crog_ros.demo.system import domain_in_use

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CHECKPOINT = REPO / "models" / "crog_cpu_default.pt"


def _missing() -> str:
    missing = [str(p) for p in (BIN / "arm", BIN / "grasp_executor", CHECKPOINT)
               if not p.exists()]
    return ", ".join(missing)


@pytest.mark.skipif(bool(_missing()), reason=f"demo needs the arm node and the shipped default "
                                              f"checkpoint; missing: {_missing()}")
def test_short_demo_run_writes_a_complete_report(ros, tmp_path):
    report_dir = tmp_path / "demo"
    proc = ros.start([str(BIN / "table_cleaning"), "--trials", "1",
                      "--setups", "isolated,cluttered", "--timeout", "90", "--seed", "1",
                      "--startup-timeout", "180", "--report", str(report_dir),
                      "--domain-id", str(ros.domain_id)], cwd=str(tmp_path))
    rc, _, _ = ros.wait(proc, timeout=600)
    out = ros.log(proc)
    assert rc == 0, f"demo failed (rc {rc}):\n{out[-6000:]}"
    assert "Isolated - Ground.Acc." in out and "Cluttered - Succ.Rate" in out

    report = json.loads((report_dir / "report.json").read_text())
    for setup in ("isolated", "cluttered"):
        entry = report[setup]
        assert {"trials", "ground_acc", "succ_rate", "per_category", "failures"} <= set(entry)
        assert entry["trials"] == 1
        assert 0.0 <= entry["ground_acc"] <= 100.0 and 0.0 <= entry["succ_rate"] <= 100.0
        assert sum(v["trials"] for v in entry["per_category"].values()) == 1
    log = report["trial_log"]
    assert len(log) == 2
    for trial in log:
        assert trial["outcome"] in ("succeeded", "failed"), trial
        assert trial["instruction"] and trial["request_id"], trial
        assert (trial["failure"] is None) == trial["succeeded"], trial
    assert (report_dir / "report.md").read_text().startswith("# Table-cleaning demo report")
    assert list((report_dir / "overlays").glob("*.png"))

    shutdown = report["shutdown"]
    assert shutdown["leftover_pids"] == []
    for node in ("arm", "perception", "grasp_executor"):
        for pid in shutdown["processes"][node]["pids"]:
            assert not Path(f"/proc/{pid}").exists() or \
                Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    assert shutdown["domain_free"] and not domain_in_use(ros.domain_id)


@pytest.mark.skipif(bool(_missing()), reason=f"demo needs the arm node and the shipped default "
                                              f"checkpoint; missing: {_missing()}")
def test_oracle_mask_lockstep_run_hands_the_true_mask_over_and_repeats_exactly(ros, tmp_path):
    """`--oracle-mask`: the demo plays perception with the target's ground-truth mask, so the
    trial is grounded on the target exactly and whatever happens next is execution's.
    `--lockstep`: the same seed run again by a fresh system gives the same trial, answer,
    phases, outcome, reason, simulated time and the target where the first run left it; only
    the wall time may differ."""
    logs = []
    for run in ("first", "second"):
        report_dir = tmp_path / run
        proc = ros.start([str(BIN / "table_cleaning"), "--oracle-mask", "--lockstep",
                          "--trials", "1", "--setups", "isolated", "--timeout", "120",
                          "--seed", "2", "--no-images", "--startup-timeout", "180",
                          "--report", str(report_dir), "--domain-id", str(ros.domain_id)],
                         cwd=str(tmp_path))
        rc, _, _ = ros.wait(proc, timeout=600)
        out = ros.log(proc)
        assert rc == 0, f"{run} run failed (rc {rc}):\n{out[-6000:]}"
        assert "demo error" not in out
        report = json.loads((report_dir / "report.json").read_text())
        assert report["config"]["lockstep"] is True
        logs.append([{k: v for k, v in t.items() if k != "wall_s"}
                     for t in report["trial_log"]])
    (trial,) = logs[0]
    assert trial["grounded"] and trial["best_iou"] == pytest.approx(1.0, abs=1e-6), trial
    assert trial["failure"] in (None, "no_valid_grasp", "ik", "grasp_slip"), trial
    assert trial["phases"] and trial["sim_s"] > 0, trial
    assert "execution alone" in (report_dir / "report.md").read_text()
    assert logs[0] == logs[1]


def test_cli_help_lists_the_options():
    from crog_ros.demo.table_cleaning import build_parser

    text = build_parser().format_help()
    for opt in ("--trials", "--setups", "--seed", "--report", "--real-time-factor", "--timeout",
                "--interactive", "--checkpoint", "--soak", "--domain-id", "--attach", "--clean",
                "--phrasing"):
        assert opt in text
    args = build_parser().parse_args([])
    assert args.trials >= 1 and args.report == "docs/demo" and args.soak is None
    assert build_parser().parse_args(["--soak"]).soak == 200


def test_launch_file_starts_the_three_nodes_with_the_demo_parameters(monkeypatch):
    """launch/launch_ros are not installable here: run the launch file against stand-ins that
    record what it builds."""
    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    fakes = {
        "launch": types.SimpleNamespace(LaunchDescription=Recorder),
        "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=Recorder),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=Recorder),
        "launch_ros": types.SimpleNamespace(),
        "launch_ros.actions": types.SimpleNamespace(Node=Recorder),
        "launch_ros.parameter_descriptions": types.SimpleNamespace(ParameterValue=Recorder),
    }
    for name, module in fakes.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("table_cleaning_launch",
                                                  REPO / "launch" / "table_cleaning.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    entities = ld.args[0]
    nodes = [e for e in entities if "executable" in e.kwargs]
    assert [n.kwargs["executable"] for n in nodes] == ["arm", "perception", "grasp_executor"]
    assert all(n.kwargs["package"] == "crog_ros" for n in nodes)
    params = {n.kwargs["executable"]: n.kwargs["parameters"][0] for n in nodes}
    assert params["arm"]["use_sim_time"] is False and params["arm"]["publish_clock"] is True
    assert params["perception"]["use_sim_time"] is True
    assert params["grasp_executor"]["use_sim_time"] is True
    declared = {e.args[0] for e in entities if "executable" not in e.kwargs}
    assert declared == {"real_time_factor", "checkpoint"}
