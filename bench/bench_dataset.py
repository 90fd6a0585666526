"""Dataset generation throughput: scenes/s and samples (expressions)/s of `crog data generate`.

    .venv/bin/python bench/bench_dataset.py [--scenes 60] [--workers 2] [--seed 0]

Generates into a temporary folder (deleted afterwards), prints one JSON object and writes
bench/results/dataset_generation.json. The time includes the worker start-up and every
file written; it extrapolates to the 1,763 scenes of OCID-VLG.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import emit, machine  # noqa: E402 (bench/ is sys.path[0])

from crog_ros.data.generate import GenerationParams, generate  # noqa: E402

OCID_VLG_SCENES = 1763


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=60)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", default="mixed")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        card = generate(Path(tmp) / "set", GenerationParams(scenes=args.scenes, seed=args.seed,
                                                            mode=args.mode),
                        workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
    samples = sum(v for k, v in card["counts"]["expressions"].items() if k.startswith("multiple"))
    result = {
        "scenes": args.scenes,
        "workers": args.workers,
        "mode": args.mode,
        "seconds": round(wall, 2),
        "scenes_per_s": round(args.scenes / wall, 2),
        "samples_per_s": round(samples / wall, 2),
        "seconds_per_scene_per_worker": round(wall * args.workers / args.scenes, 3),
        "projected_minutes_for_1763_scenes": round(OCID_VLG_SCENES * wall / args.scenes / 60, 1),
        "machine": machine(),
    }
    emit("dataset_generation", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
