"""tools/ablations.py: real crog-tiny trainings on a fake OCID-VLG folder; rows of one budget
accumulate in OUT/ablations.json across runs and are never retrained."""
import json
import subprocess
import sys
from pathlib import Path

from crog_ros.model.fake import write_fake_ocid

TOOL = Path(__file__).resolve().parents[1] / "tools" / "ablations.py"


def ablations(*args):
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True,
                          timeout=600)


def test_rows_of_one_budget_accumulate_and_are_not_retrained(tmp_path):
    data = write_fake_ocid(tmp_path / "data", {"train": 8, "val": 4, "test": 4})
    common = ["--data", str(data), "--preset", "crog-tiny", "--epochs", "1",
              "--selector-epochs", "0", "--out", str(tmp_path / "out")]
    first = ablations(*common, "--runs", str(tmp_path / "runs1"),
                      "--rows", "full model", "w/o grasp loss (mask only)")
    assert first.returncode == 0, first.stderr[-3000:]
    book = json.loads((tmp_path / "out" / "ablations.json").read_text())
    rows = book["epochs=1, selector_epochs=0"]["rows"]
    assert sorted(rows) == ["full model", "w/o grasp loss (mask only)"]
    assert rows["w/o grasp loss (mask only)"]["switches"] == ["model.use_grasp=false"]
    recipe = json.loads((tmp_path / "runs1" / "full_model" / "config.json").read_text()
                        )["config"]["recipe"]
    assert recipe["epochs"] == 1 and recipe["time_budget_min"] == 0
    assert recipe["selector_epochs"] == 0

    # a second run asking for a finished row trains nothing and keeps both rows
    again = ablations(*common, "--runs", str(tmp_path / "runs2"), "--rows", "full model")
    assert again.returncode == 0, again.stderr[-3000:]
    assert not (tmp_path / "runs2").exists()
    table = (tmp_path / "out" / "ablations.md").read_text()
    assert "`epochs=1, selector_epochs=0`" in table
    assert table.count("| not run |") == 6  # the 8 rows less the two trained
    assert "| full model | " in table and "| full model | not run" not in table

    # w/o object selector: the full model's network, evaluated without its selector
    third = ablations(*common, "--runs", str(tmp_path / "runs1"), "--rows", "w/o object selector")
    assert third.returncode == 0, third.stderr[-3000:]
    assert "--no-selector" in third.stderr
    assert not (tmp_path / "runs1" / "w_o_object_selector" / "model.pt").exists()
    rows = json.loads((tmp_path / "out" / "ablations.json").read_text()
                      )["epochs=1, selector_epochs=0"]["rows"]
    assert len(rows) == 3 and rows["w/o object selector"]["test"]["miou"] >= 0


def test_a_budget_is_required_and_rows_are_checked(tmp_path):
    none = ablations("--data", str(tmp_path))
    assert none.returncode == 2 and "--epochs" in none.stderr
    bad = ablations("--data", str(tmp_path), "--epochs", "1", "--rows", "w/o everything")
    assert bad.returncode == 2 and "invalid choice" in bad.stderr
