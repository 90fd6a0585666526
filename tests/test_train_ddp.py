"""`crog train` under torchrun: two gloo processes on CPU, weights stay in sync."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from crog_ros.model.fake import write_fake_ocid

TORCHRUN = Path(sys.executable).with_name("torchrun")


@pytest.mark.skipif(not TORCHRUN.exists() and shutil.which("torchrun") is None,
                    reason="torchrun not installed")
def test_torchrun_two_processes(tmp_path):
    data = write_fake_ocid(tmp_path / "data", {"train": 8, "val": 2, "test": 2})
    out = tmp_path / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [str(TORCHRUN if TORCHRUN.exists() else shutil.which("torchrun")),
           "--standalone", "--nproc_per_node", "2", "-m", "crog_ros.cli", "train",
           "--data", str(data), "--preset", "crog-tiny", "--epochs", "2", "--batch-size", "4",
           "--out", str(out), "--val-samples", "2", "--device", "cpu", "--no-progress",
           "--threads", "1", "--per-image", "2"]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    ranks = summary["ranks"]
    assert [r["rank"] for r in ranks] == [0, 1]
    assert ranks[0]["pid"] != ranks[1]["pid"]
    assert all(r["steps"] == 4 for r in ranks)  # 8 samples / (2 ranks x 2) = 2 steps x 2 epochs
    assert summary["in_sync"] is True
    assert summary["world_size"] == 2
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()
    assert (out / "log.csv").read_text().count("\n") == 3  # header + 2 epochs
