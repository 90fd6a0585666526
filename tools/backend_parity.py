"""Backend parity on a dataset split: masks and grasps of every exported backend against
torch's (model/parity.py: IoU >= 0.99, best-grasp centre <= 2 px on every sample), on the
split's first N samples. tests/test_backends.py runs the same check on generated scenes.
Prints JSON (and writes it to --out); exit 1 when a backend misses the tolerance.

    .venv/bin/python tools/backend_parity.py --data data/synth --split test --samples 50
        [--checkpoint models/crog_cpu_default.pt] [--backends onnxruntime openvino]
        [--threads 2] [--out parity.json]

The dataset is only read. Exports go to the export cache (model/backends.py), or --exported.
"""
import argparse
import json
import sys
from pathlib import Path

from crog_ros.data.ocid import OCIDVLGDataset
from crog_ros.model.backends import available_backends
from crog_ros.model.parity import parity
from crog_ros.model.predictor import Predictor


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--version", default="multiple")
    ap.add_argument("--samples", type=int, default=50, help="the split's first N samples")
    ap.add_argument("--checkpoint", default=None, help="default: the shipped model")
    ap.add_argument("--backends", nargs="*", default=None,
                    help="compared with torch (default: every installed one)")
    ap.add_argument("--exported", default=None, help="ONNX export of --checkpoint")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    names = [b for b in (args.backends or available_backends()) if b != "torch"]
    if not names:
        ap.error("no backend besides torch is installed (pip install -e '.[fast]')")
    base = OCIDVLGDataset(args.data, args.split, args.version, with_grasp_masks=False,
                          with_depth=False)
    n = min(args.samples, len(base))
    preds = {"torch": Predictor.load(args.checkpoint, num_threads=args.threads)}
    for name in names:
        preds[name] = Predictor.load(args.checkpoint, backend=name, exported=args.exported,
                                     num_threads=args.threads)
    samples = ((base[i]["img"], base[i]["sentence"]) for i in range(n))
    report = parity(preds, samples)
    report.update(data=str(Path(args.data)), split=args.split, version=args.version,
                  checkpoint=str(preds["torch"].path))
    text = json.dumps(report, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0 if all(r["ok"] for r in report["backends"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
