"""tools/pick_sweep.py: the oracle's trial plans picked in one process (real PyBullet, real IK,
the executor's domain code); settings are validated before anything runs."""
import json
import subprocess
import sys
from pathlib import Path

from crog_ros.demo import scoring
from crog_ros.sim.catalog import Catalog

TOOL = Path(__file__).resolve().parents[1] / "tools" / "pick_sweep.py"


def sweep(*args):
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True,
                          timeout=600)


def test_one_geometric_trial_picks_the_planned_target(tmp_path):
    run = sweep("--trials", "1", "--setups", "isolated", "--grasps", "geometric",
                "--set", "check.min_candidates=5", "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads((tmp_path / "sweep.json").read_text())
    plan = scoring.plan_trials(["isolated"], 1, 0, Catalog.load().categories)[0]
    (trial,) = result["trials"]
    # the demo's scene: the plan's seed, or a fallback when that one has no room to spare
    assert trial["seed"] in [seed for seed, _ in plan.scene_attempts()]
    assert trial["mode"] == "isolated"
    assert trial["target"].rsplit("_", 1)[0] == plan.category
    assert trial["outcome"] in ("succeeded", "failed")
    # the request's own rows (here the mask's geometric grasps) come first
    assert trial["attempts"] and trial["attempts"][0]["source"] == "network"
    s = result["summary"]["isolated"]
    assert s["trials"] == 1 and s["succeeded"] == (trial["outcome"] == "succeeded")
    assert "| isolated |" in (tmp_path / "sweep.md").read_text()


def test_an_unknown_setting_is_refused_before_any_trial(tmp_path):
    run = sweep("--trials", "1", "--set", "check.no_such_field=1", "--out", str(tmp_path))
    assert run.returncode == 2
    assert "no such field" in run.stderr
    assert not (tmp_path / "sweep.json").exists()
