"""Record the training split's whole words in a checkpoint that recorded only its token ids
(checkpoints written before words were recorded; a training records them itself).

    .venv/bin/python tools/record_vocabulary_words.py models/crog_cpu_default.pt --data data/synth

The words are read from the same training split the checkpoint's vocabulary came from, and the
token ids of that split must equal the recorded ones exactly: a checkpoint is never given the
words of other data. The checkpoint is rewritten atomically; nothing else in it changes.
"""
import argparse
import sys

from crog_ros.model.checkpoint import (
    model_from_checkpoint,
    update_checkpoint,
    vocabulary_from_checkpoint,
)
from crog_ros.model.datasets import open_split
from crog_ros.model.vocab import Vocabulary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--data", required=True, help="the dataset the checkpoint was trained on")
    ap.add_argument("--version", default="multiple")
    args = ap.parse_args(argv)
    _, cfg, ckpt = model_from_checkpoint(args.checkpoint)
    recorded = vocabulary_from_checkpoint(ckpt)
    if recorded is None:
        print(f"{args.checkpoint}: records no training vocabulary at all", file=sys.stderr)
        return 1
    seen = Vocabulary.from_tokens(open_split(args.data, "train", args.version, cfg).tokens)
    if seen.to_list() != recorded.to_list():
        print(f"{args.data}: its training split's tokens ({len(seen)}) are not the "
              f"checkpoint's recorded vocabulary ({len(recorded)}): not the data it was trained "
              "on", file=sys.stderr)
        return 1
    update_checkpoint(args.checkpoint, vocabulary_words=seen.words_list())
    print(f"{args.checkpoint}: {len(seen.words)} training words recorded")
    return 0


if __name__ == "__main__":
    sys.exit(main())
