"""The ``railmr`` command line: one entry point, sub-commands contributed by each package.

Each package that offers commands has a module with ``register(subparsers)`` that adds
its sub-parsers and sets ``func`` on them (``args.func(args)`` returns the exit code).
Heavy imports happen inside the command functions, so ``railmr --help`` is fast.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

#: Modules whose ``register(subparsers)`` contributes sub-commands, in help order.
COMMAND_MODULES = (
    "railmr_bringup.commands_plant",     # modes, sim, compare, track
    "railmr_damper.cli",                 # damper loops | identify | train-anfis
    "railmr_controller.cli",             # control synth
    "railmr_bringup.commands_graph",     # launch, replay, report
    "railmr_bringup.commands_record",    # record, replay, report, bag
)


def set_ros_defaults() -> None:
    """Keep DDS on this host unless the user chose otherwise (networking rule)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="railmr",
        description="Semi-active H-infinity MR-damper lateral suspension of a high-speed railway "
                    "vehicle (Zong et al.): simulation, damper models, controllers, ROS 2 graph.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue  # that part of railmr is not built yet
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    set_ros_defaults()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("railmr: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # clear one-line errors for expected failures
        from railmr_msgs_py.errors import is_user_error
        if is_user_error(exc):
            print(f"railmr {args.command}: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
