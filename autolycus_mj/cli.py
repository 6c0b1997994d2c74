"""The ``autolycus-mj`` command line. Each feature module registers its own subcommands.

A module in :data:`COMMAND_MODULES` exposes ``register(subparsers)``, adding subparsers whose ``func``
takes the parsed namespace and returns an exit code. Those modules must import cheaply: heavy imports
(torch, stable-baselines3, rerun) happen inside the command functions.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMAND_MODULES: tuple[str, ...] = (
    "autolycus_mj.demo",  # demo
    "autolycus_mj.maneuvers",  # simulate, validate
    "autolycus_mj.mass_properties",  # model, strip-theory
    "autolycus_mj.envs.cli",  # evaluate
    "autolycus_mj.training.cli",  # train
    "autolycus_mj.visualization",  # view
    "autolycus_mj.identification.cli",  # fit, diagnose, synth
)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="autolycus-mj",
        description="The Autolycus AUV in MuJoCo: maneuvers, validation, tasks, training, identification.",
    )
    parser.add_argument("--version", action="version", version=f"autolycus-mj {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # feature not present in this build
            raise
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, KeyError, FileNotFoundError, RuntimeError) as exc:
        if getattr(args, "debug", False):
            raise
        print(f"autolycus-mj {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
