"""`crog`: one command-line program for everything that is not a ROS node.

Each subcommand lives next to the code it drives and exposes `add_parser(subparsers)`. Only the
module of the subcommand being run is imported (`crog --help` lists them without loading torch
or OpenCV), so the program starts fast and a broken optional part does not take the others down.
"""
import argparse
import importlib
import sys

# name -> (module providing add_parser(subparsers), one-line help for `crog --help`)
SUBCOMMANDS = {
    "data": ("crog_ros.data.cli", "generate, inspect and report synthetic OCID-VLG datasets"),
    "train": ("crog_ros.model.train", "train a CROG preset by its one-command recipe"),
    "evaluate": ("crog_ros.model.evaluate", "evaluate a checkpoint on a dataset split"),
    "fit-selector": ("crog_ros.model.fit_selector", "refit the object selector of a network"),
    "predict": ("crog_ros.model.predict", "run a checkpoint on one RGB image and a text"),
    "export": ("crog_ros.model.export", "export a checkpoint's network (ONNX) for the "
               "onnxruntime / openvino backends"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser, with the full arguments of ``command`` only (the others as names)."""
    parser = argparse.ArgumentParser(
        prog="crog",
        description="CROG referring grasp synthesis: dataset generation, training, evaluation "
        "and offline prediction. The ROS nodes are started with `ros2 run crog_ros <node>`.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, help_text) in SUBCOMMANDS.items():
        if name == command:
            importlib.import_module(module).add_parser(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command if command in SUBCOMMANDS else None).parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"crog {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
