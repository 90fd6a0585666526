"""The ablation table: the one-command recipe once per row, each with one switch changed and the
same shortened budget, then `crog evaluate` on the test split.

    .venv/bin/python tools/ablations.py --data data/synth --epochs 2     # or: make ablations
    .venv/bin/python tools/ablations.py --data data/synth --epochs 2 --rows "full model"

The budget is a number of epochs (``--epochs``: machine-independent, so rows run on different
machines or in different sessions belong in one table) or minutes of the network stage
(``--budget-min``). Finished rows are kept in OUT/ablations.json under their budget: a later
run with the same budget skips them and adds the missing ones, so the table can be filled a
few rows at a time. An interrupted training continues with ``--resume`` from RUNS/<row>/.
Writes OUT/ablations.{json,md}; the model card embeds the Markdown table next to the paper's
Table 3.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from tqdm import tqdm

NO_SELECTOR = ["recipe.selector_epochs=0"]
# Every row starts from the paper's network, with the vision-language decoder: crog-cpu ships
# without it (models/README.md), which is the decoder row's network
PAPER_NETWORK = ["model.use_decoder=true"]
# (row name, --set switches on top); "without category" removes what is built on it as well
ROWS = (
    ("full model", []),
    ("w/o vision-language decoder", ["model.use_decoder=false"]),
    ("w/o grasp loss (mask only)", ["model.use_grasp=false"]),
    ("w/o category context (and instance, spatial, selector)",
     ["model.category_prior=false", "model.instance_prior=false", "model.spatial_prior=false",
      "recipe.selector_epochs=0"]),
    ("w/o instance context", ["model.instance_prior=false"]),
    ("w/o spatial context", ["model.spatial_prior=false"]),
    ("with the language prior", ["model.language_prior=true"]),
    ("w/o object selector", NO_SELECTOR),
)
# The paper's Table 3 (OCID-VLG, CROG RN50 from CLIP): RIS IoU / RGS J@1; "-" = not reported
PAPER = {"full model": (81.1, 77.2), "w/o vision-language decoder": (78.2, 72.3),
         "w/o grasp loss (mask only)": (79.3, None), "w/o CLIP init": (73.9, 71.0),
         "w/o contrastive": (None, 73.4)}
FAMILIES = ("name", "attribute", "relation", "location", "mixed")


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_")[:40]


def crog(*args: str) -> None:
    cmd = [str(Path(sys.executable).parent / "crog"), *args]
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True)


def budget_switches(args) -> list[str]:
    """The shortened budget as recipe overrides: the shipped recipe's lr decay moves with the
    epochs as the time budget moves it (crog-cpu: after epoch 6 of 8)."""
    selector = ([f"recipe.selector_epochs={args.selector_epochs}"]
                if args.selector_epochs is not None else [])
    if args.epochs:
        decay = max(1, round(args.epochs * 6 / 8))
        return [f"recipe.epochs={args.epochs}", f"recipe.milestones={decay}",
                "recipe.time_budget_min=0", *selector]
    return [f"recipe.time_budget_min={args.budget_min:g}", *selector]


def budget_key(args) -> str:
    key = f"epochs={args.epochs}" if args.epochs else f"time_budget_min={args.budget_min:g}"
    if args.selector_epochs is not None:
        key += f", selector_epochs={args.selector_epochs}"
    return key


def run_row(name, switches, args) -> dict:
    run = Path(args.runs) / slug(name)
    result = run / "test.json"
    full = Path(args.runs) / slug(ROWS[0][0]) / "model.pt"
    if switches == NO_SELECTOR and full.is_file() and not result.is_file():
        # training is bit-identical for a seed (tests/test_train_cli.py), so this row's
        # network is the full model's: evaluate that one without its selector
        run.mkdir(parents=True, exist_ok=True)
        crog("evaluate", "--checkpoint", str(full), "--no-selector", "--data", args.data,
             "--split", "test", "--out", str(result))
    if not result.is_file():
        sets = [a for s in [*budget_switches(args), *PAPER_NETWORK, *switches]
                for a in ("--set", s)]
        resume = ["--resume"] if (run / "last.pt").is_file() else []
        crog("train", "--preset", args.preset, "--data", args.data, "--out", str(run),
             "--seed", str(args.seed), "--no-progress", *sets, *resume)
        crog("evaluate", "--checkpoint", str(run / "model.pt"), "--data", args.data,
             "--split", "test", "--out", str(result))
    return json.loads(result.read_text())


def table(rows: dict, budget: str) -> str:
    def f(v):
        return "-" if v is None else f"{v:.1f}"

    head = ("| row | mIoU | Pr@50 | J@1 | J@Any | " + " | ".join(FAMILIES)
            + " | paper IoU / J@1 |")
    lines = [f"Every row: `crog train --preset crog-cpu` with the budget `{budget}` and the "
             "row's switch, then `crog evaluate` on the test split; per-family columns are "
             "mIoU; `not run` rows are still to be trained. The w/o object selector row is "
             "the full model's network evaluated without its selector (`crog evaluate "
             "--no-selector`): training is bit-identical for a seed, so its own run would "
             "train the same network.", "", head,
             "|" + "---|" * (6 + len(FAMILIES))]
    for name, _ in ROWS:
        res = rows.get(name)
        if res is None:
            lines.append(f"| {name} | not run |" + " |" * (4 + len(FAMILIES)))
            continue
        fam = res.get("per_family", {})
        paper = PAPER.get(name)
        lines.append(f"| {name} | {f(res['miou'])} | {f(res['precision']['0.5'])} | "
                     f"{f(res['j_at_1'])} | {f(res['j_at_any'])} | "
                     + " | ".join(f((fam.get(k) or {}).get("miou")) for k in FAMILIES)
                     + f" | {f(paper[0]) + ' / ' + f(paper[1]) if paper else ''} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="dataset root (the shipped model's set)")
    ap.add_argument("--preset", default="crog-cpu")
    budget = ap.add_mutually_exclusive_group(required=True)
    budget.add_argument("--epochs", type=int, help="network epochs per row")
    budget.add_argument("--budget-min", type=float, help="network-stage minutes per row")
    ap.add_argument("--selector-epochs", type=int, default=None,
                    help="object selector epochs per row (default: the preset's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", default="runs/ablations")
    ap.add_argument("--out", default="docs/ablations")
    ap.add_argument("--rows", nargs="*", default=None, choices=[r[0] for r in ROWS],
                    metavar="ROW", help="row names (default: every row); rows already in "
                                        "OUT for this budget are skipped")
    args = ap.parse_args(argv)
    if args.epochs is not None and args.epochs < 1:
        ap.error("--epochs must be at least 1")
    out = Path(args.out)
    book_path = out / "ablations.json"
    book = json.loads(book_path.read_text()) if book_path.is_file() else {}
    key = budget_key(args)
    entry = book.setdefault(key, {"preset": args.preset, "seed": args.seed, "rows": {}})
    if (entry["preset"], entry["seed"]) != (args.preset, args.seed):
        ap.error(f"{book_path} holds budget {key} for preset {entry['preset']} seed "
                 f"{entry['seed']}: use another --out")
    done = entry["rows"]
    picked = [r for r in ROWS if r[0] not in done and (args.rows is None or r[0] in args.rows)]
    out.mkdir(parents=True, exist_ok=True)
    def write() -> str:
        book_path.write_text(json.dumps(book, indent=2))
        text = table({n: r["test"] for n, r in done.items()}, key)
        (out / "ablations.md").write_text(text)
        return text

    for name, switches in tqdm(picked, desc="ablation rows", unit="row"):
        done[name] = {"switches": switches, "test": run_row(name, switches, args)}
        write()  # a finished row is never lost
    print(write())
    return 0


if __name__ == "__main__":
    sys.exit(main())
