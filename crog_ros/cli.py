"""`crog`: one command-line program for everything that is not a ROS node.

Each subcommand lives next to the code it drives and exposes `add_parser(subparsers)`; the
modules are imported lazily so `crog --help` stays fast and a broken optional part does not
take the others down.
"""
import argparse
import importlib
import sys

# Modules providing add_parser(subparsers), each adding its subcommand with `func` set:
# crog data | train | evaluate | fit-selector | predict.
SUBCOMMAND_MODULES = (
    "crog_ros.data.cli",
    "crog_ros.model.train",
    "crog_ros.model.evaluate",
    "crog_ros.model.fit_selector",
    "crog_ros.model.predict",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crog",
        description="CROG referring grasp synthesis: dataset generation, training, evaluation "
        "and offline prediction. The ROS nodes are started with `ros2 run crog_ros <node>`.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMAND_MODULES:
        try:
            importlib.import_module(module).add_parser(sub)
        except ModuleNotFoundError as err:
            if err.name != module:
                raise
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"crog {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
