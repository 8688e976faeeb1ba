"""The `align2act` command line. Each sub-command lives in `align2act.commands.<module>`."""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

# Modules under align2act/commands, each with `register(subparsers)`. Imported on start-up, so they keep
# their heavy imports (torch, matplotlib) inside their handlers.
COMMAND_MODULES = ("demo", "simulate", "scenarios", "evaluate", "llm")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="align2act", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"align2act {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"align2act.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"align2act.commands.{name}":
                continue  # a command module not (yet) present in this build
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        # Bad input: one clear line naming what is wrong, no traceback.
        print(f"align2act {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
