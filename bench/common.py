"""What every benchmark shares: the machine description and writing the one JSON result."""
from __future__ import annotations

import json
import os
import platform
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine(**extra) -> dict:
    """CPU, OS and load of this run (load matters: the figures are wall-clock times)."""
    return {"platform": platform.platform(), "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "load_avg_1min": round(os.getloadavg()[0], 2), **extra}


def emit(name: str, result: dict) -> dict:
    """Print `result` (with the benchmark name first) as JSON and save bench/results/NAME.json."""
    result = {"benchmark": name, **{k: v for k, v in result.items() if k != "benchmark"}}
    text = json.dumps(result, indent=1, default=float)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(text + "\n")
    return result
