"""Argument types shared by the sub-commands: bad values are refused by argparse, naming the option and the
value, before any work starts (exit 2)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def _int(value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer (got {value!r})") from None


def positive_int(value: str) -> int:
    """An integer >= 1 (counts, limits: 0 would silently select nothing)."""
    n = _int(value)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (got {n})")
    return n


def nonnegative_int(value: str) -> int:
    """An integer >= 0 (frame indices)."""
    n = _int(value)
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (got {n})")
    return n


def _first_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_parent(path: Path, value: str) -> None:
    anchor = _first_existing(path.parent if not path.exists() else path)
    if not anchor.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create {value!r}: {str(anchor)!r} is a file, not a folder")
    if not os.access(anchor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write under {str(anchor)!r} (permission denied; got {value!r})")


def output_dir(value: str) -> Path:
    """A folder to write into: an existing folder, or a path whose nearest existing ancestor is a writable
    folder (it is created later). An existing file, or a path under one (`/dev/null/x`), is refused."""
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is an existing file, not a folder")
    _writable_parent(path / "x", value)
    return path


def output_file(value: str) -> Path:
    """A file to write: not an existing folder, and its folder creatable."""
    path = Path(value)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is a folder; give a file name")
    _writable_parent(path, value)
    return path
