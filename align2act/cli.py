"""The `align2act` command line. Each sub-command lives in `align2act.commands.<module>`."""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

# Modules under align2act/commands, each with `register(subparsers)`. Imported on start-up, so they keep
# their heavy imports (torch, matplotlib) inside their handlers.
COMMAND_MODULES = ("demo", "simulate", "scenarios", "evaluate", "report", "llm")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (`align2act: error: argument --limit: must be >= 1 (got 0)`), exit 2;
    sub-command parsers inherit the class."""

    def error(self, message: str):
        command = self.prog.removeprefix("align2act").strip()
        self.exit(2, f"align2act: error: {command + ': ' if command else ''}{message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="align2act", description=__doc__.splitlines()[0] if __doc__ else None)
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
    except (ValueError, OSError) as exc:
        # Bad input (every project error type is a ValueError) or a path that cannot be read or written:
        # one clear line naming what is wrong, no traceback. Anything else is a bug and keeps its traceback.
        print(f"align2act: error: {error_line(exc)}", file=sys.stderr)
        return 2


def error_line(exc: BaseException, limit: int = 2000) -> str:
    """The exception as one line: an OSError as `<file>: <reason>`, other messages with their line breaks
    folded, long ones cut (a message quoting a whole file is no help)."""
    if isinstance(exc, OSError) and exc.strerror:
        where = " -> ".join(repr(str(f)) for f in (exc.filename, exc.filename2) if f is not None)
        text = f"{where}: {exc.strerror}" if where else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    text = "; ".join(part.strip() for part in text.splitlines() if part.strip())
    return text if len(text) <= limit else text[:limit] + " ..."


if __name__ == "__main__":
    sys.exit(main())
