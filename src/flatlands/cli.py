"""The ``flatlands`` console command: one subcommand per module in ``flatlands.commands``."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from flatlands import __version__
from flatlands.errors import FlatLandsDataError

SUBCOMMANDS: tuple[str, ...] = (
    "methods", "models", "validate", "pack", "build", "predict", "evaluate", "train",
    "complete", "fuse", "demo", "e2e", "multisolution", "report", "benchmark",
)
"""Modules of ``flatlands.commands``; each defines ``register(subparsers)``."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="flatlands",
        description="FlatLands: BEV floor-map completion from a single egocentric view.",
    )
    parser.add_argument("--version", action="version", version=f"flatlands {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"flatlands.commands.{name}").register(subparsers)
    for subparser in subparsers.choices.values():  # main's usage errors name the subcommand
        subparser.set_defaults(_parser=subparser)
    return parser


def _refusal(error: OSError) -> str:
    """The rule behind an ``OSError`` on a user's path, in words."""
    if isinstance(error, FileExistsError):
        return "exists and is not a folder (give an output folder)"
    if isinstance(error, NotADirectoryError):
        return "a part of this path is a file, not a folder"
    return str(error.strerror or error)


def _out_of_memory(command: str, error: BaseException) -> int:
    first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    print(f"flatlands {command}: error: out of memory ({first}); lower -K or --batch-size "
          "where the command has them, or check the input's size and scale", file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point. Returns the exit status (0 ok, 2 bad input or a file the system refused,
    130 interrupted)."""
    try:
        parser = build_parser()  # imports every command: seconds, and Ctrl-C may come
    except KeyboardInterrupt:
        print("flatlands: interrupted", file=sys.stderr)
        return 130
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # the subcommand's usage, not the top-level one
        args._parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return int(args.func(args) or 0)
    except FlatLandsDataError as error:
        print(f"flatlands {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a path the system refused: one line naming it
        if error.filename is None:
            raise
        print(f"flatlands {args.command}: error: {error.filename}: {_refusal(error)}",
              file=sys.stderr)
        return 2
    except MemoryError as error:  # numpy's allocation error; torch's CPU one is below
        return _out_of_memory(args.command, error)
    except RuntimeError as error:
        if type(error).__name__ != "OutOfMemoryError" and "can't allocate memory" not in str(
                error):
            raise
        return _out_of_memory(args.command, error)
    except KeyboardInterrupt:  # on a line of its own, after any progress bar
        print(f"\nflatlands {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
