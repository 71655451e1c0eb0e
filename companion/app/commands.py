"""The live commands on the ``slalom`` command line: ``run``, ``demo`` and ``calibrate``, each
its options parsed into its typed options object and handed to its module."""

from __future__ import annotations

import argparse

from companion.app.calibrate_command import cmd_calibrate
from companion.app.demo import cmd_demo
from companion.app.options import (
    CalibrateOptions,
    DemoOptions,
    RunOptions,
    add_calibrate_parser,
    add_demo_parser,
    add_run_parser,
)
from companion.app.run import cmd_run

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """``slalom run``, ``slalom demo`` and ``slalom calibrate``."""
    add_run_parser(sub, lambda args: cmd_run(RunOptions.from_args(args)))
    add_demo_parser(sub, lambda args: cmd_demo(DemoOptions.from_args(args)))
    add_calibrate_parser(sub, lambda args: cmd_calibrate(CalibrateOptions.from_args(args)))
