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
    "autolycus_mj.sweep.cli",  # sweep train|diagnose|design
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
    _register_convert(sub)
    return parser


def cmd_convert(args: argparse.Namespace) -> int:
    """Convert a recording between CSV, Parquet and ROS 2 bags (by the file suffixes)."""
    from pathlib import Path

    from .recording import read_recording
    from .rosbag import is_bag, read_bag, write_bag

    src, dst = Path(args.input), Path(args.output)
    if src.resolve() == dst.resolve():
        raise ValueError(f"{dst}: the output is the input")
    if args.mapping and not is_bag(src):
        raise ValueError(f"--mapping {args.mapping}: only a ROS 2 bag input uses a mapping; {src} is not a bag")
    rec = read_bag(src, args.mapping) if is_bag(src) else read_recording(src)
    suffix = dst.suffix.lower()
    if suffix in (".csv", ".parquet"):
        rec.save(dst)
    elif suffix in (".mcap", ""):
        write_bag(rec, dst)
    else:
        raise ValueError(f"{dst}: unknown output format {suffix!r}; use .csv, .parquet, .mcap or a bag directory")
    span = f"t = {rec.t[0]:g}-{rec.t[-1]:g} s" if len(rec) else ""
    print(f"{src} -> {dst}: {len(rec)} samples, {span}, channels {rec.measured}, extra {list(rec.extra)}")
    return 0


def _register_convert(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "convert", help="convert a recording between CSV, Parquet and ROS 2 bags (MCAP, sqlite3)",
        description="Convert by file suffix: .csv, .parquet, .mcap (one MCAP file), .db3 or a rosbag2 directory "
        "(input only for .db3). Bags are read through a topic mapping (defaults for nav_msgs/Odometry, "
        "sensor_msgs/Imu, geometry_msgs/TwistStamped, sensor_msgs/FluidPressure, thrust commands) with the "
        "ROS ENU/FLU frames converted to SNAME NED/FRD; written bags use standard message types "
        "(see autolycus_mj/rosbag.py).",
    )
    p.add_argument("input", help="recording to read: NAME.csv, NAME.parquet, NAME.mcap, NAME.db3 or a bag directory")
    p.add_argument("output", help="file to write: NAME.csv, NAME.parquet, NAME.mcap, or a directory name without "
                   "suffix (rosbag2 directory, MCAP storage)")
    p.add_argument("--mapping", metavar="FILE", default=None,
                   help="TOML mapping from bag topics and fields to channels (default: detect standard message "
                   "types; NAME.mapping.toml beside the bag is used when present)")
    p.set_defaults(func=cmd_convert)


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
