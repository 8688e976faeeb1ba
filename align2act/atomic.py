"""Atomic output files: write beside the target, then rename over it.

A run that is interrupted or fails half-way through a write (disk full, Ctrl-C, a plotting error) must
leave the previous `results.json` whole, not a truncated one. `os.replace` within one folder is atomic on
POSIX and Windows, so readers see either the old file or the new one.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path


def _temp_beside(path: Path) -> Path:
    # Same folder (a rename across file systems is not atomic) and same suffix (savefig and Pillow pick
    # the format from it); hidden, so a half-written file is not mistaken for a result.
    return path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; when the block ends without an exception the temporary file
    replaces `path`, otherwise it is removed and `path` is left as it was. For writers that want a file
    name (savefig, safetensors, zipfile)."""
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield tmp
        with open(tmp, "rb+") as f:  # on disk before the rename, so a crash cannot leave an empty file
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_atomic(path: str | os.PathLike, data: str | bytes, encoding: str = "utf-8") -> Path:
    """Write `data` (text or bytes) to `path` atomically. Returns the path."""
    path = Path(path)
    raw = data.encode(encoding) if isinstance(data, str) else bytes(data)
    with atomic_output(path) as tmp, open(tmp, "xb") as f:
        f.write(raw)
    return path
